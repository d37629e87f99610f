"""bench/compare.py's bookkeeping: which runs it trains, resumes or skips, and its flag check."""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import compare  # noqa: E402
import compare_reading  # noqa: E402
import compare_report  # noqa: E402

from swarm_mj.train import train  # noqa: E402

SHIPPED = Path(__file__).resolve().parents[1] / "results" / "state_quadrotor.pt"


def test_jobs_must_be_a_positive_integer():
    with pytest.raises(ValueError, match="jobs=0"):
        compare.CompareConfig(jobs=0)


def test_a_finished_run_is_skipped_and_a_larger_budget_continues_it(tmp_path):
    cfg = compare.CompareConfig(total_steps=200, seeds=(0,), out=str(tmp_path), max_steps=50, learning_starts=100,
                                batch_size=32, checkpoint_every=100)
    method = compare.Method("sac", "static")
    train(dataclasses.replace(compare.train_config(cfg, method, 0), torch_threads=1))
    assert compare.pending_runs(cfg, [method]) == []

    (more,) = compare.pending_runs(dataclasses.replace(cfg, total_steps=300), [method])
    assert more.resume == str(method.run_dir(tmp_path, 0)) and more.total_steps == 300


def test_with_jobs_the_pending_runs_go_to_ray_as_tasks(tmp_path, monkeypatch):
    # train_on_ray itself trains through a real local Ray in tests/test_sweep.py; here, what compare hands it.
    cfg = compare.CompareConfig(total_steps=200, seeds=(0, 1), out=str(tmp_path), jobs=2, ray_address="auto")
    methods = [compare.Method("ddpg", "static")]
    handed = []

    def on_ray(configs, jobs, address):
        handed.append(([(c.algo, c.seed, c.out) for c in configs], jobs, address))
        yield from (c.out for c in configs)

    monkeypatch.setattr(compare, "train_on_ray", on_ray)
    monkeypatch.setattr(compare, "train", lambda tc: pytest.fail("a run trained in this process"))
    compare.train_all(cfg, methods)
    runs = [("ddpg", seed, str(methods[0].run_dir(tmp_path, seed))) for seed in (0, 1)]
    assert handed == [(runs, 2, "auto")]


def test_the_recipe_trains_each_method_with_the_state_presets_knobs_that_apply_to_it():
    from swarm_mj.training import presets

    recipe = presets.state()
    cfg = compare.CompareConfig(recipe=True, dynamics="quadrotor")
    sac, ppo = (compare.train_config(cfg, compare.Method(algo, "dynamic"), 0) for algo in ("sac", "ppo"))
    assert sac.agent == recipe.agent and sac.env.scenario == "dynamic" and sac.env.dynamics == "quadrotor"
    for run in (sac, ppo):
        assert run.env.approach_range == recipe.env.approach_range and run.env.neighbour_velocities
    assert ppo.ppo.gamma == recipe.agent.gamma and ppo.ppo.actor_lr == compare.TrainConfig().ppo.actor_lr
    assert not ppo.agent.mirror  # mirrored replay is an off-policy knob
    paper = compare.train_config(compare.CompareConfig(), compare.Method("sac", "static"), 0)
    assert not paper.agent.mirror and paper.env.approach_range != recipe.env.approach_range
    overridden = compare.train_config(compare.CompareConfig(recipe=True, gamma=0.95), compare.Method("sac", "static"), 0)
    assert overridden.agent.gamma == 0.95 and overridden.agent.mirror  # a flag still wins over the recipe
    assert not paper.save_pool  # a resumed run repeats an uninterrupted one only with its pool (test_exact_resume.py)
    assert compare.train_config(compare.CompareConfig(save_pool=True), compare.Method("ppo", "static"), 0).save_pool


def test_a_policy_file_is_evaluated_beside_the_runs_as_its_own_row(tmp_path):
    cfg = compare.CompareConfig(out=str(tmp_path), episodes=1, eval_max_steps=20, dynamics="quadrotor",
                                policies=(f"state preset={SHIPPED}",))
    assert cfg.extra_policies() == {"state preset": [str(SHIPPED)]}
    assert compare.CompareConfig(policies=(str(SHIPPED),)).extra_policies() == {"state_quadrotor": [str(SHIPPED)]}
    group = compare.Group("static", "static", False, [])
    out = compare.evaluate_groups(cfg, [group])["static"]
    runs = compare_report.row_names(cfg, [])
    assert runs == {str(SHIPPED.resolve()): ("state preset", 0)}
    entries = compare_report.load_entries({"static": out}, runs)["static"]
    assert set(entries) == {"state preset", "APF"} and entries["state preset"][0]["episodes"] == 1


def test_a_policy_row_of_several_files_is_summarised_over_them_as_seeds(tmp_path):
    seed1 = tmp_path / "seed1.pt"
    seed1.write_bytes(SHIPPED.read_bytes())
    cfg = compare.CompareConfig(out=str(tmp_path / "cmp"), episodes=1, eval_max_steps=20, dynamics="quadrotor",
                                policies=(f"state preset={SHIPPED},{seed1}",))
    assert cfg.extra_policies() == {"state preset": [str(SHIPPED), str(seed1)]}
    out = compare.evaluate_groups(cfg, [compare.Group("static", "static", False, [])])["static"]
    runs = compare_report.row_names(cfg, [])
    assert runs == {str(SHIPPED.resolve()): ("state preset", 0), str(seed1.resolve()): ("state preset", 1)}
    entries = compare_report.load_entries({"static": out}, runs)["static"]
    assert len(entries["state preset"]) == 2
    assert compare_report.summarise(entries["state preset"])["seeds"] == 2


def test_a_policy_row_may_fly_behind_guards_apart_from_the_other_rows(tmp_path, monkeypatch):
    cfg = compare.CompareConfig(out=str(tmp_path), episodes=1, eval_max_steps=20, dynamics="quadrotor",
                                policies=(f"bare={SHIPPED}", f"fenced={SHIPPED} --geofence 0.5"))
    assert cfg.extra_policies() == {"bare": [str(SHIPPED)], "fenced": [str(SHIPPED)]}
    assert cfg.policy_guards() == {"fenced": ["--geofence", "0.5"]}
    group = [compare.Group("static", "static", False, [])]
    out = compare.evaluate_groups(cfg, group)["static"]
    entries = compare_report.load_entries({"static": out}, compare_report.row_names(cfg, []))["static"]
    assert set(entries) == {"bare", "fenced", "APF"} and len(entries["APF"]) == 1  # APF flies bare, once
    assert entries["fenced"][0]["policy"].endswith("+geofence") and not entries["bare"][0]["policy"].endswith("+geofence")

    def evaluated(argv):
        raise AssertionError(f"evaluated again: {argv}")

    monkeypatch.setattr(compare.eval_cli, "main", evaluated)
    assert compare.evaluate_groups(cfg, group)["static"] == out  # both reports up to date: nothing flown again


def test_a_policy_row_may_carry_the_shield_with_its_obstacle_berth():
    cfg = compare.CompareConfig(policies=(f"berth={SHIPPED} --depth-shield 0.3 --obstacle-berth 1.0",))
    assert cfg.policy_guards() == {"berth": ["--depth-shield", "0.3", "--obstacle-berth", "1.0"]}


@pytest.mark.parametrize("guard", ["--speed 3", "--geofence -1", "--depth-shield x"])
def test_a_guard_a_policy_row_cannot_carry_is_refused_by_name(guard):
    with pytest.raises(ValueError, match=f"policies: x: '{guard}' is not allowed; a row's guards are"):
        compare.CompareConfig(policies=(f"x={SHIPPED} {guard}",))


def test_a_missing_policy_file_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="nope.pt"):
        compare.CompareConfig(policies=(f"x={tmp_path / 'nope.pt'}",))
    with pytest.raises(ValueError, match="gone.pt"):  # any file of a several-seed row
        compare.CompareConfig(policies=(f"x={SHIPPED},{tmp_path / 'gone.pt'}",))


def test_a_run_stopped_early_stops_the_comparison_before_the_next_run(tmp_path, monkeypatch):
    cfg = compare.CompareConfig(total_steps=200, seeds=(0, 1), out=str(tmp_path), max_steps=50)
    methods = [compare.Method("sac", "static")]
    started = []

    def stopped_at_once(tc):  # what train() returns after a SIGTERM: a checkpoint, no finished policy
        started.append(tc.seed)
        return Path(tc.out)

    monkeypatch.setattr(compare, "train", stopped_at_once)
    with pytest.raises(SystemExit, match="stopped before its 200 env steps"):
        compare.train_all(cfg, methods)
    assert started == [0]


def test_methods_picks_the_rows_to_train_and_refuses_a_name_that_is_not_one():
    cfg = compare.CompareConfig(methods=("SAC independent", "PPO"))
    assert [(m.name, m.scenario) for m in compare.plan(cfg)] == [("PPO", "static"), ("PPO", "dynamic"),
                                                                  ("SAC independent", "static"),
                                                                  ("SAC independent", "dynamic")]
    assert len(compare.plan(compare.CompareConfig())) == 8
    with pytest.raises(ValueError, match=r"\['TD3'\].*'SAC independent'"):
        compare.CompareConfig(methods=("SAC", "TD3"))


def test_with_jobs_the_groups_are_evaluated_as_ray_tasks_that_may_run_in_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = compare.CompareConfig(out="cmp", episodes=1, eval_max_steps=20, dynamics="quadrotor", jobs=2,
                                policies=(f"state preset={SHIPPED}",))
    elsewhere = tmp_path / "ray_worker_cwd"
    elsewhere.mkdir()
    handed = []

    def on_ray(fn, argvs, jobs, address, retries):  # a Ray task's working directory is not the driver's
        handed.append((len(argvs), jobs, address))
        monkeypatch.chdir(elsewhere)
        yield from (fn(argv) for argv in argvs)
        monkeypatch.chdir(tmp_path)

    monkeypatch.setattr(compare, "run_on_ray", on_ray)
    groups = [compare.Group("static", "static", False, []), compare.Group("dynamic", "dynamic", False, [])]
    evals = compare.evaluate_groups(cfg, groups)
    assert handed == [(2, 2, None)] and not any(elsewhere.iterdir())
    entries = compare_report.load_entries(evals, compare_report.row_names(cfg, []))
    assert {g: sorted(table) for g, table in entries.items()} == {g: ["APF", "state preset"] for g in ("static", "dynamic")}
    assert compare.evaluate_groups(cfg, groups) == evals and len(handed) == 1  # up to date: nothing handed to Ray


def test_the_learner_knobs_are_read_from_each_algorithms_config_section(tmp_path):
    from swarm_mj.training.train_config import TrainConfig

    sac = TrainConfig(algo="sac")
    ppo = TrainConfig(algo="ppo")
    sac = sac.replace(agent=dataclasses.replace(sac.agent, reward_scale=0.1, crash_penalty=-10_000.0))
    ppo = ppo.replace(ppo=dataclasses.replace(ppo.ppo, reward_scale=0.05, crash_penalty=-500.0))
    for name, cfg in (("sac_static_seed0", sac), ("ppo_static_seed0", ppo)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "config.json").write_text(json.dumps(cfg.to_dict()))
    assert compare_report.learner_knobs(tmp_path) == ("learner reward scale 0.05 and crash penalty -500; "
                                                      "learner reward scale 0.1 and crash penalty -10,000")


def test_the_pool_reading_ranks_by_round_ups_and_says_when_the_return_disagrees(tmp_path):
    from swarm_mj.training.loop_parts import write_metrics

    def run(name, success, team_return):
        rows = [{"env_step": 600 * (e + 1), "episode": e, "team_return": team_return, "success": success,
                 "steps": 250 if success else 600, "crashes": 0, "wall_seconds": 1.0} for e in range(20)]
        (tmp_path / name).mkdir()
        write_metrics(tmp_path / name / "metrics.csv", rows)
        return [tmp_path / name]

    training = {"SAC": compare_report.final_training(run("shared", 1, 20_000.0)),
                "SAC independent": compare_report.final_training(run("independent", 0, 35_000.0))}
    assert training["SAC"] == {"team_return": 20_000.0, "success": 1.0, "crashes": 0.0}
    dynamic = {"SAC": {"success_rate": (0.92, 0.1)}, "SAC independent": {"success_rate": (0.0, 0.0)}}
    text = "\n".join(compare_reading.pool_reading("dynamic", dynamic, training))
    assert "pools (SAC, dynamic)" in text and "rounds up 100% (shared) vs 0% (independent)" in text
    assert "evaluated success 92% vs 0%" in text
    assert "The team return ranks them the other way (20000 vs 35000)" in text


def test_the_learning_curves_show_the_round_up_rate_beside_the_return(tmp_path):
    from swarm_mj.training.loop_parts import write_metrics

    rows = [{"env_step": 1000 * (e + 1), "episode": e, "team_return": 100.0 * e, "success": int(e >= 50),
             "steps": 600, "crashes": 0, "wall_seconds": 1.0} for e in range(100)]
    write_metrics(tmp_path / "metrics.csv", rows)
    rate = compare_report.seed_curve(tmp_path, np.linspace(0, 100_000, 11), "success")
    assert np.nanmax(rate) == 1.0 and np.nanmin(rate) == 0.0  # the moving mean of the 0/1 column
    assert compare_report.plot_curves(tmp_path / "curves.png", {"SAC": [tmp_path]}, 100_000, "t")
    assert (tmp_path / "curves.png").stat().st_size > 0


def test_results_md_carries_the_developers_reading_that_a_regeneration_would_write():
    """bench/compare.py rewrites RESULTS.md with results/reading.md as its developers' reading: the two must agree,
    or the next regeneration puts an older reading back beside the new numbers."""
    root = Path(__file__).resolve().parents[1]
    shipped = (root / "RESULTS.md").read_text().split("## Reading (by the developers)\n")[1]
    assert shipped.strip() == (root / "results" / "reading.md").read_text().strip()


def test_the_path_planners_fly_beside_the_rows_as_references_when_asked(tmp_path, monkeypatch):
    cfg = compare.CompareConfig(out=str(tmp_path), episodes=1, eval_max_steps=20, dynamics="quadrotor",
                                policies=(f"SAC={SHIPPED}",), references=("apf", "planner"))
    group = [compare.Group("static", "static", False, [])]
    out = compare.evaluate_groups(cfg, group)["static"]
    entries = compare_report.load_entries({"static": out}, compare_report.row_names(cfg, []))["static"]
    assert set(entries) == {"SAC", "APF", "path planner"}
    text = compare_reading.reading({"static": {n: compare_report.summarise(e) for n, e in entries.items()}}, {}, 100)
    assert "The path planner controller (no learning) rounds up in" in text
    flown = []
    monkeypatch.setattr(compare.eval_cli, "main", lambda argv: flown.append(argv) or 0)
    compare.evaluate_groups(cfg, group)
    assert not flown  # up to date
    compare.evaluate_groups(dataclasses.replace(cfg, references=("apf", "planner", "planner-depth")), group)
    assert len(flown) == 1 and "planner-depth" in flown[0]  # a reference the report lacks: flown again


def test_a_reference_that_is_not_one_is_refused_by_name():
    with pytest.raises(ValueError, match=r"references=\['pid'\].*'planner-depth'"):
        compare.CompareConfig(references=("apf", "pid"))
