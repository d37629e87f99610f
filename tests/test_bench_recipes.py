"""bench/recipes.py: the stages of each shipped DAgger policy as one command."""

import json
import os
import sys
from pathlib import Path

import pytest
import tyro

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import apf_student  # noqa: E402
from recipes import POLICIES, RECORD, ROOT, STAGES, Args, Folder, against_shipped, chain, main, reads  # noqa: E402

from swarm_mj.training.distill import DistillConfig  # noqa: E402


@pytest.mark.parametrize("policy", list(POLICIES))
def test_each_policys_chain_starts_each_stage_only_from_stages_run_before_it(policy):
    stages = chain(policy)
    names = [s.name for s in stages]
    assert names[-1] == POLICIES[policy] and len(set(names)) == len(names)
    for i, stage in enumerate(stages):
        assert reads(stage) <= set(names[:i]), stage.name
    # Nothing more than it needs: every stage but the last is read by a later one.
    assert set().union(*(reads(s) for s in stages)) == set(names[:-1])


def test_several_policies_run_the_stages_they_share_once():
    both = chain("pixels_targets", "state_ring_targets_student")
    assert [s.name for s in both] == [s.name for s in STAGES if not s.name.startswith("route")]
    assert [s.name for s in chain("pixels_route_ff")] == [s.name for s in STAGES]  # it starts from both: every stage
    assert [s.name for s in chain("pixels_route_10hz")] == [s.name for s in STAGES if not s.name.startswith("route_ff")]
    assert [s.name for s in chain("pixels_route")] == [s.name for s in STAGES if "10hz" not in s.name and "_ff" not in s.name]
    assert tyro.cli(Args, args=["pixels_targets", "state_ring_targets_student"]).policies == (
        "pixels_targets", "state_ring_targets_student")


def test_the_chains_are_the_recorded_ones():
    assert len(chain("pixels_targets")) == 12 and len(chain("state_ring_targets_student")) == 9
    assert [s.name for s in chain("pixels_sizes_fields")] == ["ring_sizes30", "ring_sizes_cams", "fields", "fields_cams"]
    assert {s.name for s in STAGES} == set().union(*({s.name for s in chain(p)} for p in POLICIES))
    # The stage that taught the camera policy its three targets is stage 3's teacher, not the shipped stage 6.
    assert reads(chain("pixels_targets")[-1]) == {"evasive3", "evasive_cams"}
    # The route's state student starts from the shipped state student, its camera student from the camera one.
    assert len(chain("state_route_student")) == 10 and len(chain("pixels_route")) == 18
    assert [reads(s) for s in chain("pixels_route")[-3:]] == [{"ev6_evasive"}, {"route_seed31", "targets_cams"},
                                                              {"route_seed31", "route_cams31"}]
    # Deciding every 2 steps: the route's state student goes on from the 20-round one, its camera student from the
    # 12-round camera student, taught by the new state student.
    assert len(chain("state_route_10hz_student")) == 11 and len(chain("pixels_route_10hz")) == 20
    assert [reads(s) for s in chain("pixels_route_10hz")[-2:]] == [{"route_seed31"}, {"route_10hz31", "route_cams31b"}]
    (state,) = [s for s in STAGES if s.name == "route_10hz31"]
    assert tyro.cli(apf_student.Args, args=Folder(Path("x")).command(state)[2:]).action_repeat == 2
    # The moving target fed forward near the slot only: both go on from the 10 Hz students.
    assert len(chain("state_route_ff_student")) == 12 and len(chain("pixels_route_ff")) == 22
    assert [reads(s) for s in chain("pixels_route_ff")[-2:]] == [{"route_10hz31"}, {"route_ff31", "route_10hz_cams31"}]
    (state,) = [s for s in STAGES if s.name == "route_ff31"]
    args = tyro.cli(apf_student.Args, args=Folder(Path("x")).command(state)[2:])
    assert (args.gains, args.action_repeat, args.init) == ("feed_within=2", 2, "x/route_10hz31/policy.pt")


@pytest.mark.parametrize("smoke", [False, True])
def test_each_stage_command_is_one_its_tool_accepts(tmp_path, smoke):
    """Every command line parses with its tool's own CLI: a flag renamed in a tool fails here, not 3 hours in."""
    for stage in STAGES:
        argv = Folder(tmp_path, smoke).command(stage)[2:]
        budget = stage.updates or (12_000 if stage.tool == "apf_student" else 4_000)  # the recorded runs'
        if stage.tool == "apf_student":
            args = tyro.cli(apf_student.Args, args=argv)
            assert args.rounds == (1 if smoke else stage.rounds) and args.preset == "pixels"
            assert args.reassign == (args.teacher == "apf")  # the planner's route students keep the order's slots
            assert (args.steps_per_round, args.updates_per_round) == ((100, 2) if smoke else (stage.steps, budget))
            assert args.out == str(tmp_path / stage.name)
        else:
            cfg = tyro.cli(DistillConfig, args=argv)
            assert cfg.dagger.rounds == (1 if smoke else stage.rounds) and cfg.resume
            assert (cfg.dagger.steps_per_round, cfg.dagger.updates_per_round) == ((100, 2) if smoke else (stage.steps, budget))
            assert cfg.out_dir() == tmp_path / stage.name
            assert cfg.dagger.num_worlds == (2 if smoke else stage.worlds)
    last = tyro.cli(DistillConfig, args=Folder(tmp_path, smoke).command(chain("pixels_targets")[-1])[2:])
    assert last.keep_decisions and last.teacher == str(tmp_path / "evasive3") and last.seed == 9


def test_the_smoke_recipe_runs_every_stage_and_later_runs_go_on_from_the_record(tmp_path):
    out = tmp_path / "recipes"
    final = main(Args(out=str(out), smoke=True, jobs=2))  # two at a time: each as soon as its inputs are done
    assert final == out / "targets_cams" and (final / "policy.pt").is_file()
    record = json.loads((out / RECORD).read_text())
    assert record["smoke"] is True and set(record["stages"]) == {s.name for s in chain("pixels_targets")}
    for stage in chain("pixels_targets"):
        assert (out / stage.name / "policy.pt").is_file(), stage.name
    # A stage missing from the record runs again, and only it; another policy runs only the stages it adds.
    del record["stages"]["targets_cams"]
    (out / RECORD).write_text(json.dumps(record))
    main(Args(out=str(out), smoke=True))
    assert (main(Args(("state_ring_targets_student",), out=str(out), smoke=True)) / "policy.pt").is_file()
    assert (main(Args(("pixels_route",), out=str(out), smoke=True)) / "policy.pt").is_file()  # the route's 3 stages
    assert (main(Args(("pixels_route_10hz",), out=str(out), smoke=True)) / "policy.pt").is_file()  # and 2 more
    assert (main(Args(("pixels_route_ff",), out=str(out), smoke=True)) / "policy.pt").is_file()  # and 2 more
    runs = {s.name: (out / "logs" / f"{s.name}.log").read_text().count("\n$ ") + 1 for s in STAGES}
    assert runs == {s.name: 2 if s.name == "targets_cams" else 1 for s in STAGES}
    with pytest.raises(SystemExit, match="'smoke': True"):
        main(Args(out=str(out)))


def test_a_failed_stage_ends_the_recipe_naming_it_and_its_log(tmp_path):
    out = tmp_path / "recipes"
    out.mkdir()
    # Every stage recorded done but the last, whose teacher directory is then missing.
    done = {s.name: {} for s in chain("pixels_targets")[:-1]}
    (out / RECORD).write_text(json.dumps({"smoke": True, "stages": done}))
    with pytest.raises(SystemExit, match=r"stage targets_cams exited 2; see .*targets_cams\.log"):
        main(Args(out=str(out), smoke=True))
    assert "evasive3" in (out / "logs" / "targets_cams.log").read_text()
    assert "targets_cams" not in json.loads((out / RECORD).read_text())["stages"]


def test_a_run_is_told_how_far_its_actor_is_from_the_shipped_policy():
    shipped = ROOT / "results" / "state_ring_fields_student.pt"
    assert against_shipped(shipped, "state_ring_fields_student")["max_abs_weight_difference"] == 0.0
    assert against_shipped(ROOT / "results" / "state_ring_sizes_student.pt",
                           "state_ring_fields_student")["max_abs_weight_difference"] > 0.1
    # A camera actor against a state one: no figure, not a false one.
    assert against_shipped(ROOT / "results" / "pixels_targets.pt",
                           "state_ring_fields_student")["max_abs_weight_difference"] is None


@pytest.mark.parametrize("field, value", [("jobs", 0), ("jobs", -1), ("jobs", 1.5), ("jobs", True), ("seed_offset", -1),
                                          ("seed_offset", "1")])
def test_a_bad_count_is_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"{field}={value!r} is not allowed"):
        Args(**{field: value})


def test_a_seed_offset_moves_every_stages_seed_and_keeps_its_own_folder(tmp_path):
    for stage in STAGES:
        recorded, other = (tyro.cli(apf_student.Args if stage.tool == "apf_student" else DistillConfig,
                                    args=Folder(tmp_path, seed_offset=k).command(stage)[2:]).seed for k in (0, 100))
        assert other == recorded + 100 == stage.seed + 100
    (tmp_path / RECORD).write_text(json.dumps({"smoke": False, "stages": {}}))  # a record from before the offset
    assert Folder(tmp_path).load_record()["stages"] == {}
    with pytest.raises(SystemExit, match="'seed_offset': 0"):
        Folder(tmp_path, seed_offset=1).load_record()


def test_recipe_rounds_finds_the_rounds_that_differ_from_the_recorded_ones(tmp_path):
    import recipe_rounds

    recorded = recipe_rounds.recorded_rounds()
    assert set(recorded) == {s.name for s in STAGES} and all(len(recorded[s.name]) == s.rounds for s in STAGES)
    rows = [dict(r) for r in recorded["evasive"][:2]]
    rows[1]["success"] += 0.01
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "evasive.log").write_text("$ a command\n" + "\n".join(json.dumps(r) for r in rows) + "\n")
    (tmp_path / RECORD).write_text(json.dumps({"smoke": False, "stages": {}}))
    result = recipe_rounds.main(recipe_rounds.Args(str(tmp_path)))
    (found,) = result["stages"]["evasive"]["differences"]
    assert (found["round"], found["field"]) == (1, "success")
    assert result["stages"]["evasive"]["rounds_compared"] == 2 and list(result["stages"]) == ["evasive"]
    (tmp_path / RECORD).write_text(json.dumps({"smoke": True, "stages": {}}))
    with pytest.raises(SystemExit, match="was run with --smoke"):
        recipe_rounds.main(recipe_rounds.Args(str(tmp_path)))


def test_recipe_rounds_sets_another_seeds_rounds_beside_the_recorded_ones(tmp_path):
    import recipe_rounds

    recorded = recipe_rounds.recorded_rounds()["fields3"]
    rows = [{**r, "success": 0.5, "crashes": 0.25} for r in recorded]
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "fields3.log").write_text("\n".join(json.dumps(r) for r in rows[:2]) + "\n")
    (tmp_path / RECORD).write_text(json.dumps({"smoke": False, "seed_offset": 1, "stages": {}}))
    partial = recipe_rounds.main(recipe_rounds.Args(str(tmp_path)))["stages"]["fields3"]
    assert partial["rounds_flown"] == 2 and partial["success_flown"] == [0.5, 0.5]
    assert partial["success_recorded"] == [round(r["success"], 4) for r in recorded]
    assert partial["last_3_success_flown"] is None  # not read before the stage has flown all its rounds
    (tmp_path / "logs" / "fields3.log").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    done = recipe_rounds.main(recipe_rounds.Args(str(tmp_path)))
    stage = done["stages"]["fields3"]
    assert done["seed_offset"] == 1 and "differences" not in stage
    assert (stage["last_3_success_flown"], stage["last_3_crashes_flown"]) == (0.5, 0.25)
    assert stage["last_3_success_recorded"] == round(sum(r["success"] for r in recorded[-3:]) / 3, 4)


def test_ctrl_c_stops_the_recipe_with_its_finished_stages_recorded(tmp_path):
    """Ctrl-C reaches the driver and the stage it runs; the driver waits for the stage, then says how to go on."""
    import signal
    import subprocess
    import time

    out = tmp_path / "recipes"
    # As from a terminal: a runner started in the background would hand SIGINT on ignored, to every stage too.
    proc = subprocess.Popen([sys.executable, str(ROOT / "bench" / "recipes.py"), "--smoke", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 180
    while not (out / RECORD).is_file() and time.time() < deadline:  # the first stage done, the second started
        time.sleep(0.2)
    time.sleep(2)
    os.killpg(proc.pid, signal.SIGINT)
    text, _ = proc.communicate(timeout=180)
    assert proc.returncode == 1 and "interrupted; the stages done are in" in text
    assert list(json.loads((out / RECORD).read_text())["stages"]) == ["ring_sizes30"]
