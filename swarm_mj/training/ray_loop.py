"""Training with Ray rollout workers: `train.py --workers K [--ray-address ADDR]`.

K Ray actors (swarm_mj.training.workers.RolloutWorker) each fly their own `num_envs x num_worlds` worlds with a copy of
the learner's actor and return chunks of `worker_steps` env steps per world, two queued on each. The learner stays in
this process (on the GPU when there is one) with the one shared experience pool: it replays each
chunk's transitions into the pool, makes the updates those env steps are owed (the in-process
`updates_per_step`), and hands the worker its next chunk with the latest weights, re-published every
`push_every` updates. Each chunk says which weights (the learner's update count, its version) it
was flown with: a worker acts about two chunks' updates plus `push_every` behind the learner.

Faults: Ray restarts a worker that dies (up to MAX_RESTARTS times) and retries its chunk on the new
process; what the dead one had not sent is lost, and its streams are cut in the pool so no transition
spans the two processes. Ctrl-C / SIGTERM still checkpoint the driver, and `--resume` continues a
run with any number of workers (0 included). The fleet's figures go to <out>/workers.json.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
from collections import deque
from pathlib import Path
from typing import NamedTuple

import gymnasium as gym
import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from swarm_mj.training.checkpoint import atomic_write_text
from swarm_mj.training.learners import build_learner
from swarm_mj.training.loop_parts import Counters, Schedule, read_metrics, write_metrics
from swarm_mj.training.train_config import TrainConfig
from swarm_mj.training.workers import Chunk, RolloutWorker, WorkerFailed
from swarm_mj.train import evaluate, held_interrupts, log_episodes, log_learner, prepare_run, restore, save_all

# Chunks queued on each worker: it flies the next while the driver learns from the last, so the worker
# never waits on the learner (the price: its weights are up to one more chunk older).
IN_FLIGHT = 2
MAX_RESTARTS = 10  # per worker: a worker that keeps dying (a broken GL on its node) ends the run with its error


class Spaces(NamedTuple):
    """What the checkpoint needs of a vector env: the spaces of one world."""
    single_observation_space: gym.spaces.Dict
    single_action_space: gym.spaces.Box


def start_ray(address: str | None, local_cpus: int) -> bool:
    """Join the cluster at `address`, or start Ray on this machine with `local_cpus` CPUs. True if this
    call started or joined it (so it is this caller's to shut down)."""
    import ray

    if ray.is_initialized():
        return False
    # Workers render headless: they take the driver's GL backend (EGL unless told otherwise).
    env_vars = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "OMP_WAIT_POLICY": "PASSIVE"}
    local = {} if address else {"num_cpus": local_cpus}
    on_term = signal.getsignal(signal.SIGTERM)
    ray.init(address=address, include_dashboard=False, logging_level=logging.WARNING,
             runtime_env={"env_vars": env_vars}, **local)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_term)  # ray.init exits on SIGTERM; the loop's handler checkpoints first
    return True


class Fleet:
    """K rollout workers, IN_FLIGHT chunks queued on each."""

    def __init__(self, cfg: TrainConfig) -> None:
        import ray

        remote = ray.remote(RolloutWorker).options(num_cpus=1, max_restarts=MAX_RESTARTS, max_task_retries=-1)
        self.workers = [remote.remote(cfg.to_dict(), i) for i in range(cfg.workers)]
        self.steps_per_chunk = cfg.worker_steps * cfg.worlds
        self.worker_steps = cfg.worker_steps
        self.queues: list[deque] = [deque() for _ in range(cfg.workers)]  # each worker's chunks in flight, oldest first
        self.incarnations: list[str | None] = [None] * cfg.workers
        self.weights, self.version = None, 0
        self.lag_sum = 0
        self.stats = {"workers": cfg.workers, "chunks": 0, "restarts": 0, "mean_policy_lag": 0.0, "max_policy_lag": 0,
                      "env_steps_by_worker": [0] * cfg.workers}

    def spaces(self) -> Spaces:
        return Spaces(*self._get(self.workers[0].spaces.remote(), "could not start"))

    def start(self, seeds: list[int]) -> None:
        self._get([w.start.remote(int(s)) for w, s in zip(self.workers, seeds)], "could not start")

    @staticmethod
    def _get(refs, what: str):
        import ray

        try:
            return ray.get(refs)
        except ray.exceptions.RayError as err:
            raise WorkerFailed(f"a rollout worker {what}: {_last_line(err)}") from err

    def publish(self, actor: torch.nn.Module, version: int) -> None:
        """The weights every chunk submitted from now on is flown with (CPU tensors in Ray's object store)."""
        import ray

        if version != self.version:
            self.weights = ray.put({k: v.detach().cpu() for k, v in actor.state_dict().items()})
            self.version = version

    def submit(self, index: int) -> None:
        self.queues[index].append(self.workers[index].collect.remote(self.worker_steps, self.weights, self.version))

    def in_flight_steps(self) -> int:
        return sum(map(len, self.queues)) * self.steps_per_chunk

    def next_chunk(self) -> tuple[Chunk, bool]:
        """The next chunk of the first worker to deliver one, and whether that worker restarted since its
        last one. A worker runs its chunks in order, so its oldest is taken: its streams stay in order."""
        import ray

        ready, _ = ray.wait([q[0] for q in self.queues if q], num_returns=1)
        index = next(i for i, q in enumerate(self.queues) if q and q[0] == ready[0])
        try:
            chunk: Chunk = ray.get(self.queues[index].popleft())
        except ray.exceptions.RayError as err:
            raise WorkerFailed(f"rollout worker {index} failed and Ray could not bring it back "
                               f"(restarts allowed: {MAX_RESTARTS}): {_last_line(err)}") from err
        restarted = self.incarnations[index] not in (None, chunk.incarnation)
        self.incarnations[index] = chunk.incarnation
        self.stats["chunks"] += 1
        self.stats["restarts"] += int(restarted)
        self.stats["env_steps_by_worker"][index] += chunk.env_steps
        return chunk, restarted

    def record_lag(self, lag: int) -> None:
        """Updates the learner had made beyond the weights a chunk was flown with (after next_chunk)."""
        st = self.stats
        self.lag_sum += lag
        st["mean_policy_lag"] = round(self.lag_sum / st["chunks"], 2)
        st["max_policy_lag"] = max(st["max_policy_lag"], lag)

    def close(self) -> None:
        import ray

        for w in self.workers:
            ray.kill(w, no_restart=True)


def _last_line(err: Exception) -> str:
    """Ray's error text ends with the worker's own exception; the rest is its traceback."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return lines[-1] if lines else type(err).__name__


def run_loop_workers(cfg: TrainConfig) -> Path:
    """swarm_mj.train.run_loop with the env steps done by Ray workers; the same files come out."""
    import ray

    out, np_rng, device = prepare_run(cfg)
    started = start_ray(cfg.ray_address, max(cfg.workers, os.cpu_count() or 1))  # K > cores still runs
    fleet = Fleet(cfg)
    try:
        spaces = fleet.spaces()
        learner = build_learner(cfg, *spaces, device)
        # The workers' episodes in flight are not saved: a resumed run starts fresh ones (and so does not
        # repeat an uninterrupted one, as the in-process loop does; swarm_mj.training.loop_state).
        counters = restore(out, cfg, spaces, learner, np_rng, device)[0] if cfg.resume else Counters()
        fleet.start([int(s) for s in np_rng.integers(0, 2**31, cfg.workers)])
        return _learn(cfg, out, fleet, spaces, learner, counters, np_rng)
    finally:
        fleet.close()
        if started:
            ray.shutdown()


def _learn(cfg: TrainConfig, out: Path, fleet: Fleet, spaces: Spaces, learner, counters: Counters, np_rng) -> Path:
    rows = read_metrics(out / "metrics.csv", counters.episodes)
    writer = SummaryWriter(str(out / "tb"), purge_step=counters.env_steps if cfg.resume else None)
    bar = tqdm(total=cfg.total_steps, initial=counters.env_steps, unit="step", dynamic_ncols=True)
    schedule = Schedule(counters.env_steps, log=cfg.log_every, eval=cfg.eval_every, checkpoint=cfg.checkpoint_every)
    metrics: dict[str, float] = {}
    start, wall0 = time.time(), counters.wall_seconds

    def save(deliver: bool = True) -> None:
        with held_interrupts(deliver):
            save_all(out, cfg, spaces, learner, counters, np_rng, rows)
            atomic_write_text(out / "workers.json", json.dumps(fleet.stats, indent=2))

    fleet.publish(learner.agent.actor, learner.num_updates)
    for _ in range(IN_FLIGHT):
        for i in range(cfg.workers):
            if counters.env_steps + fleet.in_flight_steps() < cfg.total_steps:
                fleet.submit(i)
    try:
        while counters.env_steps < cfg.total_steps:
            chunk, restarted = fleet.next_chunk()
            fleet.record_lag(learner.num_updates - chunk.version)
            if restarted:
                learner.pool.cut_streams(chunk.streams)
            for call in chunk.transitions:
                learner.pool.add(*call)
            counters.env_steps += chunk.env_steps
            counters.wall_seconds = wall0 + time.time() - start
            metrics = learner.learn(chunk.env_steps) or metrics
            if learner.num_updates - fleet.version >= cfg.push_every:
                fleet.publish(learner.agent.actor, learner.num_updates)
            if counters.env_steps + fleet.in_flight_steps() < cfg.total_steps:
                fleet.submit(chunk.worker)

            if chunk.episodes:
                for row in chunk.episodes:
                    counters.episodes += 1
                    row.update(env_step=counters.env_steps, episode=counters.episodes,
                               wall_seconds=round(counters.wall_seconds, 2))
                log_episodes(writer, bar, rows, chunk.episodes, counters)
                write_metrics(out / "metrics.csv", rows)
            if metrics and schedule.due("log", counters.env_steps):
                log_learner(writer, bar, metrics, counters.env_steps)
                writer.add_scalar("train/policy_lag", learner.num_updates - chunk.version, counters.env_steps)
            if schedule.due("eval", counters.env_steps):
                for name, value in evaluate(cfg, learner, cfg.eval_episodes, cfg.seed + 10_000).items():
                    writer.add_scalar(name, value, counters.env_steps)
            if schedule.due("checkpoint", counters.env_steps):
                save()
            bar.update(chunk.env_steps)
    except KeyboardInterrupt:
        bar.write("interrupted: saving a checkpoint")
    except WorkerFailed:
        save(deliver=False)  # a worker Ray could not restart: keep what was learned, resumable
        raise
    finally:
        bar.close()
    save(deliver=False)
    if counters.env_steps >= cfg.total_steps:
        from swarm_mj.train import checkpoint

        checkpoint(out / "policy.pt", cfg, spaces, learner, counters, np_rng)
    writer.close()
    return out
