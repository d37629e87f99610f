"""A staged pixel run teaches DAgger the best of its state teacher's last checkpoints, chosen by flights."""

import dataclasses
import json

import pytest
import torch
from test_staged import DAGGER, staged

import swarm_mj.training.teacher_pick as teacher_pick
from swarm_mj.training.checkpoint import load_checkpoint
from swarm_mj.training.staged import teacher_config
from swarm_mj.training.train_config import DaggerConfig
from swarm_mj.train import train

def flight(env_steps, success, crashed):
    return {"checkpoint": f"step_{env_steps}.pt", "env_steps": env_steps, "success": success, "crashed_drones": crashed}


def test_the_best_flight_rounds_up_most_then_crashes_least_then_is_the_later():
    assert best_steps([flight(10, 0.9, 0), flight(20, 0.99, 5), flight(30, 0.95, 0)]) == 20
    assert best_steps([flight(10, 0.9, 1), flight(20, 0.9, 3), flight(30, 0.9, 2)]) == 10
    assert best_steps([flight(10, 0.9, 1), flight(20, 0.9, 1)]) == 20


def best_steps(flights):
    return teacher_pick.best(flights)["env_steps"]


def test_candidates_are_the_last_kept_checkpoints_in_env_step_order(tmp_path):
    kept = tmp_path / "checkpoints"
    kept.mkdir()
    for name in ("step_5.pt", "step_90000.pt", "step_100000.pt", "latest.pt", "step_x.pt", "pool.npz"):
        (kept / name).touch()
    assert [p.name for _, p in teacher_pick.candidates(tmp_path, 2)] == ["step_90000.pt", "step_100000.pt"]
    assert [p.name for _, p in teacher_pick.candidates(tmp_path, 9)] == ["step_5.pt", "step_90000.pt", "step_100000.pt"]


def picking(tmp_path, pick_from=2):
    cfg = staged(tmp_path, DAGGER.env_steps)
    return cfg.replace(dagger=dataclasses.replace(cfg.dagger, pick_from=pick_from, pick_episodes=2))


def test_a_staged_run_teaches_the_flown_best_checkpoint_with_the_whole_teacher_budget(tmp_path, monkeypatch):
    rates = {"step_80.pt": 1.0, "step_100.pt": 0.5}  # the last checkpoint flies worse than the one before
    real_fly = teacher_pick.fly
    monkeypatch.setattr(teacher_pick, "fly", lambda path, *a: {**real_fly(path, *a), "success": rates[path.name]})
    out = train(picking(tmp_path))
    teacher = out / "teacher"
    record = json.loads((teacher / "pick.json").read_text())
    assert [f["checkpoint"] for f in record["flights"]] == ["step_80.pt", "step_100.pt"]
    assert record["chosen"] == "step_80.pt" and all(f["episodes"] == 2 for f in record["flights"])
    picked, chosen = load_checkpoint(teacher / "picked.pt"), load_checkpoint(teacher / "checkpoints" / "step_80.pt")
    for key, value in chosen["agent"]["actor"].items():
        assert torch.equal(picked["agent"]["actor"][key], value), key
    assert picked["counters"]["env_steps"] == DAGGER.teacher_steps and picked["counters"]["picked_env_steps"] == 80
    student = load_checkpoint(out / "policy.pt")
    assert student["counters"]["teacher_env_steps"] == DAGGER.teacher_steps  # the budget counts in full
    final = load_checkpoint(teacher / "policy.pt")["agent"]["critic"]
    for key, value in chosen["agent"]["critic"].items():  # the student's critic is the picked teacher's
        assert torch.equal(student["agent"]["critic"][key], value) and not torch.equal(final[key], value), key


def test_a_resumed_run_reuses_its_pick_without_flying_again(tmp_path, monkeypatch):
    out = train(picking(tmp_path))
    (out / "distill.csv").unlink()  # as if stopped during the DAgger stage
    monkeypatch.setattr(teacher_pick, "fly", lambda *a: pytest.fail("the pick flew again"))
    assert teacher_pick.pick_teacher(out / "teacher", picking(tmp_path).dagger, "static") == out / "teacher" / "picked.pt"


def test_flights_count_successes_and_crashed_drones_of_real_episodes(tmp_path):
    out = train(picking(tmp_path, pick_from=1))
    flown = teacher_pick.fly(out / "teacher" / "policy.pt", "static", 2, 700_000)
    assert flown["episodes"] == 2 and 0.0 <= flown["success"] <= 1.0 and 0 <= flown["crashed_drones"] <= 4
    assert not (out / "teacher" / "picked.pt").exists()  # pick_from=1: the last checkpoint, unflown


def test_pick_from_keeps_the_teachers_checkpoints_and_needs_them(tmp_path):
    assert teacher_config(picking(tmp_path), tmp_path / "t").keep_checkpoints
    assert not teacher_config(picking(tmp_path, pick_from=1), tmp_path / "t").keep_checkpoints
    (tmp_path / "t" / "checkpoints").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="dagger.pick_from=2 needs the teacher's kept checkpoints"):
        teacher_pick.pick_teacher(tmp_path / "t", picking(tmp_path).dagger, "static")


@pytest.mark.parametrize("field, value", [("pick_from", 0), ("pick_episodes", 0), ("pick_seed", -1), ("pick_seed", 1.5)])
def test_bad_pick_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"{field}={value!r} is not allowed"):
        DaggerConfig(**{field: value})
