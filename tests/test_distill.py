"""Distillation of a state SAC run into a pixel actor: the student is a pixel SAC run with the teacher's
critic, imitation lowers its error to the teacher, train.py continues it, bad inputs are refused."""

import csv
import dataclasses

import numpy as np
import pytest
import torch
from configs import flat_config

from swarm_mj.training.checkpoint import CheckpointError, load_checkpoint, load_policy
from gymnasium.vector import AutoresetMode

from swarm_mj.training.decision_set import DecisionSet
from swarm_mj.training.distill import (
    DistillConfig,
    build_student,
    collect,
    distill,
    fit,
    imitation_loss,
    load_teacher,
    student_config,
    teacher_label,
)
from swarm_mj.rl.offpolicy import per_agent_shapes
from swarm_mj.training.train_config import DaggerConfig, TrainConfig
from swarm_mj.train import make_env, make_envs, train

SMALL_ENV = dict(dynamics="point_mass", num_drones=2, num_obstacles=1, max_steps=30)


@pytest.fixture(scope="module")
def teacher_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("teacher") / "run"
    # The student flies the teacher's env in pixel mode: its cameras are the teacher's env's.
    train(flat_config(obs="state", total_steps=120, learning_starts=40, batch_size=16, checkpoint_every=60,
                      camera_size=(36, 36), out=str(out), torch_threads=1, **SMALL_ENV))
    return out


def small_distill(teacher, out, **kw) -> DistillConfig:
    dagger = dict(rounds=2, steps_per_round=40, updates_per_round=4, batch_size=16) | kw
    return DistillConfig(teacher=str(teacher), out=str(out), dagger=DaggerConfig(**dagger), torch_threads=1)


def test_student_is_a_pixel_sac_run_with_the_teachers_critic(teacher_dir, tmp_path):
    out = distill(small_distill(teacher_dir, tmp_path / "student"))
    teacher = load_checkpoint(teacher_dir / "policy.pt")
    student = load_checkpoint(out / "policy.pt")
    assert (student["algo"], student["observation"]) == ("sac", "pixels")
    assert student["obs_shapes"]["gray"] == [2, 36, 36]
    for name in ("critic", "critic_target"):
        for key, value in teacher["agent"][name].items():
            assert torch.equal(student["agent"][name][key], value), (name, key)
    assert torch.equal(student["agent"]["log_alpha"], teacher["agent"]["log_alpha"])
    counters = student["counters"]
    assert counters["teacher_env_steps"] == teacher["counters"]["env_steps"]
    assert counters["env_steps"] == counters["teacher_env_steps"] + counters["distill_env_steps"]
    with (out / "distill.csv").open() as f:
        rounds = list(csv.DictReader(f))
    assert [r["flown_by"] for r in rounds] == ["teacher", "student"]
    assert counters["distill_env_steps"] == sum(int(r["env_steps"]) for r in rounds) >= 80
    env = make_env("swarm_mj/RoundUp-v0", student["env_kwargs"])
    obs, _ = env.reset(seed=3)
    action = load_policy(out).act(obs)
    env.close()
    assert action.shape == (2, 2) and np.all(np.abs(action) <= 1.0)


def test_the_student_flies_the_teachers_env_in_pixel_mode(teacher_dir, tmp_path):
    """Cameras and proprio come from the teacher's env section: a teacher trained with
    proprio_neighbours (no effect on its own state) gives a student that reads its neighbours."""
    plain = student_config(load_teacher(str(teacher_dir)), small_distill(teacher_dir, tmp_path / "a"))
    assert (plain.obs, plain.env.camera_size, plain.env.proprio_neighbours) == ("pixels", (36, 36), False)
    ckpt = load_teacher(str(teacher_dir))
    cfg = TrainConfig.from_dict(ckpt["train_config"])
    ckpt["train_config"] = cfg.replace(env=cfg.env.replace(proprio_neighbours=True)).to_dict()
    shared = student_config(ckpt, small_distill(teacher_dir, tmp_path / "b"))
    assert shared.env.proprio_neighbours and shared.out == str(tmp_path / "b")
    env = make_env(shared.env_id, shared.env_kwargs())
    assert env.observation_space["proprio"].shape == (2, 14)
    env.close()


def test_a_stopped_dagger_stage_goes_on_at_its_next_round_and_ends_as_an_unstopped_one(teacher_dir, tmp_path,
                                                                                      monkeypatch):
    whole = distill(small_distill(teacher_dir, tmp_path / "whole", rounds=3))
    import swarm_mj.training.distill as module

    fits = []

    def stopped_in_round_2(*args, **kwargs):
        fits.append(1)
        if len(fits) == 3:
            raise KeyboardInterrupt
        return fit(*args, **kwargs)

    monkeypatch.setattr(module, "fit", stopped_in_round_2)
    with pytest.raises(KeyboardInterrupt):
        distill(small_distill(teacher_dir, tmp_path / "stopped", rounds=3))
    monkeypatch.setattr(module, "fit", fit)
    kept = tmp_path / "stopped" / "dagger"
    assert sorted(p.name for p in kept.iterdir()) == ["progress.pt", "round_000.npz", "round_001.npz", "round_002.npz"]
    with pytest.raises(CheckpointError, match="updates_per_round"):  # its rounds were fitted otherwise
        distill(dataclasses.replace(small_distill(teacher_dir, tmp_path / "stopped", rounds=3, updates_per_round=5),
                                    resume=True))
    resumed = distill(dataclasses.replace(small_distill(teacher_dir, tmp_path / "stopped", rounds=3), resume=True))
    assert not kept.exists()  # the stage is done: its rounds are not kept
    a, b = load_checkpoint(whole / "policy.pt"), load_checkpoint(resumed / "policy.pt")
    for key, value in a["agent"]["actor"].items():
        assert torch.equal(b["agent"]["actor"][key], value), key
    assert a["counters"]["env_steps"] == b["counters"]["env_steps"]

    def table(out):
        with (out / "distill.csv").open() as f:
            return [{k: v for k, v in row.items() if k != "wall_seconds"} for row in csv.DictReader(f)]

    assert table(resumed) == table(whole) and len(table(whole)) == 3


def test_imitation_lowers_the_students_error_to_the_teacher(teacher_dir, tmp_path):
    cfg = small_distill(teacher_dir, tmp_path / "s")
    teacher_ckpt = load_teacher(cfg.teacher)
    train_cfg = student_config(teacher_ckpt, cfg)
    envs = make_envs(train_cfg, AutoresetMode.DISABLED)
    teacher, student = build_student(teacher_ckpt, envs.single_observation_space, envs.single_action_space,
                                     torch.device("cpu"))
    data = DecisionSet(200, per_agent_shapes(envs.single_observation_space), 2)
    from tqdm import tqdm

    collect(envs, teacher, student, data, 60, train_cfg.action_repeat, False, np.random.default_rng(0), tqdm(disable=True))
    envs.close()
    obs, mean, log_std = data.sample(np.arange(data.size), student.device)

    def error() -> float:
        student.actor.eval()  # no augmentation: the same images before and after
        with torch.no_grad():
            return imitation_loss(student, obs, mean, log_std).item()

    before = error()
    fit(student, torch.optim.Adam(student.actor.parameters(), lr=1e-3), data, 150, 16, np.random.default_rng(1))
    assert error() < 0.3 * before


def test_batched_flights_record_the_decisions_of_each_episode_flown_alone(teacher_dir, tmp_path):
    """DAgger over B = 3 worlds (--dagger.num-worlds 3): every episode it starts, each from its own
    seed, gives the decisions and labels that episode gives in a single env, and each runs to its end."""
    from tqdm import tqdm

    teacher_ckpt = load_teacher(str(teacher_dir))
    train_cfg = student_config(teacher_ckpt, small_distill(teacher_dir, tmp_path / "s", num_worlds=3))
    assert train_cfg.num_worlds == 3
    envs = make_envs(train_cfg, AutoresetMode.DISABLED)
    space = envs.single_observation_space
    teacher, student = build_student(teacher_ckpt, space, envs.single_action_space, torch.device("cpu"))
    seeds, reset = [], envs.reset

    def recording_reset(seed=None, options=None):
        mask = np.ones(3, bool) if options is None else options["reset_mask"]
        seeds.extend(s for s, m in zip(seed, mask) if m and s is not None)  # None: an idle world's restart
        return reset(seed=seed, options=options)

    envs.reset = recording_reset
    data = DecisionSet(2000, per_agent_shapes(space), 2)
    stats = collect(envs, teacher, student, data, 100, train_cfg.action_repeat, False, np.random.default_rng(0),
                    tqdm(disable=True))
    envs.close()
    alone, steps = DecisionSet(2000, per_agent_shapes(space), 2), 0
    env = make_env(train_cfg.env_id, train_cfg.env_kwargs())
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        out, age, over = ~info["present"], 0, False
        while not over:
            if age % train_cfg.action_repeat == 0:
                mean, log_std = teacher_label(teacher, obs["state"])
                alone.add(obs, np.flatnonzero(~out), mean, log_std)
                action = np.tanh(mean)
            obs, _, terminated, truncated, info = env.step(action)
            out, age, steps, over = info["crashed"] | ~info["present"], age + 1, steps + 1, terminated or truncated
    env.close()
    assert stats["episodes"] == len(seeds) > 3 and stats["env_steps"] == steps >= 100
    assert data.size == alone.size

    def rows(d):  # every decision as bytes, in a fixed order (the worlds interleave them)
        return sorted(b"".join(v[i].tobytes() for v in (d.obs | d.labels).values()) for i in range(d.size))

    assert rows(data) == rows(alone)


def test_train_resumes_a_distilled_student(teacher_dir, tmp_path):
    out = distill(small_distill(teacher_dir, tmp_path / "student", rounds=1))
    start = load_checkpoint(out / "checkpoints" / "latest.pt")["counters"]["env_steps"]
    train(TrainConfig(resume=str(out), total_steps=start + 20, torch_threads=1))  # the saved config rules
    resumed = load_checkpoint(out / "policy.pt")
    assert resumed["counters"]["env_steps"] == start + 20
    assert resumed["observation"] == "pixels"


def test_a_pixel_or_missing_teacher_is_refused(teacher_dir, tmp_path):
    student = distill(small_distill(teacher_dir, tmp_path / "student", rounds=1))
    with pytest.raises(CheckpointError, match="needs a state-observation policy"):
        load_teacher(str(student))
    with pytest.raises(CheckpointError, match="not found"):
        load_teacher(str(tmp_path / "nothing.pt"))


def test_the_rounds_fly_from_the_dagger_starts_when_given_else_the_runs(teacher_dir, tmp_path, monkeypatch):
    import swarm_mj.train

    flown = []  # distill imports make_envs from swarm_mj.train when it runs
    monkeypatch.setattr(swarm_mj.train, "make_envs", lambda cfg, mode: flown.append(cfg) or make_envs(cfg, mode))
    own = TrainConfig.from_dict(load_teacher(str(teacher_dir))["train_config"]).env.approach_range
    distill(small_distill(teacher_dir, tmp_path / "a", rounds=1))
    out = distill(small_distill(teacher_dir, tmp_path / "b", rounds=1, approach_range=[8, 9]))
    assert [cfg.env.approach_range for cfg in flown] == [own, (8.0, 9.0)] and own != (8.0, 9.0)
    env = make_env(flown[1].env_id, flown[1].env_kwargs())
    _, info = env.reset(seed=0)
    env.close()
    gap = np.linalg.norm(np.mean(info["positions"][:, :2], axis=0) - info["target_position"][:2])
    assert 8.0 <= gap <= 9.0  # the swarm's centre starts where the rounds were told to
    assert load_checkpoint(out / "policy.pt")["env_kwargs"]["approach_range"] == list(own)  # the run keeps its own


def test_the_rounds_fly_the_dagger_targets_when_given_and_the_student_keeps_the_runs(teacher_dir, tmp_path, monkeypatch):
    import swarm_mj.train

    flown = []
    monkeypatch.setattr(swarm_mj.train, "make_envs", lambda cfg, mode: flown.append(cfg) or make_envs(cfg, mode))
    own = TrainConfig.from_dict(load_teacher(str(teacher_dir))["train_config"]).env
    out = distill(small_distill(teacher_dir, tmp_path / "mix", rounds=1, scenario_mix=["static", "dynamic", "dynamic"]))
    assert flown[0].env.scenario_mix == ("static", "dynamic", "dynamic") != own.scenario_mix
    assert flown[0].env.replace(scenario_mix=own.scenario_mix) == own.replace(observation="pixels")  # nothing else changed
    saved = load_checkpoint(out / "policy.pt")["env_kwargs"]
    assert tuple(saved["scenario_mix"]) == own.scenario_mix  # the run keeps its own


@pytest.mark.parametrize("value", [(), ("statik",), "static"])
def test_bad_dagger_targets_are_refused_by_name(value):
    with pytest.raises(ValueError, match="scenario_mix"):
        DaggerConfig(scenario_mix=value)


@pytest.mark.parametrize("value", [(1.0, 21.0), (9.0, 8.0), (16.0, 40.0)])
def test_bad_dagger_starts_are_refused_by_name(value):
    with pytest.raises(ValueError, match="approach_range"):
        DaggerConfig(approach_range=value)


@pytest.mark.parametrize("field, value", [("rounds", 0), ("steps_per_round", -5), ("batch_size", 1.5), ("lr", float("nan"))])
def test_bad_distill_settings_name_the_field(field, value, teacher_dir):
    with pytest.raises(ValueError, match=field):
        DaggerConfig(**{field: value})


@pytest.mark.parametrize("value", [0, 2.5])
def test_a_bad_world_count_names_the_field(value):
    with pytest.raises(ValueError, match="num_worlds"):
        DaggerConfig(num_worlds=value)


def test_more_rounds_continue_a_finished_student(teacher_dir, tmp_path):
    first = distill(small_distill(teacher_dir, tmp_path / "first", rounds=1))
    before = load_checkpoint(first / "policy.pt")
    cfg = small_distill(teacher_dir, tmp_path / "more", rounds=1, updates_per_round=1, lr=1e-12)
    more = distill(dataclasses.replace(cfg, init_actor=str(first)))
    after = load_checkpoint(more / "policy.pt")
    with (more / "distill.csv").open() as f:
        assert next(csv.DictReader(f))["flown_by"] == "student"  # no teacher round: the student flies
    counters = after["counters"]
    assert counters["teacher_env_steps"] == before["counters"]["teacher_env_steps"]
    assert counters["distill_env_steps"] > before["counters"]["distill_env_steps"]
    for name, weight in before["agent"]["actor"].items():  # started from it (lr ~0: still equal)
        assert torch.allclose(after["agent"]["actor"][name], weight, atol=1e-6), name
    with pytest.raises(CheckpointError, match="not a pixel run"):
        distill(dataclasses.replace(cfg, init_actor=str(teacher_dir)))


def test_a_student_for_a_mission_orders_teacher_goes_on_from_one_without_the_order_widened(teacher_dir, tmp_path):
    ordered = tmp_path / "ordered_teacher"
    train(flat_config(obs="state", total_steps=60, learning_starts=40, batch_size=16, checkpoint_every=60,
                      camera_size=(36, 36), out=str(ordered), torch_threads=1, mission_slots=True, mission_route=True,
                      **SMALL_ENV))
    first = distill(small_distill(teacher_dir, tmp_path / "first", rounds=1))
    cfg = small_distill(ordered, tmp_path / "widened", rounds=1, updates_per_round=1, lr=1e-12)
    widened = distill(dataclasses.replace(cfg, init_actor=str(first)))
    before, after = (load_checkpoint(run / "policy.pt")["agent"]["actor"]["trunk.0.weight"] for run in (first, widened))
    assert after.shape[1] == before.shape[1] + 4  # the slot's and the route corner's proprio entries
    torch.testing.assert_close(after[:, :-4], before, atol=1e-6, rtol=0)
    assert after[:, -4:].abs().max() < 1e-6
    with pytest.raises(CheckpointError, match="observation shapes per drone"):  # without the order: not widened
        distill(dataclasses.replace(small_distill(teacher_dir, tmp_path / "narrow", rounds=1), init_actor=str(widened)))


def test_kept_decisions_are_learnt_from_again_by_a_stage_started_from_the_run(teacher_dir, tmp_path):
    plain = distill(small_distill(teacher_dir, tmp_path / "plain", rounds=1))
    assert not (plain / "decisions").exists() and not (plain / "dagger").exists()  # nothing kept unless asked
    cfg = small_distill(teacher_dir, tmp_path / "first", rounds=1)
    first = distill(dataclasses.replace(cfg, keep_decisions=True))
    assert [p.name for p in (first / "decisions").iterdir()] == ["round_000.npz"] and not (first / "dagger").exists()
    with (first / "distill.csv").open() as f:
        first_rows = int(next(csv.DictReader(f))["decisions"])
    more = distill(dataclasses.replace(small_distill(teacher_dir, tmp_path / "more", rounds=1), keep_decisions=True,
                                       init_actor=str(first)))
    with (more / "distill.csv").open() as f:
        more_rows = int(next(csv.DictReader(f))["decisions"])
    with np.load(first / "decisions" / "round_000.npz") as kept, np.load(more / "decisions" / "round_000.npz") as new:
        assert more_rows == first_rows + len(new["mean"])  # learnt from the first run's decisions and its own
        with np.load(more / "decisions" / "earlier_000.npz") as again:
            assert np.array_equal(again["gray"], kept["gray"]) and np.array_equal(again["mean"], kept["mean"])
    with pytest.raises(ValueError, match="keep_decisions"):
        dataclasses.replace(cfg, keep_decisions="yes")
