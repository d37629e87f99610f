"""One policy, other swarms and fields: held-out success with 3-8 drones and 0-8 obstacles.

The observation lists the nearest obstacles and neighbours, whatever their number, so a policy trained
with 5 drones and 4 obstacles can fly any other; this measures how far that holds. Each case is an
`evaluate.py POLICY --num-drones N --num-obstacles M` run (static target, 16-21 m starts, seeds from
`--seed`), its report kept under `--out`/<case>; a case whose report exists is read, not re-run. With
--depth-shield M (a camera policy) and --geofence M every case flies behind those guards.
Prints one JSON document and writes `--out`/table.md.

    python bench/swarm_sizes.py results/pixels_quadrotor.pt --episodes 100 --seed 70000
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

from swarm_mj.config import EnvConfig  # noqa: E402
from swarm_mj.training.checkpoint import atomic_write_text  # noqa: E402


DEFAULT = EnvConfig()  # what a checkpoint's saved env keywords leave out


@dataclass
class Args:
    policy: tyro.conf.Positional[str]
    episodes: int = 100
    seed: int = 70_000  # first episode seed; use seeds the policy never trained or was tuned on
    drones: tuple[int, ...] = (3, 4, 5, 6, 8)  # with size_obstacles obstacles
    size_obstacles: int | None = None
    """obstacles in the swarm-size cases; None: the trained number (a policy trained on an obstacle_count_mix
    was trained with num_obstacles, the largest: fly it at 4, the paper's)"""
    obstacles: tuple[int, ...] = (0, 2, 6, 8)  # with field_drones drones
    field_drones: int | None = None
    """drones in the obstacle cases; None: the trained number (a policy trained on a swarm_size_mix was
    trained with num_drones, the largest: fly it at 5, the paper's, instead)"""
    out: str = "runs/swarm_sizes"  # each case's evaluation report, table.md
    depth_shield: float | None = None  # evaluate.py --depth-shield M for every case (a camera policy); None: bare
    obstacle_berth: float | None = None  # evaluate.py --obstacle-berth B with the shield; None: the shield's margin
    geofence: float | None = None  # evaluate.py --geofence M for every case; None: none


def cases(args: Args) -> list[tuple[str, list[str]]]:
    """(name, extra evaluate.py flags) for each swarm size, then each field."""
    field = [] if args.size_obstacles is None else ["--num-obstacles", str(args.size_obstacles)]
    sizes = [(f"drones_{n}{'' if args.size_obstacles is None else f'_obstacles_{args.size_obstacles}'}",
              ["--num-drones", str(n), *field]) for n in args.drones]
    swarm = [] if args.field_drones is None else ["--num-drones", str(args.field_drones)]
    tag = "" if args.field_drones is None else f"_drones_{args.field_drones}"
    fields = [(f"obstacles_{m}{tag}", ["--num-obstacles", str(m), *swarm]) for m in args.obstacles]
    return sizes + fields


def guards(args: Args) -> list[str]:
    """evaluate.py's guard flags, the same for every case (evaluate.py checks their margins)."""
    named = (("--depth-shield", args.depth_shield), ("--obstacle-berth", args.obstacle_berth), ("--geofence", args.geofence))
    return [item for flag, margin in named if margin is not None for item in (flag, str(margin))]


def run_case(args: Args, name: str, flags: list[str]) -> dict:
    # A guarded case keeps its report apart (a report found is read, not re-run: a bare one must not stand in for it).
    folder = "_".join([name, *(part.lstrip("-").replace("-", "_") for part in guards(args))])
    entry = evaluated("swarm_sizes", args.policy, [*flags, *guards(args), "--episodes", str(args.episodes), "--seed",
                                                    str(args.seed)], Path(args.out) / folder)
    kw = entry["env_kwargs"]
    steps = entry["efficiency_steps"]
    crash_free = sum(1 for e in entry["per_episode"] if not any(e["collisions"].values()))
    return {"case": name, "num_drones": kw.get("num_drones", DEFAULT.num_drones),
            "num_obstacles": kw.get("num_obstacles", DEFAULT.num_obstacles),
            "episodes": entry["episodes"], "success_rate": entry["success_rate"], "steps_mean": steps["mean"],
            "steps_std": steps["std"], "collisions": entry["collisions"], "crash_free_episodes": crash_free,
            "wall_seconds": entry.get("wall_seconds")}


def table(rows: list[dict]) -> str:
    lines = ["| drones | obstacles | success | no crash | steps to round up | drone-drone / obstacle crashes |",
             "|---:|---:|---:|---:|---|---|"]
    for r in rows:
        steps = "—" if r["steps_mean"] is None else f"{r['steps_mean']:.0f} ± {r['steps_std']:.0f}"
        c = r["collisions"]
        lines.append(f"| {r['num_drones']} | {r['num_obstacles']} | {100 * r['success_rate']:.0f}% of {r['episodes']} | "
                     f"{r['crash_free_episodes']} | {steps} | {c['drone']} / {c['obstacle']} |")
    return "\n".join(lines) + "\n"


def main(args: Args) -> dict:
    rows = [run_case(args, name, flags) for name, flags in cases(args)]
    atomic_write_text(Path(args.out) / "table.md", table(rows))
    return {"bench": "swarm_sizes", "policy": args.policy, "seed": args.seed, "episodes": args.episodes,
            "depth_shield": args.depth_shield, "obstacle_berth": args.obstacle_berth, "geofence": args.geofence, "cases": rows}


if __name__ == "__main__":
    emit(main(tyro.cli(Args)))
