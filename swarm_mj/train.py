"""The training loop: config -> vector env -> shared experience pool -> learner -> checkpoint.

Every drone of every env is one writer to the pool (stream id = env * N + drone). Each env step:
act (random until the first update, then the shared policy), step all envs, write one transition per
drone that was still flying, update the learner `updates_per_step` times per env step once the pool
holds `learning_starts` transitions, log finished episodes, checkpoint periodically.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import random
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from swarm_mj.rl.buffer import FramePool, StatePool, make_pool
from swarm_mj.rl.checkpoint import (atomic_write, atomic_write_text, check_compatible, load_checkpoint, rng_state,
                                    save_checkpoint, set_rng_state)
from swarm_mj.rl.offpolicy import OffPolicyAgent
from swarm_mj.rl.train_config import TrainConfig

METRIC_FIELDS = ("env_step", "episode", "team_return", "success", "steps", "crashes", "wall_seconds")
INFO_KEYS = ("agent_rewards", "crashed", "rounded_up")  # what the loop reads of the env's step info
RUNTIME_FIELDS = ("total_steps", "device", "num_envs", "save_pool", "resume", "out")  # a resume may change these


@dataclass
class Counters:
    env_steps: int = 0
    episodes: int = 0
    wall_seconds: float = 0.0
    update_debt: float = 0.0  # fractional updates owed (updates_per_step < 1)


@dataclass
class EpisodeStats:
    """Running per-env episode sums, reset when that env's episode ends."""
    team_return: np.ndarray
    steps: np.ndarray
    alive: np.ndarray  # (K, N) drones still flying
    rows: list[dict] = field(default_factory=list)


# ---- construction ---------------------------------------------------------------------------------
def make_env(env_id: str, kwargs: dict) -> gym.Env:
    """Module-level (picklable) env factory; importing swarm_mj registers swarm_mj/RoundUp-v0 in
    whichever process builds the env. Other envs may be named "module:EnvId"."""
    import swarm_mj  # noqa: F401

    return gym.make(env_id, **kwargs)


def make_envs(cfg: TrainConfig) -> gym.vector.VectorEnv:
    fns = [functools.partial(make_env, cfg.env_id, cfg.env_kwargs()) for _ in range(cfg.num_envs)]
    # SAME_STEP: a finished env is reset inside step() and its true last obs arrives in info["final_obs"],
    # so no transition ever spans two episodes.
    if cfg.num_envs == 1:
        return gym.vector.SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)
    # spawn, not fork: AsyncVectorEnv builds a throw-away env in this process to read the spaces, and a
    # forked worker inheriting that env's EGL renderer hangs on its first frame.
    return gym.vector.AsyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP, context="spawn")


def build_learner(cfg: TrainConfig, obs_space: gym.spaces.Dict, act_space: gym.spaces.Box, device: torch.device):
    """The one dispatch point on algo (PPO, on-policy, will bring its own loop and branch here)."""
    if cfg.algo in ("sac", "ddpg"):
        return OffPolicyAgent(obs_space, act_space, cfg.agent_config(), device)
    raise ValueError(f"algo={cfg.algo!r} has no learner")


def seed_everything(seed: int) -> np.random.Generator:
    random.seed(seed)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


# ---- one env step ---------------------------------------------------------------------------------
def store_step(pool: StatePool | FramePool, stats: EpisodeStats, obs: dict, actions: np.ndarray, next_obs: dict,
               team_reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, infos: dict,
               counters: Counters, n_drones: int, reward_scale: float = 1.0, crash_penalty: float = 0.0) -> list[dict]:
    """Write every flying drone's transition; return the rows of episodes that just ended.

    The stored reward is (agent reward + crash_penalty if the drone crashed this step) * reward_scale.
    """
    finished = []
    for k in range(len(actions)):
        ended = bool(terminated[k] or truncated[k])
        source = infos["final_info"] if ended else infos
        info = {key: source[key][k] for key in INFO_KEYS}
        real_next = infos["final_obs"][k] if ended else {key: v[k] for key, v in next_obs.items()}
        crashed = np.asarray(info["crashed"], bool)
        flying = stats.alive[k]
        # Terminal (no bootstrap) only for a drone that crashed this step. The round-up ends the episode
        # but bootstraps: the captured swarm would go on earning +100 a step, and a terminal there would
        # teach the drones to put off the capture. Truncation ends the stream and bootstraps too.
        done = crashed[flying]
        last = done | ended
        if flying.any():
            reward = (np.asarray(info["agent_rewards"], np.float64) + crash_penalty * crashed) * reward_scale
            pool.add({key: v[k][flying] for key, v in obs.items()}, actions[k][flying],
                     reward.astype(np.float32)[flying], {key: v[flying] for key, v in real_next.items()},
                     done.astype(np.float32), last, np.flatnonzero(flying) + k * n_drones)
        stats.team_return[k] += team_reward[k]
        stats.steps[k] += 1
        stats.alive[k] = ~crashed
        if ended:
            counters.episodes += 1
            finished.append({"env_step": counters.env_steps, "episode": counters.episodes,
                             "team_return": float(stats.team_return[k]), "success": int(bool(info["rounded_up"])),
                             "steps": int(stats.steps[k]), "crashes": int(crashed.sum()),
                             "wall_seconds": round(counters.wall_seconds, 2)})
            stats.team_return[k], stats.steps[k], stats.alive[k] = 0.0, 0, True
    return finished


# ---- outputs ----------------------------------------------------------------------------------------
def write_metrics(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=METRIC_FIELDS)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def read_metrics(path: Path, max_episode: int) -> list[dict]:
    if not path.is_file():
        return []
    with path.open() as f:
        rows = [r for r in csv.DictReader(f) if int(r["episode"]) <= max_episode]
    return [{k: (float(v) if k in ("team_return", "wall_seconds") else int(v)) for k, v in r.items()} for r in rows]


def plot_learning_curve(path: Path, rows: list[dict], title: str) -> None:
    """Episode team return vs env step, raw and smoothed (paper Fig. 6)."""
    if not rows:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["env_step"] for r in rows])
    returns = np.array([r["team_return"] for r in rows])
    window = max(1, min(50, len(returns) // 10))
    smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, returns, alpha=0.25, label="episode")
    ax.plot(steps[window - 1:], smooth, label=f"mean of {window}")
    ax.set(xlabel="env step", ylabel="team return", title=title)
    ax.legend()
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)


def save_pool(path: Path, pool: StatePool | FramePool) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:
            np.savez(f, **pool.state_dict())
    atomic_write(path, write)


# ---- checkpoint / resume ----------------------------------------------------------------------------
def checkpoint(path: Path, cfg: TrainConfig, envs, agent, counters: Counters, np_rng) -> None:
    save_checkpoint(path, algo=cfg.algo, env_kwargs=cfg.env_kwargs(), obs_space=envs.single_observation_space,
                    act_space=envs.single_action_space, train_config=cfg.to_dict(), agent=agent.state_dict(),
                    counters=vars(counters).copy(), rng=rng_state(np_rng))


def resumed_config(cfg: TrainConfig) -> TrainConfig:
    """The saved config of the run in cfg.resume, with this invocation's runtime knobs on top."""
    ckpt = load_checkpoint(Path(cfg.resume) / "checkpoints" / "latest.pt")
    saved = ckpt["train_config"] | {k: getattr(cfg, k) for k in RUNTIME_FIELDS}
    saved["out"] = cfg.resume
    return TrainConfig.from_dict(saved)


def restore(out: Path, cfg: TrainConfig, envs, agent, pool, np_rng) -> Counters:
    ckpt = load_checkpoint(out / "checkpoints" / "latest.pt", map_location=agent.device)
    check_compatible(ckpt, envs.single_observation_space, envs.single_action_space, cfg.algo)
    agent.load_state_dict(ckpt["agent"])
    set_rng_state(ckpt["rng"], np_rng)
    pool_file = out / "checkpoints" / "pool.npz"
    if cfg.save_pool and pool_file.is_file():
        with np.load(pool_file) as data:
            pool.load_state_dict({k: data[k] for k in data.files})
    return Counters(**ckpt["counters"])


# ---- the loop ---------------------------------------------------------------------------------------
def evaluate(cfg: TrainConfig, agent, episodes: int, seed: int) -> dict[str, float]:
    env = make_env(cfg.env_id, cfg.env_kwargs())
    returns, successes = [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        total, done, info = 0.0, False, {}
        while not done:
            obs, reward, terminated, truncated, info = env.step(agent.act(obs, eval_mode=True))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
        successes.append(float(info.get("rounded_up", False)))
    env.close()
    return {"eval/team_return": float(np.mean(returns)), "eval/success": float(np.mean(successes))}


def train(cfg: TrainConfig) -> Path:
    if cfg.resume:
        cfg = resumed_config(cfg)
    out = Path(cfg.default_out())
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.json", json.dumps(cfg.to_dict(), indent=2))
    torch.set_num_threads(cfg.torch_threads)
    np_rng = seed_everything(cfg.seed)
    device = cfg.torch_device()

    envs = make_envs(cfg)
    obs_space, act_space = envs.single_observation_space, envs.single_action_space
    agent = build_learner(cfg, obs_space, act_space, device)
    pool = make_pool(obs_space, act_space, cfg.pool_capacity, device, seed=cfg.seed)
    counters = restore(out, cfg, envs, agent, pool, np_rng) if cfg.resume else Counters()
    rows = read_metrics(out / "metrics.csv", counters.episodes)
    writer = SummaryWriter(str(out / "tb"))
    n_drones, k_envs = act_space.shape[0], cfg.num_envs
    act_space.seed(int(np_rng.integers(2**31)))

    obs, _ = envs.reset(seed=[int(s) for s in np_rng.integers(0, 2**31, k_envs)])
    stats = EpisodeStats(np.zeros(k_envs), np.zeros(k_envs, int), np.ones((k_envs, n_drones), bool))
    bar = tqdm(total=cfg.total_steps, initial=counters.env_steps, unit="step", dynamic_ncols=True)
    next_ckpt = counters.env_steps + cfg.checkpoint_every
    next_eval = counters.env_steps + cfg.eval_every if cfg.eval_every else None
    next_log = counters.env_steps + cfg.log_every
    metrics: dict[str, float] = {}
    start, wall0 = time.time(), counters.wall_seconds
    try:
        while counters.env_steps < cfg.total_steps:
            if agent.num_updates == 0:  # before learning starts: uniform exploration (CleanRL)
                actions = np.stack([act_space.sample() for _ in range(k_envs)])
            else:
                flat = {k: v.reshape(k_envs * n_drones, *v.shape[2:]) for k, v in obs.items()}
                actions = agent.act(flat).reshape(k_envs, n_drones, -1)
            next_obs, reward, terminated, truncated, infos = envs.step(actions)
            counters.env_steps += k_envs
            counters.wall_seconds = wall0 + time.time() - start
            finished = store_step(pool, stats, obs, actions, next_obs, reward, terminated, truncated, infos,
                                  counters, n_drones, cfg.reward_scale, cfg.crash_penalty)
            obs = next_obs

            if len(pool) >= cfg.learning_starts:
                counters.update_debt += cfg.updates_per_step * k_envs
                while counters.update_debt >= 1.0:
                    metrics = agent.update(pool.sample(cfg.batch_size))
                    counters.update_debt -= 1.0

            for row in finished:
                rows.append(row)
                writer.add_scalar("episode/team_return", row["team_return"], row["env_step"])
                writer.add_scalar("episode/success", row["success"], row["env_step"])
                writer.add_scalar("episode/crashes", row["crashes"], row["env_step"])
            if finished:
                write_metrics(out / "metrics.csv", rows)
                recent = rows[-20:]
                bar.set_postfix(ret=f"{np.mean([r['team_return'] for r in recent]):.0f}",
                                success=f"{np.mean([r['success'] for r in recent]):.2f}", ep=counters.episodes)
            if counters.env_steps >= next_log and metrics:
                for name, value in metrics.items():
                    writer.add_scalar(f"train/{name}", value, counters.env_steps)
                writer.add_scalar("train/steps_per_second", bar.format_dict.get("rate") or 0.0, counters.env_steps)
                next_log += cfg.log_every
            if next_eval is not None and counters.env_steps >= next_eval:
                for name, value in evaluate(cfg, agent, cfg.eval_episodes, cfg.seed + 10_000).items():
                    writer.add_scalar(name, value, counters.env_steps)
                next_eval += cfg.eval_every
            if counters.env_steps >= next_ckpt:
                save_all(out, cfg, envs, agent, pool, counters, np_rng, rows)
                next_ckpt += cfg.checkpoint_every
            bar.update(k_envs)
    except KeyboardInterrupt:
        bar.write("interrupted: saving a checkpoint")
    finally:
        bar.close()
    save_all(out, cfg, envs, agent, pool, counters, np_rng, rows)
    if counters.env_steps >= cfg.total_steps:
        checkpoint(out / "policy.pt", cfg, envs, agent, counters, np_rng)
    writer.close()
    envs.close()
    return out


def save_all(out: Path, cfg: TrainConfig, envs, agent, pool, counters: Counters, np_rng, rows: list[dict]) -> None:
    checkpoint(out / "checkpoints" / "latest.pt", cfg, envs, agent, counters, np_rng)
    if cfg.save_pool:
        save_pool(out / "checkpoints" / "pool.npz", pool)
    write_metrics(out / "metrics.csv", rows)
    plot_learning_curve(out / "learning_curve.png", rows, f"{cfg.algo.upper()} {cfg.obs} {cfg.scenario}")

