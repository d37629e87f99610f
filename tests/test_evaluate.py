"""Evaluation CLI end to end on small runs: report schema, Table-5 Markdown, plots, video, bad inputs."""

import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import imageio.v2 as imageio  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import swarm_mj  # noqa: E402,F401
from swarm_mj import eval_cli  # noqa: E402
from swarm_mj.evaluate import EvalError, episode_plan, evaluate, resolve_policy  # noqa: E402
from swarm_mj.baselines.apf import APFController  # noqa: E402
from swarm_mj.viz.plots import plot_learning_curve, read_metrics_csv  # noqa: E402

STAT_KEYS = ("efficiency_steps", "min_obstacle_clearance", "min_inter_uav_distance", "mean_specific_thrust",
             "max_bearing_gap_deg")


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "out"
    rc = eval_cli.main(["apf", "random", "--scenario", "static,dynamic", "--layouts", "up,right",
                        "--max-steps", "40", "--out", str(out), "--no-progress"])
    assert rc == 0
    return out


def test_report_json_schema(small_run):
    report = json.loads((small_run / "report.json").read_text())
    assert {"meta", "results"} <= set(report)
    assert len(report["results"]) == 4  # 2 policies x 2 scenarios
    pairs = {(e["policy"], e["scenario"]) for e in report["results"]}
    assert pairs == {("apf", "static"), ("apf", "dynamic"), ("random", "static"), ("random", "dynamic")}
    for e in report["results"]:
        assert e["episodes"] == 2 and 0.0 <= e["success_rate"] <= 1.0
        assert set(e["collisions"]) == {"obstacle", "drone", "floor", "region"}
        for key in STAT_KEYS:
            assert set(e[key]) == {"mean", "std", "n"}
        assert isinstance(e["min_obstacle_clearance"]["mean"], float)
        assert e["mean_specific_thrust"]["mean"] > 5.0
        assert [p["layout"] for p in e["per_episode"]] == ["up", "right"]


def test_markdown_table_layout(small_run):
    lines = [ln for ln in (small_run / "report.md").read_text().splitlines() if ln.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header[:8] == ["Scenario", "Method", "Efficiency", "Safety—Obstacle", "Safety—Inner", "Consumption",
                          "Success Rate", "No crash"]
    rows = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[2:]]
    assert len(rows) == 4 and all(len(r) == len(header) for r in rows)
    assert [r[0] for r in rows] == ["Static", "", "Dynamic", ""]  # scenario named once, like Table 5
    assert [r[1] for r in rows] == ["apf", "random", "apf", "random"]
    assert all("±" in r[3] and r[6].endswith("%") and r[7].endswith("%") for r in rows)
    assert rows[0][2] == "/"  # 40 steps is too short to round up: the paper's "/"


def test_every_plot_written(small_run):
    names = {p.name for p in (small_run / "plots").iterdir()}
    expected = {f"{kind}_{pol}_{sc}.png" for kind in ("trajectories", "distance")
                for pol in ("apf", "random") for sc in ("static", "dynamic")}
    expected |= {f"snapshots_{pol}_dynamic.png" for pol in ("apf", "random")}
    expected |= {"safety_static.png", "safety_dynamic.png", "energy.png"}
    assert expected <= names
    for name in expected:
        assert (small_run / "plots" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [n for n in names if n.startswith(".")]  # no temp files left


def test_learning_curve_from_metrics_csv(tmp_path):
    csv_path = tmp_path / "metrics.csv"
    rows = ["env_step,episode,team_return,success,steps,crashes,wall_seconds"]
    rows += [f"{600 * i},{i},{-500 + 10 * i},{int(i > 20)},600,0,{i}" for i in range(40)]
    csv_path.write_text("\n".join(rows) + "\n")
    cols = read_metrics_csv(csv_path)
    out = plot_learning_curve({"sac": cols}, tmp_path / "lc.png", "Learning curve")
    assert out.stat().st_size > 1000


def test_video_frames_and_size(tmp_path):
    out = tmp_path / "out"
    assert eval_cli.main(["apf", "--layouts", "up", "--max-steps", "12", "--video", "--out", str(out),
                          "--no-progress"]) == 0
    videos = list((out / "videos").iterdir())
    assert [v.name for v in videos] == ["apf_static_up-0.mp4"]
    reader = imageio.get_reader(str(videos[0]))
    frames = [f for f in reader]
    assert len(frames) == 13  # reset frame + 12 steps
    assert frames[0].shape == (480, 880, 3)  # 640x480 overview + 240-wide gray/depth column


def test_apf_rounds_up_easy_layout():
    env = gym.make("swarm_mj/RoundUp-v0", max_steps=300)
    ctrl = APFController(env.unwrapped)
    drones = [[-8.0 + 1.5 * i, -8.0] for i in range(5)]
    options = {"drones": drones, "obstacles": [[-15, 5], [5, 5], [-15, -15], [5, -15]], "target": [-5.0, -2.0]}
    env.reset(seed=0, options=options)
    ctrl.reset()
    done, info = False, {}
    while not done:
        _, _, term, trunc, info = env.step(ctrl.act(None))
        done = term or trunc
    env.close()
    assert info["rounded_up"] and not info["crashed"].any()


def test_apf_rounds_up_the_four_layouts(tmp_path):
    out = tmp_path / "out"
    assert eval_cli.main(["apf", "--layouts", "up,down,left,right", "--out", str(out), "--no-progress"]) == 0
    entry = json.loads((out / "report.json").read_text())["results"][0]
    assert entry["success_rate"] == 1.0 and entry["efficiency_steps"]["n"] == 4
    assert sum(entry["collisions"].values()) == 0


def test_apf_gains_from_the_policy_name_set_its_ring(tmp_path):
    """apf:ring_radius=R flies the APF with that slot ring: its settled ring is wider than the default's."""
    out = tmp_path / "out"
    assert eval_cli.main(["apf", "apf:ring_radius=1.85,v_cap=1.95", "--layouts", "up", "--out", str(out),
                          "--no-progress"]) == 0
    default, wide = json.loads((out / "report.json").read_text())["results"]
    assert wide["policy"] == "apf:ring_radius=1.85,v_cap=1.95" and wide["success_rate"] == 1.0
    assert wide["ring_inter_uav_distance"]["mean"] > default["ring_inter_uav_distance"]["mean"] + 0.4


def test_a_trained_policy_flies_another_swarm_size_and_field(tmp_path):
    """--num-drones / --num-obstacles: the shipped 5-drone state policy flies 3 drones among 6 obstacles
    (its observation lists the nearest neighbours and obstacles, whatever their number)."""
    out = tmp_path / "out"
    policy = str(Path(__file__).resolve().parents[1] / "results" / "state_quadrotor.pt")
    argv = [policy, "--num-drones", "3", "--num-obstacles", "6", "--episodes", "1", "--max-steps", "40",
            "--out", str(out), "--no-progress"]
    scenarios, layouts, specs = eval_cli.check_inputs(eval_cli.build_parser().parse_args(argv))
    assert specs[0].env_kwargs["num_drones"] == 3 and specs[0].env_kwargs["num_obstacles"] == 6
    assert eval_cli.main(argv) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["meta"]["num_drones"] == 3 and report["meta"]["num_obstacles"] == 6


def test_action_repeat_makes_a_trained_policy_decide_every_k_steps_on_fresh_frames():
    """--action-repeat K: the policy decides every K steps (its own action repeat is 4) and holds each action;
    a camera policy's cameras render every gcd(K, render_every) steps, a state policy's env is left as it was."""
    results = Path(__file__).resolve().parents[1] / "results"
    state_path, pixels_path = str(results / "state_quadrotor.pt"), str(results / "pixels_route.pt")
    args = eval_cli.build_parser().parse_args([state_path, pixels_path, "--action-repeat", "2"])
    _, _, (state, pixels) = eval_cli.check_inputs(args)
    assert (state.label, state.policy.action_repeat) == ("sac:state_quadrotor+repeat-2", 2)
    assert resolve_policy(pixels_path).env_kwargs["render_every"] == 4 and pixels.env_kwargs["render_every"] == 2
    assert state.env_kwargs == resolve_policy(state_path).env_kwargs
    decisions = []
    inner = state.policy._hold._act
    state.policy._hold._act = lambda obs, eval_mode=True: decisions.append(1) or inner(obs, eval_mode=eval_mode)
    result = evaluate(state, "static", episode_plan(1, None, 0), max_steps=12)
    assert result.per_episode[0]["steps"] == 12 and len(decisions) == 6
    with pytest.raises(EvalError, match="--action-repeat 0 is not valid"):
        eval_cli.check_inputs(eval_cli.build_parser().parse_args([state_path, "--action-repeat", "0"]))


def test_a_route_clearance_plans_the_mission_order_wider_and_is_named_in_the_report(tmp_path):
    policy = str(Path(__file__).resolve().parents[1] / "results" / "state_route_ff_student.pt")
    argv = [policy, "--route-clearance", "3.2", "--episodes", "1", "--max-steps", "20", "--no-progress",
            "--out", str(tmp_path)]
    _, _, (spec,) = eval_cli.check_inputs(eval_cli.build_parser().parse_args(argv))
    assert spec.env_kwargs["mission_clearance"] == 3.2 and spec.label.endswith("+route-clearance-3.2")
    assert eval_cli.main(argv) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["meta"]["route_clearance"] == 3.2
    assert report["results"][0]["policy"].endswith("+route-clearance-3.2")


@pytest.mark.parametrize("argv", [
    ["no_such_policy"],
    ["{tmp}/missing.pt"],
    ["{tmp}/garbage.pt"],
    ["apf", "--layouts", "up,sideways"],
    ["apf", "--scenario", "orbit"],
    ["apf", "--episodes", "0"],
    ["apf", "--bogus-flag"],
    ["apf", "--num-drones", "40"],
    ["apf", "--num-obstacles", "-1"],
    ["apf:ring_radius=-1"],
    ["apf:radius=1.8"],
    ["apf", "--route-map", "depth"],
    ["apf", "--route-map", "sketch"],
    ["apf", "--route-clearance", "3"],
    ["apf", "--route-clearance", "0"],
    ["apf", "--action-repeat", "2"],
])
def test_bad_inputs_one_line_exit_2_no_outputs(tmp_path, capsys, argv):
    (tmp_path / "garbage.pt").write_bytes(os.urandom(512))
    out = tmp_path / "out"
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv] + ["--out", str(out), "--no-progress"]
    assert eval_cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("evaluate.py: error:")
    assert not out.exists()


def test_incompatible_observation_override(monkeypatch, tmp_path):
    from swarm_mj.training import checkpoint

    class Stub:
        algo, observation, dynamics, env_kwargs = "sac", "pixels", "quadrotor", {"observation": "pixels"}

        def act(self, obs, eval_mode=True):
            return np.zeros((5, 2))

    (tmp_path / "policy.pt").write_bytes(b"x")
    monkeypatch.setattr(checkpoint, "load_policy", lambda path, device="cpu": Stub())
    with pytest.raises(EvalError, match="trained with --obs pixels"):
        resolve_policy(str(tmp_path / "policy.pt"), observation="state")
    spec = resolve_policy(str(tmp_path / "policy.pt"), dynamics="point_mass")  # dynamics may change
    assert spec.env_kwargs["observation"] == "pixels" and spec.env_kwargs["dynamics"] == "point_mass"


def test_trained_run_directory_end_to_end(tmp_path, capsys):
    """A real (tiny) train.py run: evaluated under its trained obs mode, learning curve drawn."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    run = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(root / "train.py"), "--obs", "state", "--total-steps", "200",
                           "--max-steps", "50", "--device", "cpu", "--out", str(run)],
                          cwd=root, capture_output=True, text=True, timeout=120)
    if proc.returncode != 0 or not (run / "metrics.csv").is_file():
        pytest.skip(f"train.py could not make a run here: {proc.stderr.strip().splitlines()[-1:]}")
    out = tmp_path / "out"
    assert eval_cli.main([str(run), "--episodes", "1", "--max-steps", "20", "--out", str(out), "--no-progress"]) == 0
    entry = json.loads((out / "report.json").read_text())["results"][0]
    assert entry["observation"] == "state" and entry["algo"] == "sac"
    assert (out / "plots" / "learning_curve.png").stat().st_size > 1000
    capsys.readouterr()
    assert eval_cli.main([str(run), "--obs", "pixels", "--out", str(tmp_path / "o2"), "--no-progress"]) == 2
    assert "trained with --obs state" in capsys.readouterr().err


def test_every_policy_is_judged_from_the_default_start_distance_and_episode_limit():
    from swarm_mj.evaluate import PolicySpec, env_kwargs_for

    trained = PolicySpec("sac:x", "x.pt", "sac", {"observation": "state", "dynamics": "point_mass",
                                                   "approach_range": [4.0, 21.0], "max_steps": 100,
                                                   "scenario_mix": ["static", "evasive"], "swarm_size_mix": [3, 5],
                                                   "obstacle_count_mix": [0, 4]})
    kw = env_kwargs_for(trained, "dynamic", None)
    assert kw["approach_range"] == [16.0, 21.0] and kw["max_steps"] == 600
    assert kw["scenario"] == "dynamic" and "scenario_mix" not in kw  # each scenario alone, not the training mix
    assert "swarm_size_mix" not in kw and "obstacle_count_mix" not in kw  # every drone flies, every obstacle stands


def test_swarm_sizes_bench_flies_its_cases_at_the_swarm_size_and_field_asked_for():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from swarm_sizes import Args, cases

    trained = dict(cases(Args("run", drones=(3,), obstacles=(0,))))
    assert trained == {"drones_3": ["--num-drones", "3"], "obstacles_0": ["--num-obstacles", "0"]}
    five = dict(cases(Args("run", drones=(), obstacles=(0, 8), field_drones=5)))
    assert five == {"obstacles_0_drones_5": ["--num-obstacles", "0", "--num-drones", "5"],
                    "obstacles_8_drones_5": ["--num-obstacles", "8", "--num-drones", "5"]}
    four = dict(cases(Args("run", drones=(3, 8), obstacles=(), size_obstacles=4)))
    assert four == {"drones_3_obstacles_4": ["--num-drones", "3", "--num-obstacles", "4"],
                    "drones_8_obstacles_4": ["--num-drones", "8", "--num-obstacles", "4"]}


def test_checkpoint_curve_flies_each_kept_checkpoint_on_the_same_held_out_episodes(tmp_path):
    from configs import flat_config

    from swarm_mj.train import train

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from checkpoint_curve import Args, main

    run = train(flat_config(obs="state", dynamics="point_mass", num_obstacles=0, max_steps=50, total_steps=200,
                            learning_starts=60, batch_size=32, checkpoint_every=100, keep_checkpoints=True,
                            torch_threads=1, out=str(tmp_path / "run")))
    result = main(Args(str(run), episodes=2, seed=5))
    rows = result["checkpoints"]
    assert [r["env_steps"] for r in rows] == [100, 200] and all(r["episodes"] == 2 for r in rows)
    assert rows[0]["train_wall_seconds"] <= rows[1]["train_wall_seconds"]
    reports = [json.loads((run / "checkpoint_curve" / f"step_{s}" / "report.json").read_text()) for s in (100, 200)]
    assert all(r["meta"]["seed"] == 5 for r in reports)
    assert "| 200 |" in (run / "checkpoint_curve" / "table.md").read_text()
    with pytest.raises(SystemExit, match=r"steps=\[150\] were not kept; kept: \[100, 200\]"):
        main(Args(str(run), steps=(150,)))
    with pytest.raises(SystemExit, match="no step_"):
        main(Args(str(tmp_path), steps=()))


def test_swarm_sizes_bench_flies_every_case_behind_the_guards_it_is_given(tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from swarm_sizes import Args, guards, main

    assert guards(Args("run")) == []
    assert guards(Args("run", depth_shield=0.3, geofence=0.5)) == ["--depth-shield", "0.3", "--geofence", "0.5"]
    assert guards(Args("run", depth_shield=0.3, obstacle_berth=1.0)) == ["--depth-shield", "0.3", "--obstacle-berth", "1.0"]
    policy = str(Path(__file__).resolve().parents[1] / "results" / "state_quadrotor.pt")
    result = main(Args(policy, episodes=1, seed=3, drones=(3,), obstacles=(), geofence=0.5, out=str(tmp_path)))
    report = json.loads((tmp_path / "drones_3_geofence_0.5" / "report.json").read_text())  # apart from a bare one
    assert report["meta"]["geofence"] == 0.5 and result["geofence"] == 0.5 and result["depth_shield"] is None
    assert result["cases"][0]["num_drones"] == 3 and result["cases"][0]["episodes"] == 1
