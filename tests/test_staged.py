"""A pixel run with a teacher stage: state teacher -> DAgger -> asymmetric SAC, as one train() call."""

import dataclasses

import pytest
from configs import flat_config

from swarm_mj.training.checkpoint import load_checkpoint
from swarm_mj.training.train_config import DaggerConfig, TrainConfig
from swarm_mj.train import train

DAGGER = DaggerConfig(teacher_steps=100, rounds=2, steps_per_round=40, updates_per_round=4, batch_size=16)


def staged(tmp_path, total_steps: int) -> TrainConfig:
    cfg = flat_config(obs="pixels", camera_size=(36, 36), dynamics="point_mass", num_drones=2, num_obstacles=1,
                      max_steps=30,
                      learning_starts=40, batch_size=16, checkpoint_every=40, torch_threads=1,
                      total_steps=total_steps, out=str(tmp_path / "run"))
    return cfg.replace(dagger=DAGGER)


def test_one_call_trains_a_teacher_distils_it_and_goes_on_with_sac(tmp_path):
    out = train(staged(tmp_path, DAGGER.env_steps + 100))  # rounds end their episodes: > env_steps
    teacher = load_checkpoint(out / "teacher" / "policy.pt")
    assert teacher["observation"] == "state" and teacher["counters"]["env_steps"] == 100
    with (out / "distill.csv").open() as f:
        assert len(f.readlines()) == 1 + DAGGER.rounds
    final = load_checkpoint(out / "policy.pt")
    assert final["observation"] == "pixels" and final["counters"]["env_steps"] == DAGGER.env_steps + 100
    assert TrainConfig.from_dict(final["train_config"]).dagger == DAGGER


@pytest.fixture
def worlds_flown(monkeypatch) -> list[int]:
    """The number of worlds each DAgger round flies, appended as the rounds run."""
    import swarm_mj.training.distill as distill

    flown, collect = [], distill.collect

    def counting(envs, *args, **kwargs):
        flown.append(envs.num_envs)
        return collect(envs, *args, **kwargs)

    monkeypatch.setattr(distill, "collect", counting)
    return flown


def teacher_worlds(out) -> int:
    return TrainConfig.from_dict(load_checkpoint(out / "teacher" / "policy.pt")["train_config"]).num_worlds


def test_num_worlds_flies_the_teacher_and_the_dagger_rounds_on_batched_worlds(tmp_path, worlds_flown):
    out = train(staged(tmp_path, DAGGER.env_steps).replace(num_worlds=3))
    assert teacher_worlds(out) == 3 and worlds_flown == [3] * DAGGER.rounds
    assert load_checkpoint(out / "policy.pt")["counters"]["env_steps"] >= DAGGER.env_steps


def test_dagger_num_worlds_flies_only_the_rounds_on_batched_worlds(tmp_path, worlds_flown):
    out = train(staged(tmp_path, DAGGER.env_steps).replace(dagger=dataclasses.replace(DAGGER, num_worlds=3)))
    assert teacher_worlds(out) == 1 and worlds_flown == [3] * DAGGER.rounds


def test_an_interrupted_staged_run_resumes_without_retraining_the_teacher(tmp_path):
    out = train(staged(tmp_path, DAGGER.env_steps))
    teacher_file = out / "teacher" / "policy.pt"
    stamp = teacher_file.stat().st_mtime_ns
    (out / "distill.csv").unlink()  # as if stopped during the DAgger stage
    (out / "policy.pt").unlink()
    train(TrainConfig(resume=str(out), total_steps=DAGGER.env_steps))
    assert teacher_file.stat().st_mtime_ns == stamp
    assert load_checkpoint(out / "policy.pt")["observation"] == "pixels"


def test_a_stop_in_the_dagger_stage_keeps_the_teacher_and_says_how_to_go_on(tmp_path, monkeypatch, capsys):
    import swarm_mj.training.distill

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(swarm_mj.training.distill, "distill", stopped)
    out = train(staged(tmp_path, DAGGER.env_steps))
    assert (out / "teacher" / "policy.pt").is_file() and not (out / "policy.pt").exists()
    assert f"0 finished DAgger rounds are kept; `train.py --resume {out}` goes on at round 0" in capsys.readouterr().out


def test_a_teacher_stage_needs_pixels_and_sac():
    with pytest.raises(ValueError, match="dagger.teacher_steps=100 is not allowed"):
        flat_config(obs="state").replace(dagger=DAGGER)
    with pytest.raises(ValueError, match="algo='ddpg'"):
        flat_config(algo="ddpg").replace(dagger=DAGGER)


def actors_equal(a, b, name: str) -> bool:
    import torch

    x, y = (load_checkpoint(run / name)["agent"]["actor"] for run in (a, b))
    return all(torch.equal(x[k], y[k]) for k in x)


@pytest.mark.parametrize("stage", ["teacher", "dagger"])
def test_a_staged_run_stopped_and_resumed_gives_the_policy_of_one_never_stopped(tmp_path, monkeypatch, stage):
    import os
    import signal

    import swarm_mj.train as loop
    import swarm_mj.training.distill as distill

    whole = train(staged(tmp_path / "whole", DAGGER.env_steps))
    record, collect, calls = loop.record_episodes, distill.collect, []

    def terminate_mid_teacher(stats, reward, terminated, truncated, infos, counters):
        if counters.env_steps == 57:  # mid-episode, after the teacher's first checkpoint and updates
            os.kill(os.getpid(), signal.SIGTERM)
        return record(stats, reward, terminated, truncated, infos, counters)

    def terminate_in_the_second_round(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGTERM)  # lands in the round's flights
        return collect(*args, **kwargs)

    if stage == "teacher":
        monkeypatch.setattr(loop, "record_episodes", terminate_mid_teacher)
    else:
        monkeypatch.setattr(distill, "collect", terminate_in_the_second_round)
    stopped = train(staged(tmp_path / "stopped", DAGGER.env_steps))
    assert not (stopped / "policy.pt").exists()
    monkeypatch.setattr(loop, "record_episodes", record)
    monkeypatch.setattr(distill, "collect", collect)
    train(TrainConfig(resume=str(stopped), total_steps=DAGGER.env_steps))
    assert actors_equal(whole, stopped, "teacher/policy.pt") and actors_equal(whole, stopped, "policy.pt")
