"""The training loop: config -> vector env -> learner (agent + experience pool or rollout) -> checkpoint.

One loop for every algorithm and pool mode (swarm_mj.training.learners). Each env step: the learner picks
the actions (random until the first off-policy update, then its policy), all envs step, the learner
observes the step (writes its pool or rollout and updates when due), finished episodes are logged from
the env's own reward and info, and checkpoints are written periodically, on Ctrl-C and at the end.
"""

from __future__ import annotations

import functools
import json
import random
import shutil
import signal
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from swarm_mj.training.checkpoint import (ActionHold, atomic_write, atomic_write_text, check_compatible, load_checkpoint,
                                          rng_state, save_checkpoint, set_rng_state)
from swarm_mj.training import loop_state
from swarm_mj.training.learners import build_learner
# Re-exported: bench/time_to_success.py imports read_metrics from here.
from swarm_mj.training.loop_parts import (INFO_KEYS, METRIC_FIELDS, Counters, EpisodeStats, Schedule, load_arrays,  # noqa: F401
                                          plot_learning_curve, read_metrics, record_episodes, save_arrays, write_metrics)
from swarm_mj.training.train_config import TrainConfig

# A resume may change these.
RUNTIME_FIELDS = ("total_steps", "device", "num_envs", "num_worlds", "save_pool", "keep_checkpoints", "resume", "out",
                  "workers", "ray_address", "push_every", "worker_steps")


# ---- construction ---------------------------------------------------------------------------------
def make_env(env_id: str, kwargs: dict) -> gym.Env:
    """Module-level (picklable) env factory; importing swarm_mj registers swarm_mj/RoundUp-v0 in
    whichever process builds the env. Other envs may be named "module:EnvId"."""
    import swarm_mj  # noqa: F401

    return gym.make(env_id, **kwargs)


def make_envs(cfg: TrainConfig, autoreset_mode: AutoresetMode = AutoresetMode.SAME_STEP) -> gym.vector.VectorEnv:
    """The run's worlds as one vector env. SAME_STEP (training): a finished env is reset inside step() and
    its true last obs arrives in info["final_obs"], so no transition ever spans two episodes. DISABLED
    (the DAgger flights): the caller restarts worlds itself, each from a seed of its own."""
    if cfg.num_worlds > 1:  # B worlds in this process: the env id's own batched vector env
        import swarm_mj  # noqa: F401

        return gym.make_vec(cfg.env_id, num_envs=cfg.num_worlds, vectorization_mode="vector_entry_point",
                            autoreset_mode=autoreset_mode, **cfg.env_kwargs())
    fns = [functools.partial(make_env, cfg.env_id, cfg.env_kwargs()) for _ in range(cfg.num_envs)]
    if cfg.num_envs == 1:
        return gym.vector.SyncVectorEnv(fns, autoreset_mode=autoreset_mode)
    # spawn, not fork: AsyncVectorEnv builds a throw-away env in this process to read the spaces, and a
    # forked worker inheriting that env's EGL renderer hangs on its first frame.
    return gym.vector.AsyncVectorEnv(fns, autoreset_mode=autoreset_mode, context="spawn")


def seed_everything(seed: int) -> np.random.Generator:
    random.seed(seed)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


# ---- checkpoint / resume ----------------------------------------------------------------------------
def checkpoint(path: Path, cfg: TrainConfig, envs, learner, counters: Counters, np_rng) -> None:
    save_checkpoint(path, algo=cfg.algo, env_kwargs=cfg.env_kwargs(), obs_space=envs.single_observation_space,
                    act_space=envs.single_action_space, train_config=cfg.to_dict(), agent=learner.state_dict(),
                    counters=vars(counters).copy(), rng=rng_state(np_rng))


def saved_config(run: Path) -> dict:
    """The train config a run was started with. A run with a teacher stage that has no checkpoint of
    its own yet is read from its config.json."""
    latest = run / "checkpoints" / "latest.pt"
    if latest.is_file() or not (run / "config.json").is_file():
        return load_checkpoint(latest)["train_config"]
    return json.loads((run / "config.json").read_text())


def resumed_config(cfg: TrainConfig) -> TrainConfig:
    """The saved config of the run in cfg.resume, with this invocation's runtime knobs on top."""
    saved = saved_config(Path(cfg.resume))
    saved = saved | {k: getattr(cfg, k) for k in RUNTIME_FIELDS}  # from_dict nests a flat (older) layout
    saved["out"] = cfg.resume
    return TrainConfig.from_dict(saved)


def restore(out: Path, cfg: TrainConfig, envs, learner, np_rng, device: torch.device) -> tuple[Counters, bool]:
    """Networks, optimisers, update schedule, counters and RNG; the pool too if it was saved (and
    whether it was)."""
    ckpt = load_checkpoint(out / "checkpoints" / "latest.pt", map_location=device)
    check_compatible(ckpt, envs.single_observation_space, envs.single_action_space, cfg.algo)
    learner.load_state_dict(ckpt["agent"])
    set_rng_state(ckpt["rng"], np_rng)
    pool_file = out / "checkpoints" / "pool.npz"
    pool_restored = bool(cfg.save_pool and pool_file.is_file())
    if pool_restored:
        learner.load_pool_state(load_arrays(pool_file))
    return Counters.from_dict(ckpt["counters"]), pool_restored


def save_all(out: Path, cfg: TrainConfig, envs, learner, counters: Counters, np_rng, rows: list[dict],
             in_flight: dict | None = None) -> None:
    """The checkpoint, the pool (--save-pool), the run's state between two steps (`in_flight`:
    swarm_mj.training.loop_state), the metrics and the learning curve."""
    latest = out / "checkpoints" / "latest.pt"
    checkpoint(latest, cfg, envs, learner, counters, np_rng)
    if cfg.keep_checkpoints:
        atomic_write(latest.with_name(f"step_{counters.env_steps}.pt"), lambda tmp: shutil.copyfile(latest, tmp))
    pool = learner.pool_state() if cfg.save_pool else None
    if pool is not None:
        save_arrays(out / "checkpoints" / "pool.npz", pool)
    loop_state.save(out / "checkpoints" / loop_state.FILE, in_flight)
    write_metrics(out / "metrics.csv", rows)
    title = f"{cfg.algo.upper()}{' independent' if cfg.pool == 'independent' else ''} {cfg.obs} {cfg.env.scenario}"
    plot_learning_curve(out / "learning_curve.png", rows, title)


# ---- the loop ---------------------------------------------------------------------------------------
def evaluate(cfg: TrainConfig, learner, episodes: int, seed: int) -> dict[str, float]:
    env = make_env(cfg.env_id, cfg.env_kwargs())
    act = ActionHold(learner.act, cfg.action_repeat)
    returns, successes = [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        act.reset()
        total, done, info = 0.0, False, {}
        while not done:
            obs, reward, terminated, truncated, info = env.step(act(obs, eval_mode=True))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
        successes.append(float(info.get("rounded_up", False)))
    env.close()
    return {"eval/team_return": float(np.mean(returns)), "eval/success": float(np.mean(successes))}


def log_episodes(writer: SummaryWriter, bar: tqdm, rows: list[dict], finished: list[dict], counters: Counters) -> None:
    for row in finished:
        rows.append(row)
        for name in ("team_return", "success", "crashes"):
            writer.add_scalar(f"episode/{name}", row[name], row["env_step"])
    recent = rows[-20:]
    bar.set_postfix(ret=f"{np.mean([r['team_return'] for r in recent]):.0f}",
                    success=f"{np.mean([r['success'] for r in recent]):.2f}", ep=counters.episodes)


def log_learner(writer: SummaryWriter, bar: tqdm, metrics: dict[str, float], env_step: int) -> None:
    for name, value in metrics.items():
        writer.add_scalar(f"train/{name}", value, env_step)
    writer.add_scalar("train/steps_per_second", bar.format_dict.get("rate") or 0.0, env_step)


class _Held:
    depth = 0  # nested held_interrupts() blocks
    pending = False  # a stop arrived inside one


def _interrupt(signum, frame):
    if _Held.depth:
        _Held.pending = True
        return
    raise KeyboardInterrupt


class held_interrupts:  # noqa: N801  (used as a function: `with held_interrupts():`)
    """Ctrl-C and SIGTERM wait until the block is done (a stop landing in a checkpoint's write, in the
    first save's import of matplotlib or in an env step would leave it half done), then stop the loop
    (`deliver`). A class, not a generator: the loop enters one every env step (1.6 us against 3.7 us).
    """

    def __init__(self, deliver: bool = True) -> None:
        self.deliver = deliver

    def __enter__(self) -> None:
        _Held.depth += 1

    def __exit__(self, *exc) -> None:
        _Held.depth -= 1
        if not _Held.depth and _Held.pending:
            _Held.pending = False
            if self.deliver:
                raise KeyboardInterrupt


def train(cfg: TrainConfig) -> Path:
    # SIGTERM (kill, a scheduler's preemption) stops the run like Ctrl-C: checkpoint, then return.
    # Jobs started in the background of a non-interactive shell ignore SIGINT, so this is their way out.
    if threading.current_thread() is not threading.main_thread():
        return _train(cfg)  # signal handlers can only be installed from the main thread
    previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, _interrupt)}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not where the shell ignores it
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, _interrupt)
    try:
        return _train(cfg)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _train(cfg: TrainConfig) -> Path:
    if cfg.resume:
        cfg = resumed_config(cfg)
    if cfg.dagger.teacher_steps:
        from swarm_mj.training.staged import train_staged  # teacher -> DAgger -> SAC, each stage resumable

        return train_staged(cfg, run_loop)
    if not cfg.resume:
        from swarm_mj.training.presets import reference_minutes

        print(f"plan: {cfg.algo} on {cfg.obs} ({cfg.env.dynamics}, {cfg.env.scenario}), {cfg.total_steps:,} env steps; "
              f"ETA {reference_minutes(cfg)} on the reference machine (2-core x86_64 CPU); the bar shows this one's")
    return run_loop(cfg)


def prepare_run(cfg: TrainConfig) -> tuple[Path, np.random.Generator, torch.device]:
    """The run directory with its config.json, torch's threads, the seeded RNGs and the learner's device."""
    out = Path(cfg.default_out())
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.json", json.dumps(cfg.to_dict(), indent=2))
    torch.set_num_threads(cfg.torch_threads)
    return out, seed_everything(cfg.seed), cfg.torch_device()


def start_episodes(cfg: TrainConfig, out: Path, envs, learner, np_rng, env_steps: int, pool_restored: bool):
    """(first observation, running episode sums): a resumed run goes on with the episodes in flight when
    it stopped (swarm_mj.training.loop_state), a new one starts fresh episodes."""
    if not loop_state.saves_episodes(envs):
        print(f"note: {type(envs).__name__} cannot save its episodes in flight; a resumed run starts fresh ones")
    saved = loop_state.load(out / "checkpoints" / loop_state.FILE, env_steps, envs) if cfg.resume else None
    if saved is not None:
        envs.reset(seed=0)  # the wrappers' first reset; every world is then overwritten
        pool = ""  # PPO has none
        if pool_restored:
            pool = " with the saved pool"
        elif cfg.algo != "ppo":
            pool = " (the pool refills: --save-pool keeps it)"
        print(f"resume: the episodes in flight at env step {env_steps:,} go on{pool}")
        return loop_state.restore(saved, envs, learner, pool_restored)
    learner.reseed(int(np_rng.integers(2**31)))
    obs, _ = envs.reset(seed=[int(s) for s in np_rng.integers(0, 2**31, cfg.worlds)])
    return obs, EpisodeStats(np.zeros(cfg.worlds), np.zeros(cfg.worlds, int))


def run_loop(cfg: TrainConfig) -> Path:
    """The loop itself; with cfg.resume set it continues the run in that directory."""
    if cfg.workers:
        from swarm_mj.training.ray_loop import run_loop_workers  # the env steps on Ray actors, the learner here

        return run_loop_workers(cfg)
    out, np_rng, device = prepare_run(cfg)
    envs = make_envs(cfg)
    learner = build_learner(cfg, envs.single_observation_space, envs.single_action_space, device)
    counters, pool_restored = restore(out, cfg, envs, learner, np_rng, device) if cfg.resume else (Counters(), False)
    rows = read_metrics(out / "metrics.csv", counters.episodes)
    # A resumed run hides the events its stopped run logged after the checkpoint it goes on from.
    writer = SummaryWriter(str(out / "tb"), purge_step=counters.env_steps if cfg.resume else None)
    k_envs = cfg.worlds
    obs, stats = start_episodes(cfg, out, envs, learner, np_rng, counters.env_steps, pool_restored)
    bar = tqdm(total=cfg.total_steps, initial=counters.env_steps, unit="step", dynamic_ncols=True)
    schedule = Schedule(counters.env_steps, log=cfg.log_every, eval=cfg.eval_every, checkpoint=cfg.checkpoint_every)
    metrics: dict[str, float] = {}
    start, wall0 = time.time(), counters.wall_seconds
    try:
        while counters.env_steps < cfg.total_steps:
            with held_interrupts():  # a stop lands between two steps, never inside a write to the pool or an env
                actions = learner.explore(obs)
                next_obs, reward, terminated, truncated, infos = envs.step(actions)
                counters.env_steps += k_envs
                counters.wall_seconds = wall0 + time.time() - start
                metrics = learner.observe(obs, actions, next_obs, terminated, truncated, infos) or metrics
                finished = record_episodes(stats, reward, terminated, truncated, infos, counters)
                obs = next_obs

                if finished:
                    log_episodes(writer, bar, rows, finished, counters)
                    write_metrics(out / "metrics.csv", rows)
                if metrics and schedule.due("log", counters.env_steps):
                    log_learner(writer, bar, metrics, counters.env_steps)
                if schedule.due("eval", counters.env_steps):
                    for name, value in evaluate(cfg, learner, cfg.eval_episodes, cfg.seed + 10_000).items():
                        writer.add_scalar(name, value, counters.env_steps)
                if schedule.due("checkpoint", counters.env_steps):
                    save_all(out, cfg, envs, learner, counters, np_rng, rows,
                             loop_state.capture(envs, learner, obs, stats, counters.env_steps))
                bar.update(k_envs)
    except KeyboardInterrupt:
        bar.write("interrupted: saving a checkpoint")
    finally:
        bar.close()
    with held_interrupts(deliver=False):
        save_all(out, cfg, envs, learner, counters, np_rng, rows,
                 loop_state.capture(envs, learner, obs, stats, counters.env_steps))
    if counters.env_steps >= cfg.total_steps:
        checkpoint(out / "policy.pt", cfg, envs, learner, counters, np_rng)
    writer.close()
    envs.close()
    return out
