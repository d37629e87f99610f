"""Many training runs as Ray tasks, on this machine or a cluster: bench/compare.py's methods and seeds,
bench/sweep.py's seeds of a preset.

Each run is one task with one CPU and one torch thread; locally Ray is started with `jobs` CPUs, so
that many run at once, and on a cluster (`address`) its CPUs decide. A run that already reached its
budget is skipped (`pending`); one with a checkpoint resumes, also when Ray retries a task whose
process died, so a retried run continues instead of starting over. Stopping the caller (Ctrl-C,
SIGTERM) stops every running run as its own Ctrl-C would: each checkpoints before its task ends, and
queued runs never start; the same command then resumes them all.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from swarm_mj.training.checkpoint import load_checkpoint
from swarm_mj.training.train_config import TrainConfig

TASK_RETRIES = 3  # a run whose process dies (OOM, a lost node) is restarted this often, from its checkpoint
STOP_SECONDS = 300  # how long a stop waits for the running runs' checkpoints before Ray is shut down


def trained_steps(run: Path) -> int:
    """Env steps of the run's finished policy (0 when it has none)."""
    policy = run / "policy.pt"
    return int(load_checkpoint(policy)["counters"]["env_steps"]) if policy.is_file() else 0


def with_resume(cfg: TrainConfig) -> TrainConfig:
    """The run continues from its directory when that holds a checkpoint, else starts there."""
    out = Path(cfg.default_out())
    resume = (out / "checkpoints" / "latest.pt").is_file() or (out / "teacher" / "checkpoints" / "latest.pt").is_file()
    return dataclasses.replace(cfg, out=str(out), resume=str(out) if resume else None)


def pending(configs: Iterable[TrainConfig]) -> list[TrainConfig]:
    """The runs still to train: a finished one (policy.pt at the budget) is dropped, the rest resume if they can."""
    todo = []
    for cfg in configs:
        run = Path(cfg.default_out())
        done = trained_steps(run) >= cfg.total_steps
        print(f"[sweep] {run}: {'trained, skipped' if done else 'to train'}", flush=True)
        if not done:
            todo.append(with_resume(cfg))
    return todo


def _train_task(cfg: TrainConfig) -> str:
    from swarm_mj.train import train

    # ray.cancel interrupts a running task as SIGINT would. A driver started as a background job ignores
    # SIGINT, its Ray workers inherit that, and an ignored SIGINT drops the interrupt: so handle it here.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    return str(train(with_resume(cfg)))


def run_on_ray(fn: Callable, args: list, jobs: int, address: str | None = None, retries: int = TASK_RETRIES) -> Iterator:
    """fn(arg) for every arg as a Ray task with one CPU; yields each result as its task finishes. If the
    caller stops (an exception, Ctrl-C, or SIGTERM, which is turned into Ctrl-C here) the unfinished tasks
    are cancelled: a running one gets a KeyboardInterrupt (ray.cancel) and is waited for, so that
    whatever it does on Ctrl-C (train() checkpoints) is done before Ray is shut down."""
    import ray

    from swarm_mj.training.ray_loop import start_ray

    started = start_ray(address, jobs)
    main_thread = threading.current_thread() is threading.main_thread()
    # SIGTERM raises KeyboardInterrupt here, as Ctrl-C does (Python's own SIGINT handler)
    on_term = signal.signal(signal.SIGTERM, signal.default_int_handler) if main_thread else None
    task = ray.remote(num_cpus=1, max_retries=retries)(fn)
    refs = []
    try:
        refs = [task.remote(a) for a in args]
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if refs:
            for ref in refs:
                ray.cancel(ref)
            ray.wait(refs, num_returns=len(refs), timeout=STOP_SECONDS)
        if main_thread:
            signal.signal(signal.SIGTERM, on_term)
        if started:
            ray.shutdown()


def train_on_ray(configs: list[TrainConfig], jobs: int, address: str | None = None) -> Iterator[str]:
    """Train every config as a Ray task (one torch thread each); yields each run directory as it finishes."""
    # Absolute run directories: a task's working directory is Ray's, not this shell's.
    tasks = [dataclasses.replace(c, torch_threads=1, out=os.path.abspath(c.default_out()),
                                 resume=c.resume and os.path.abspath(c.resume)) for c in configs]
    yield from run_on_ray(_train_task, tasks, jobs, address)
