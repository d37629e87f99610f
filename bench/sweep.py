"""A seed sweep of any training preset, each seed a Ray task: on this machine (`--jobs K` at once) or on a
cluster (`--ray-address auto`). Seed s trains in OUT/seed<s>; a finished run is skipped, an unfinished
one resumes. Everything after `--` goes to train.py as it is (a preset name first, if any).

    MUJOCO_GL=egl python bench/sweep.py --seeds 0 1 2 --jobs 2 --out runs/state_sweep -- state
    MUJOCO_GL=egl python bench/sweep.py --seeds 0 1 2 3 --ray-address auto --out /shared/runs/pixels
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # idle OpenMP threads must not spin on 2 cores
os.environ.setdefault("MUJOCO_GL", "egl")

import tyro  # noqa: E402

from swarm_mj.config import check_positive  # noqa: E402
from swarm_mj.training.presets import parse_cli  # noqa: E402
from swarm_mj.training.sweep import pending, train_on_ray  # noqa: E402


@dataclass
class SweepConfig:
    """Train one preset (the flags after --) with several seeds, as Ray tasks."""

    seeds: tuple[int, ...] = (0, 1, 2)
    out: str = "runs/sweep"  # seed s trains in OUT/seed<s>
    jobs: int = 2  # runs at once on this machine (Ray's CPUs when it starts Ray here)
    ray_address: str | None = None  # a cluster to join ("auto": the one `ray start` made); None: start Ray here

    def __post_init__(self) -> None:
        check_positive("jobs", self.jobs, integer=True)
        if not self.seeds:
            raise ValueError("seeds=() is not allowed; give at least one seed")


def configs(cfg: SweepConfig, train_args: list[str]):
    return [parse_cli([*train_args, "--seed", str(s), "--out", os.path.join(cfg.out, f"seed{s}")], prog="sweep.py --")
            for s in cfg.seeds]


def main(argv: list[str]) -> list[str]:
    split = argv.index("--") if "--" in argv else len(argv)
    cfg = tyro.cli(SweepConfig, args=argv[:split])
    todo = pending(configs(cfg, argv[split + 1:]))
    done = []
    try:
        for out in train_on_ray(todo, cfg.jobs, cfg.ray_address) if todo else []:
            print(f"[sweep] {out}: done", flush=True)
            done.append(out)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the running runs have checkpointed (train_on_ray)
        raise SystemExit("sweep: stopped; the same command resumes every unfinished run") from None
    return done


if __name__ == "__main__":
    main(sys.argv[1:])
