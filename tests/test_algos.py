"""DDPG, PPO and --pool independent through the real training loop on the fake swarm: outputs, resume,
checkpoints that evaluate through load_policy, per-drone pools, bad flag values. (Update maths are in
test_sac.py and test_ppo.py.)"""

import csv

import fake_swarm  # noqa: F401  (registers FakeSwarm-v0)
import gymnasium as gym
import numpy as np
import pytest
import torch
import tyro
from configs import flat_config

from swarm_mj.training.checkpoint import load_checkpoint, load_policy
from swarm_mj.training.independent import IndependentLearners
from swarm_mj.training.learners import build_learner
from swarm_mj.training.loop_parts import load_arrays
from swarm_mj.training.train_config import TrainConfig
from swarm_mj.train import train

N = 3
OUTPUTS = ("config.json", "metrics.csv", "policy.pt", "learning_curve.png", "checkpoints/latest.pt")


class IndexedFakeSwarm(fake_swarm.FakeSwarmEnv):
    """The fake swarm with each drone's index written into its state (column 3), so a pool's rows tell
    which drone wrote them."""

    def _obs(self):
        obs = super()._obs()
        obs["state"][:, 3] = np.arange(self.n)
        return obs


if "IndexedFakeSwarm-v0" not in gym.registry:
    gym.register("IndexedFakeSwarm-v0", entry_point=IndexedFakeSwarm)


def config(tmp_path, **kw) -> TrainConfig:
    base = dict(env_id="FakeSwarm-v0", obs="state", dynamics="point_mass", num_drones=N, num_obstacles=0,
                max_steps=20, total_steps=200, learning_starts=60, batch_size=32, rollout_steps=50,
                updates_per_step=1.0,  # the counts below assume one update per env step
                checkpoint_every=100, out=str(tmp_path / "run"), torch_threads=1)
    return flat_config(**(base | kw))


def episodes(out) -> list[int]:
    with (out / "metrics.csv").open() as f:
        return [int(r["episode"]) for r in csv.DictReader(f)]


@pytest.mark.parametrize("algo", ["ddpg", "ppo"])
def test_algo_trains_writes_outputs_resumes_and_evaluates(tmp_path, algo):
    out = train(config(tmp_path, algo=algo))
    for name in OUTPUTS:
        assert (out / name).is_file(), name
    assert list((out / "tb").iterdir())
    first = load_checkpoint(out / "checkpoints" / "latest.pt")
    assert first["algo"] == algo and first["counters"]["env_steps"] == 200 and first["counters"]["episodes"] >= 10
    assert first["agent"]["num_updates"] > 0  # PPO: 200 steps / rollout of 50 = 4 updates

    train(config(tmp_path, algo=algo, total_steps=300, resume=str(out)))
    second = load_checkpoint(out / "checkpoints" / "latest.pt")
    # Episodes end at 20 steps or earlier (all drones crashed), so there are at least 5 more.
    assert second["counters"]["env_steps"] == 300 and second["counters"]["episodes"] >= first["counters"]["episodes"] + 5
    assert second["agent"]["num_updates"] > first["agent"]["num_updates"]
    assert episodes(out) == list(range(1, second["counters"]["episodes"] + 1))
    policy = load_policy(out)
    assert policy.algo == algo
    action = policy.act({"state": np.zeros((N, 18), np.float32)})
    assert action.shape == (N, 2) and np.all(np.abs(action) <= 1)


def test_ppo_stores_the_shaped_reward_of_the_one_knob(tmp_path):
    cfg = config(tmp_path, algo="ppo", reward_scale=0.5, crash_penalty=-10.0)
    ppo = cfg.ppo
    assert (ppo.reward_scale, ppo.crash_penalty, ppo.minibatch_size) == (0.5, -10.0, 32)
    defaults = TrainConfig(algo="ppo").ppo  # paper Table 4
    assert (defaults.epochs, defaults.clip, defaults.gae_lambda, defaults.gamma, defaults.minibatch_size,
            defaults.actor_lr, defaults.critic_lr) == (10, 0.2, 0.99, 0.98, 500, 1e-4, 2e-4)


@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_independent_pool_one_learner_and_pool_per_drone(tmp_path, algo):
    cfg = config(tmp_path, algo=algo, pool="independent", env_id="IndexedFakeSwarm-v0", save_pool=True)
    out = train(cfg)
    ckpt = load_checkpoint(out / "checkpoints" / "latest.pt")
    drones = ckpt["agent"]["drones"]
    assert ckpt["agent"]["pool"] == "independent" and len(drones) == N
    assert all(d["num_updates"] > 0 for d in drones)
    actors = [torch.cat([p.flatten() for p in d["actor"].values()]) for d in drones]
    assert all(not torch.equal(actors[i], actors[j]) for i in range(N) for j in range(i + 1, N))
    if algo == "sac":
        pools = load_arrays(out / "checkpoints" / "pool.npz")
        for i in range(N):
            states = pools[f"drone{i}/obs/state"]
            assert len(states) > 0 and np.all(states[:, 3] == i)  # drone i's pool: only drone i's rows
            assert np.all(pools[f"drone{i}/next_obs/state"][:, 3] == i)
        assert sum(len(pools[f"drone{i}/action"]) for i in range(N)) <= N * cfg.total_steps
    # The checkpoint evaluates like any other: row i goes to drone i's actor.
    policy = load_policy(out)
    obs = {"state": np.random.default_rng(0).normal(size=(N, 18)).astype(np.float32)}
    action = policy.act(obs)
    assert action.shape == (N, 2)
    env = gym.make("IndexedFakeSwarm-v0", num_drones=N)
    learner = build_learner(cfg, env.observation_space, env.action_space, torch.device("cpu"))
    assert isinstance(learner, IndependentLearners) and len(learner.members) == N
    learner.load_state_dict(ckpt["agent"])
    for i, member in enumerate(learner.members):
        np.testing.assert_allclose(action[i:i + 1], member.act({"state": obs["state"][i:i + 1]}), rtol=1e-6)


def test_independent_resume_restores_every_member(tmp_path):
    out = train(config(tmp_path, pool="independent", save_pool=True))
    before = [d["num_updates"] for d in load_checkpoint(out / "checkpoints" / "latest.pt")["agent"]["drones"]]
    train(config(tmp_path, pool="independent", save_pool=True, total_steps=260, resume=str(out)))
    ckpt = load_checkpoint(out / "checkpoints" / "latest.pt")
    after = [d["num_updates"] for d in ckpt["agent"]["drones"]]
    assert ckpt["counters"]["env_steps"] == 260
    assert after == [b + 60 for b in before]  # pools restored: every member updates once per new step


def test_bad_flag_values_raise_naming_the_value(capsys):
    for bad, value in ((dict(pool="mixed"), "mixed"), (dict(algo="a2c"), "a2c"), (dict(ppo_epochs=0), "epochs")):
        with pytest.raises(ValueError, match=value):
            flat_config(**bad)
    for argv, value in ((["--pool", "mixed"], "mixed"), (["--algo", "a2c"], "a2c")):
        with pytest.raises(SystemExit):
            tyro.cli(TrainConfig, args=argv)
        assert value in capsys.readouterr().err
    cfg = tyro.cli(TrainConfig, args=["--algo", "ppo", "--pool", "independent", "--ppo.epochs", "3"])
    assert (cfg.algo, cfg.pool, cfg.ppo.epochs) == ("ppo", "independent", 3)
