"""How near a privileged scripted controller comes to issue 17's bars for a learned policy.

Flies the APF (swarm_mj.baselines.apf: every drone's position, the target and the obstacles read from the
simulator) with several gain settings on the same episodes (static unless `--scenario` says otherwise),
and reports each beside the bars: success >= 98%, no crash in >= 98% of episodes, steps <= 1.1x the kinematic ring bound, largest
bearing gap once the ring holds <= 110°, ring spacing (inter-UAV distance after the ring forms) >= 2.0 m,
obstacle clearance >= 2.2 m, specific thrust <= 10.0 m/s^2. What the scripted controller cannot meet
with perfect knowledge says how hard each bar is; it is no claim about learning. Prints JSON.

    MUJOCO_GL=egl python bench/apf_bars.py --episodes 100 --seed 900000
    MUJOCO_GL=egl python bench/apf_bars.py --scenario evasive --variants apf apf:ring_radius=1.85,v_cap=1.95,drone_range=2.1
    MUJOCO_GL=egl python bench/apf_bars.py --num-drones 8 --episodes 20 --seed 900300 \
        --variants apf:ring_radius=1.85,v_cap=1.95,drone_range=2.1,chord_range=0.97
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import tyro  # noqa: E402
from common import emit  # noqa: E402

from swarm_mj import eval_cli  # noqa: E402

VARIANTS = (
    "apf",  # the reference: slots on a 1.4 m ring, 1.7 m/s
    "apf:ring_radius=1.85,v_cap=1.95,drone_range=2.1",  # slots 2.17 m apart, near v_max
    "apf:ring_radius=1.85,v_cap=1.95,drone_range=2.1,obstacle_margin=2.2,obstacle_range=3.5",  # + a wide berth
    "apf:ring_radius=1.85,v_cap=1.95,drone_range=2.1,obstacle_margin=2.5,obstacle_range=4.5,k_obstacle=1.0",
)
# (report field, bar, True where the value must be at least the bar)
BARS = {"success_rate": (0.98, True), "crash_free_rate": (0.98, True), "efficiency_ratio": (1.1, False),
        "max_bearing_gap_deg": (110.0, False), "ring_inter_uav_distance": (2.0, True),
        "min_obstacle_clearance": (2.2, True), "mean_specific_thrust": (10.0, False)}


@dataclass
class Args:
    episodes: int = 100
    seed: int = 900_000  # a block no policy is evaluated on: the controller is scripted, but keep them apart
    variants: tuple[str, ...] = VARIANTS
    scenario: str = "static"  # static, dynamic or evasive (the bound and its ratio are defined on static)
    dynamics: str = "quadrotor"
    num_drones: int = 5  # the swarm flown (the bars were set for 5; the bound is each swarm's own ring)
    out: str = "runs/apf_bars"


def summary(entry: dict) -> dict:
    row = {"policy": entry["policy"], "collisions": entry["collisions"], "wall_seconds": entry["wall_seconds"],
           "efficiency_steps": entry["efficiency_steps"], "min_inter_uav_distance": entry["min_inter_uav_distance"]}
    for name, (bar, at_least) in BARS.items():
        value = entry[name]["mean"] if isinstance(entry[name], dict) else entry[name]
        row[name] = None if value is None else round(float(value), 3)
        if isinstance(entry[name], dict):
            row[f"{name}_std"] = None if entry[name]["std"] is None else round(float(entry[name]["std"]), 3)
        row[f"{name}_meets_bar"] = None if value is None else bool(value >= bar if at_least else value <= bar)
    return row


def main(args: Args) -> dict:
    argv = [*args.variants, "--scenario", args.scenario, "--dynamics", args.dynamics, "--episodes", str(args.episodes),
            "--seed", str(args.seed), "--num-drones", str(args.num_drones), "--out", args.out, "--no-progress"]
    with contextlib.redirect_stdout(sys.stderr):  # stdout is the JSON alone
        code = eval_cli.main(argv)
    if code != 0:
        raise SystemExit("apf_bars: evaluate.py failed (its error is printed above)")
    report = json.loads((Path(args.out) / "report.json").read_text())
    result = {"benchmark": "apf_bars", "scenario": args.scenario, "episodes": args.episodes, "seed": args.seed,
              "dynamics": args.dynamics, "num_drones": args.num_drones,
              "bars": {k: {"bar": b, "at_least": a} for k, (b, a) in BARS.items()},
              "results": [summary(e) for e in report["results"]]}
    emit(result)
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
