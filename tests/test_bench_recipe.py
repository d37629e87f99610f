"""bench/pixels_targets_recipe.py: the twelve stages of the three-target camera policy as one command."""

import json
import os
import string
import sys
from pathlib import Path

import pytest
import tyro

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import apf_student  # noqa: E402
from pixels_targets_recipe import RECORD, STAGES, Args, command, main  # noqa: E402

from swarm_mj.training.distill import DistillConfig  # noqa: E402


def placeholders(flags) -> set[str]:
    return {name for flag in flags for _, name, _, _ in string.Formatter().parse(flag) if name}


def test_each_stage_starts_only_from_stages_before_it():
    names = [s.name for s in STAGES]
    assert len(set(names)) == len(names)
    for i, stage in enumerate(STAGES):
        assert placeholders(stage.flags) <= set(names[:i]), stage.name
    # The chain is one: every stage but the last is read by a later one.
    read = set().union(*(placeholders(s.flags) for s in STAGES))
    assert read == set(names[:-1])


@pytest.mark.parametrize("smoke", [False, True])
def test_each_stage_command_is_one_its_tool_accepts(tmp_path, smoke):
    """Every command line parses with its tool's own CLI: a flag renamed in a tool fails here, not 3 hours in."""
    for stage in STAGES:
        argv = command(stage, tmp_path, smoke)[2:]
        if stage.tool == "apf_student":
            args = tyro.cli(apf_student.Args, args=argv)
            assert args.rounds == (1 if smoke else stage.rounds) and args.preset == "pixels" and args.reassign
            assert args.out == str(tmp_path / stage.name)
        else:
            cfg = tyro.cli(DistillConfig, args=argv)
            assert cfg.dagger.rounds == (1 if smoke else stage.rounds) and cfg.resume
            assert cfg.out_dir() == tmp_path / stage.name
            assert cfg.dagger.num_worlds == (2 if smoke else 8)
    last = tyro.cli(DistillConfig, args=command(STAGES[-1], tmp_path, smoke)[2:])
    assert last.keep_decisions and last.teacher == str(tmp_path / "evasive3")


def test_the_smoke_recipe_runs_every_stage_and_a_second_run_goes_on_from_the_record(tmp_path):
    out = tmp_path / "recipe"
    final = main(Args(out=str(out), smoke=True))
    assert final == out / "targets_cams" and (final / "policy.pt").is_file()
    record = json.loads((out / RECORD).read_text())
    assert record["smoke"] is True and list(record["stages"]) == [s.name for s in STAGES]
    for stage in STAGES:
        assert (out / stage.name / "policy.pt").is_file(), stage.name
    # A stage missing from the record runs again, and only it.
    del record["stages"]["targets_cams"]
    (out / RECORD).write_text(json.dumps(record))
    main(Args(out=str(out), smoke=True))
    runs = {s.name: (out / "logs" / f"{s.name}.log").read_text().count("\n$ ") + 1 for s in STAGES}
    assert runs == {s.name: 2 if s.name == "targets_cams" else 1 for s in STAGES}
    with pytest.raises(SystemExit, match="holds a smoke recipe"):
        main(Args(out=str(out)))


def test_a_failed_stage_ends_the_recipe_naming_it_and_its_log(tmp_path):
    out = tmp_path / "recipe"
    out.mkdir()
    # Every stage recorded done but the last, whose teacher directory is then missing.
    done = {s.name: {} for s in STAGES[:-1]}
    (out / RECORD).write_text(json.dumps({"smoke": True, "stages": done}))
    with pytest.raises(SystemExit, match=r"stage targets_cams exited 2; see .*targets_cams\.log"):
        main(Args(out=str(out), smoke=True))
    assert "evasive3" in (out / "logs" / "targets_cams.log").read_text()
    assert "targets_cams" not in json.loads((out / RECORD).read_text())["stages"]
