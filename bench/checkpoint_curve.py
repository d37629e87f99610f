"""Held-out success of every checkpoint a run kept: the learning curve in env steps and wall seconds.

`train.py --keep-checkpoints` keeps each checkpoint as `checkpoints/step_<env steps>.pt`; this flies each
of them (or those `--steps` lists) on the same held-out episodes (`evaluate.py`, static target by
default, 16-21 m starts, seeds from `--seed`) and reports, per checkpoint, the env steps and the training
wall seconds it was saved at beside its success. Each report is kept under `--out`/step_<N>; a checkpoint
whose report exists is read, not re-run. Prints one JSON document and writes `--out`/table.md.

    python train.py state --keep-checkpoints --out runs/state
    python bench/checkpoint_curve.py runs/state --episodes 100 --seed 199000 --steps 100000 120000 150000
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import tyro  # noqa: E402
from common import emit, evaluated  # noqa: E402

from swarm_mj.training.checkpoint import atomic_write_text, load_checkpoint  # noqa: E402


@dataclass
class Args:
    run: tyro.conf.Positional[str]  # a run directory trained with --keep-checkpoints
    episodes: int = 100
    seed: int = 199_000  # first episode seed; use seeds the run never trained or was tuned on
    steps: tuple[int, ...] = ()  # the checkpoints to fly, by env steps; empty: every one kept
    scenario: str = "static"
    out: str | None = None  # default <run>/checkpoint_curve


def kept(run: Path, steps: tuple[int, ...]) -> dict[int, Path]:
    """{env steps: checkpoint} of the run's kept checkpoints, refused if one asked for is missing."""
    found = {int(p.stem.removeprefix("step_")): p for p in (run / "checkpoints").glob("step_*.pt")}
    if not found:
        raise SystemExit(f"checkpoint_curve: {run}/checkpoints holds no step_*.pt (train it with --keep-checkpoints)")
    missing = sorted(set(steps) - set(found))
    if missing:
        raise SystemExit(f"checkpoint_curve: steps={missing} were not kept; kept: {sorted(found)}")
    return {s: found[s] for s in sorted(steps or found)}


def fly(args: Args, out: Path, steps: int, path: Path) -> dict:
    flags = ["--scenario", args.scenario, "--episodes", str(args.episodes), "--seed", str(args.seed)]
    entry = evaluated("checkpoint_curve", str(path), flags, out / f"step_{steps}")
    counters = load_checkpoint(path)["counters"]
    return {"env_steps": steps, "train_wall_seconds": round(float(counters["wall_seconds"]), 1),
            "episodes": entry["episodes"], "success_rate": entry["success_rate"],
            "crash_free_rate": entry["crash_free_rate"], "steps_mean": entry["efficiency_steps"]["mean"]}


def table(rows: list[dict]) -> str:
    lines = ["| env steps | training wall | success | no crash | steps to round up |", "|---:|---:|---:|---:|---:|"]
    for r in rows:
        steps = "—" if r["steps_mean"] is None else f"{r['steps_mean']:.0f}"
        lines.append(f"| {r['env_steps']:,} | {r['train_wall_seconds']:.0f} s | {100 * r['success_rate']:.0f}% of "
                     f"{r['episodes']} | {100 * r['crash_free_rate']:.0f}% | {steps} |")
    return "\n".join(lines) + "\n"


def main(args: Args) -> dict:
    run = Path(args.run)
    out = Path(args.out) if args.out else run / "checkpoint_curve"
    rows = [fly(args, out, steps, path) for steps, path in kept(run, tuple(args.steps)).items()]
    atomic_write_text(out / "table.md", table(rows))
    return {"bench": "checkpoint_curve", "run": args.run, "scenario": args.scenario, "seed": args.seed,
            "episodes": args.episodes, "checkpoints": rows}


if __name__ == "__main__":
    emit(main(tyro.cli(Args)))
