"""One short end-to-end learning check: SAC through the real training loop on the fake swarm (3 drones
that must fly to a target) beats a random policy's team return by a clear margin."""

import csv

import fake_swarm  # noqa: F401  (registers FakeSwarm-v0)
import gymnasium as gym
import numpy as np
from configs import flat_config

from swarm_mj.train import train


def random_team_return(episodes: int = 30) -> float:
    env = gym.make("FakeSwarm-v0", num_drones=3, max_steps=20)
    env.action_space.seed(0)
    totals = []
    for ep in range(episodes):
        env.reset(seed=ep)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total, done = total + reward, terminated or truncated
        totals.append(total)
    return float(np.mean(totals))


def test_sac_beats_random_on_the_fake_swarm(tmp_path):
    cfg = flat_config(env_id="FakeSwarm-v0", obs="state", dynamics="point_mass", num_drones=3, num_obstacles=0,
                      max_steps=20, total_steps=2500, learning_starts=600, batch_size=128, actor_lr=1e-3,
                      critic_lr=1e-3, alpha_lr=1e-3, checkpoint_every=10_000, out=str(tmp_path / "run"),
                      torch_threads=1, reward_scale=0.01, crash_penalty=-5000.0,  # the knobs it was calibrated on
                      updates_per_step=1.0)
    out = train(cfg)
    with (out / "metrics.csv").open() as f:
        returns = [float(r["team_return"]) for r in csv.DictReader(f)]
    baseline = random_team_return()
    learnt = float(np.mean(returns[-20:]))
    # Random flight hovers around the start (~ -30 to -40 per team episode); flying straight in is ~ -10.
    assert learnt > baseline + 0.4 * abs(baseline), (learnt, baseline)
