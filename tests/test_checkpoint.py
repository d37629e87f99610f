"""Checkpoints: round trip, resume, every failure as a one-line CheckpointError, config validation."""

import csv
import json

import fake_swarm  # noqa: F401  (registers FakeSwarm-v0)
import gymnasium as gym
import numpy as np
import pytest
import torch
import tyro
from configs import flat_config

from swarm_mj.training.checkpoint import (
    FORMAT_VERSION,
    CheckpointError,
    check_compatible,
    load_checkpoint,
    load_policy,
    save_checkpoint,
)
from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig
from swarm_mj.training.train_config import TrainConfig
from swarm_mj.train import train

N = 3


def small_config(tmp_path, **kw) -> TrainConfig:
    base = dict(env_id="FakeSwarm-v0", obs="state", dynamics="point_mass", num_drones=N, num_obstacles=0,
                max_steps=20, total_steps=200, learning_starts=60, batch_size=32, checkpoint_every=100,
                updates_per_step=1.0,  # the counts below assume one update per env step
                out=str(tmp_path / "run"), torch_threads=1)
    return flat_config(**(base | kw))


def spaces():
    return (gym.spaces.Dict({"state": gym.spaces.Box(-5, 5, (N, 18), np.float32)}),
            gym.spaces.Box(-1, 1, (N, 2), np.float32))


def saved_agent(path, algo="sac", train_config: dict | None = None):
    obs_space, act_space = spaces()
    agent = OffPolicyAgent(obs_space, act_space, OffPolicyConfig(algo=algo))
    save_checkpoint(path, algo=algo, env_kwargs={"observation": "state", "dynamics": "point_mass", "num_drones": N},
                    obs_space=obs_space, act_space=act_space, train_config=train_config or {}, agent=agent.state_dict(),
                    counters={"env_steps": 7})
    return agent, obs_space


@pytest.mark.parametrize("algo", ["sac", "ddpg"])
def test_round_trip_and_load_policy(tmp_path, algo):
    agent, obs_space = saved_agent(tmp_path / "a.pt", algo)
    ckpt = load_checkpoint(tmp_path / "a.pt")
    assert ckpt["format_version"] == FORMAT_VERSION and ckpt["counters"]["env_steps"] == 7
    clone = OffPolicyAgent(*spaces(), OffPolicyConfig(algo=algo))
    clone.load_state_dict(ckpt["agent"])
    for a, b in zip(agent.critic.parameters(), clone.critic.parameters()):
        assert torch.equal(a, b)
    assert clone.alpha == agent.alpha
    policy = load_policy(tmp_path / "a.pt")
    obs = obs_space.sample()
    np.testing.assert_allclose(policy.act(obs), agent.act(obs, eval_mode=True), rtol=1e-6)
    assert (policy.algo, policy.observation, policy.dynamics) == (algo, "state", "point_mass")
    assert policy.env_kwargs["num_drones"] == N


def pixel_spaces():
    box = gym.spaces.Box(0, 255, (N, 36, 36), np.uint8)
    return (gym.spaces.Dict({"state": gym.spaces.Box(-5, 5, (N, 18), np.float32), "gray": box, "depth": box,
                             "proprio": gym.spaces.Box(-5, 5, (N, 6), np.float32)}), gym.spaces.Box(-1, 1, (N, 2), np.float32))


def test_encoder_channels_reach_the_convolutions_and_a_checkpoint_keeps_them(tmp_path):
    obs_space, act_space = pixel_spaces()
    agent = OffPolicyAgent(obs_space, act_space, OffPolicyConfig(encoder_channels=(8, 12, 4)))
    convs = [m for m in agent.actor.encoder.convs if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [8, 12, 4] and convs[0].in_channels == 2

    def saved(name: str, state: dict):
        save_checkpoint(tmp_path / name, algo="sac", env_kwargs={"observation": "pixels", "dynamics": "point_mass",
                        "num_drones": N}, obs_space=obs_space, act_space=act_space, train_config={}, agent=state,
                        counters={"env_steps": 1})
        return load_policy(tmp_path / name)

    obs = obs_space.sample()
    np.testing.assert_allclose(saved("p.pt", agent.state_dict()).act(obs), agent.act(obs, eval_mode=True), rtol=1e-6)
    # A config saved before the field existed builds Nature DQN's 32 64 64, which its weights fit.
    old = OffPolicyAgent(obs_space, act_space, OffPolicyConfig())
    old_state = old.state_dict()
    del old_state["config"]["encoder_channels"]
    np.testing.assert_allclose(saved("old.pt", old_state).act(obs), old.act(obs, eval_mode=True), rtol=1e-6)


def test_a_layer_norm_critic_survives_train_and_resume(tmp_path):
    cfg = small_config(tmp_path, critic_layer_norm=True, total_steps=100)
    train(cfg)
    ckpt = load_checkpoint(tmp_path / "run" / "checkpoints" / "latest.pt")
    assert ckpt["agent"]["config"]["critic_layer_norm"] is True
    assert any(key.startswith("norms.") for key in ckpt["agent"]["critic"])
    train(small_config(tmp_path, resume=str(tmp_path / "run"), total_steps=160))
    assert load_checkpoint(tmp_path / "run" / "policy.pt")["counters"]["env_steps"] == 160


def test_missing_corrupt_wrong_version_and_mismatched_raise_clear_errors(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    with pytest.raises(CheckpointError, match="neither policy.pt nor"):
        load_policy(tmp_path)
    (tmp_path / "bad.pt").write_bytes(b"\x00garbage\xffnot a checkpoint" * 10)
    with pytest.raises(CheckpointError, match="corrupt") as err:
        load_checkpoint(tmp_path / "bad.pt")
    assert "\n" not in str(err.value)
    saved_agent(tmp_path / "v.pt")
    ckpt = torch.load(tmp_path / "v.pt", weights_only=True)
    torch.save(ckpt | {"format_version": 999}, tmp_path / "v999.pt")
    with pytest.raises(CheckpointError, match="format version 999"):
        load_checkpoint(tmp_path / "v999.pt")
    other_obs = gym.spaces.Dict({"state": gym.spaces.Box(-5, 5, (5, 18), np.float32)})
    with pytest.raises(CheckpointError, match="spaces do not match"):
        check_compatible(ckpt, other_obs, gym.spaces.Box(-1, 1, (5, 2), np.float32), "sac")
    with pytest.raises(CheckpointError, match="algo"):
        check_compatible(ckpt, *spaces(), "ddpg")


def test_train_writes_outputs_and_resume_continues_counters(tmp_path):
    out = train(small_config(tmp_path, save_pool=True))
    for name in ("config.json", "metrics.csv", "policy.pt", "learning_curve.png", "checkpoints/latest.pt",
                 "checkpoints/pool.npz"):
        assert (out / name).is_file(), name
    assert list((out / "tb").iterdir())
    first = load_checkpoint(out / "checkpoints" / "latest.pt")
    assert first["counters"]["env_steps"] == 200 and first["counters"]["episodes"] == 10
    updates = first["agent"]["num_updates"]
    assert updates > 0

    out2 = train(small_config(tmp_path, total_steps=300, resume=str(out), save_pool=True))
    assert out2 == out
    second = load_checkpoint(out / "checkpoints" / "latest.pt")
    assert second["counters"]["env_steps"] == 300 and second["counters"]["episodes"] == 15
    assert second["agent"]["num_updates"] == updates + 100  # pool restored: updates resume at once
    with (out / "metrics.csv").open() as f:
        episodes = [int(r["episode"]) for r in csv.DictReader(f)]
    assert episodes == list(range(1, 16))
    assert json.loads((out / "config.json").read_text())["total_steps"] == 300
    assert load_policy(out).act({"state": np.zeros((N, 18), np.float32)}).shape == (N, 2)


def test_keep_checkpoints_keeps_each_one_by_its_env_steps(tmp_path):
    out = train(small_config(tmp_path, keep_checkpoints=True))
    kept = sorted((out / "checkpoints").glob("step_*.pt"))
    assert [p.name for p in kept] == ["step_100.pt", "step_200.pt"]
    early, last = (load_checkpoint(p) for p in kept)
    assert early["counters"]["env_steps"] == 100 and last["counters"]["env_steps"] == 200
    assert early["agent"]["num_updates"] < last["agent"]["num_updates"]
    latest = load_checkpoint(out / "checkpoints" / "latest.pt")
    assert latest["agent"]["num_updates"] == last["agent"]["num_updates"]
    assert not list((train(small_config(tmp_path, out=str(tmp_path / "plain"))) / "checkpoints").glob("step_*"))


def test_resume_without_pool_refills_before_updating(tmp_path):
    out = train(small_config(tmp_path))
    updates = load_checkpoint(out / "checkpoints" / "latest.pt")["agent"]["num_updates"]
    train(small_config(tmp_path, total_steps=300, resume=str(out)))
    after = load_checkpoint(out / "checkpoints" / "latest.pt")["agent"]["num_updates"]
    # >= 50 of the 100 new steps refill 150 transitions (fewer per step once drones crash), then 1 update per step.
    assert 0 < after - updates <= 100 - 150 // N + 1


def test_bad_config_values_and_cli_flags_raise():
    for bad, field in ((dict(algo="ppo2"), "algo"), (dict(obs="rgb"), "observation"), (dict(total_steps=0), "total_steps"),
                       (dict(gamma=1.0), "gamma"), (dict(num_envs=0), "num_envs"),
                       (dict(pool_size=10), "pool_size"), (dict(camera_size=(2, 2)), "camera_size"),
                       (dict(action_repeat=0), "action_repeat"), (dict(n_step=1.5), "n_step"),
                       (dict(render_every=3), "render_every=3"), (dict(save_pool="no"), "save_pool='no'"),
                       (dict(keep_checkpoints=1), "keep_checkpoints=1"),
                       (dict(augment=1), "augment=1"), (dict(critic_layer_norm="yes"), "critic_layer_norm"),
                       (dict(camera_fovy_deg=0.0), "camera_fovy_deg=0.0"),
                       (dict(encoder_channels=(16, 32)), "encoder_channels=\\(16, 32\\)")):
        with pytest.raises(ValueError, match=field):
            flat_config(**bad)
    with pytest.raises(ValueError, match="unknown train config keys"):
        TrainConfig.from_dict({"algo": "sac", "lr": 1})
    for argv in (["--algo", "ppo2"], ["--total-steps", "x"], ["--no-such-flag"], ["--env.observation", "rgb"],
                 ["--agent.algo", "ddpg"]):  # the algorithm is chosen by --algo alone
        with pytest.raises(SystemExit):
            tyro.cli(TrainConfig, args=argv)
    cfg = tyro.cli(TrainConfig, args=["--algo", "ddpg", "--num-envs", "2", "--env.num-cameras", "3"])
    assert (cfg.num_envs, cfg.env.num_cameras, cfg.agent_config().algo) == (2, 3, "ddpg")


def test_decision_defaults_per_algorithm_and_for_older_saved_configs():
    assert (TrainConfig().action_repeat, TrainConfig().n_step) == (4, 3)
    ppo = TrainConfig(algo="ppo", agent=OffPolicyConfig(action_repeat=8, n_step=5))  # the agent section is SAC/DDPG's
    assert (ppo.action_repeat, ppo.n_step) == (1, 1)
    # A flat config saved before these fields existed is an every-step, one-step-target run: keep it so.
    old = {"algo": "sac", "obs": "state", "actor_lr": 1e-3, "total_steps": 100}
    assert (TrainConfig.from_dict(old).action_repeat, TrainConfig.from_dict(old).n_step) == (1, 1)
    assert TrainConfig.from_dict(old | {"action_repeat": 4}).action_repeat == 4


@pytest.mark.parametrize("repeat", [1, 3])
def test_loaded_policy_holds_its_action_for_action_repeat_calls(tmp_path, repeat):
    saved_agent(tmp_path / "a.pt", "sac", train_config=flat_config(action_repeat=repeat).to_dict())
    policy = load_policy(tmp_path / "a.pt")
    obs_space = spaces()[0]
    obs_space.seed(1)
    actions = [policy.act(obs_space.sample()) for _ in range(2 * repeat)]
    for i in range(1, 2 * repeat):
        same = np.array_equal(actions[i], actions[i - 1])
        assert same == (i % repeat != 0), i  # a new decision exactly every `repeat` calls
    policy.reset()  # a new episode decides at once
    assert not np.array_equal(policy.act(obs_space.sample()), actions[-1])


def test_sigterm_checkpoints_and_stops_cleanly_then_resume_finishes(tmp_path, monkeypatch):
    import os
    import signal

    import swarm_mj.train as loop

    real = loop.record_episodes

    def record_then_terminate(stats, reward, terminated, truncated, infos, counters):
        if counters.env_steps == 120:
            os.kill(os.getpid(), signal.SIGTERM)  # as `kill PID` or a scheduler's preemption would
        return real(stats, reward, terminated, truncated, infos, counters)

    monkeypatch.setattr(loop, "record_episodes", record_then_terminate)
    out = train(small_config(tmp_path))
    assert not (out / "policy.pt").exists()  # stopped early: no final policy
    assert load_checkpoint(out / "checkpoints" / "latest.pt")["counters"]["env_steps"] == 120
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is removed again
    monkeypatch.setattr(loop, "record_episodes", real)
    train(small_config(tmp_path, resume=str(out)))
    assert load_checkpoint(out / "policy.pt")["counters"]["env_steps"] == 200


def test_train_cli_bad_resume_is_one_line_and_exit_code_2(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    (tmp_path / "run" / "checkpoints").mkdir(parents=True)
    (tmp_path / "run" / "checkpoints" / "latest.pt").write_bytes(b"not a checkpoint at all")
    script = Path(__file__).resolve().parent.parent / "train.py"
    for target, message in ((tmp_path / "missing", "checkpoint not found"), (tmp_path / "run", "is corrupt")):
        proc = subprocess.run([sys.executable, str(script), "--resume", str(target)], capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], proc.stderr


def test_a_stop_that_lands_in_a_save_waits_for_it_to_finish():
    import os
    import signal

    import pytest

    from swarm_mj.train import _interrupt, held_interrupts

    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        done = []
        with pytest.raises(KeyboardInterrupt):
            with held_interrupts():
                os.kill(os.getpid(), signal.SIGTERM)  # mid-write
                done.append("the rest of the save")
        assert done == ["the rest of the save"]
        with held_interrupts(deliver=False):  # the final save: the run is stopping anyway
            os.kill(os.getpid(), signal.SIGTERM)
        with pytest.raises(KeyboardInterrupt):  # outside a save it stops at once
            os.kill(os.getpid(), signal.SIGTERM)
    finally:
        signal.signal(signal.SIGTERM, previous)
