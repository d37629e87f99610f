"""The batched env's world-steps/s against an earlier commit's, alternating in one run: these VMs' speed
drifts by tens of percent within minutes, and alternation puts the drift on both sides alike. Each
round measures the earlier commit (a git worktree of it, made here) and then this tree, each in a fresh
process running bench/env_throughput.py's `world_steps_per_second` for every case, so a case also
carries its bare-MuJoCo references (physics; the render loops) measured beside it. Prints JSON.

    MUJOCO_GL=egl python bench/env_ab.py --base 966ef2d --rounds 3 --worlds 16
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import emit  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CASES = ["state", "pixels_ring", "pixels_preset", "pixels_flown"]
# Each case as env_throughput's (observation, dynamics, env keywords); the rings render every step. Random actions
# crash drones, whose cameras are then off, so a random-action camera case draws fewer frames than its bare render
# loops do; "pixels_flown" is the three-target camera policy's own env and flight (no drone lost), drawn every step.
CASE_CODE = {
    "state": '("state", "quadrotor", None)',
    "pixels_ring": '("pixels", "quadrotor", RING)',
    "pixels_preset": '("pixels", "quadrotor", {**RING, "visible_hulls": True})',
    "pixels_flown": 'flown_case()',
}
FLOWN = "results/pixels_targets.pt"
RUNNER = """
import json, sys
sys.path.insert(0, "bench")
from env_throughput import world_steps_per_second, policy_case, RING
def flown_case():
    observation, dynamics, extra = policy_case("{policy}")
    return observation, dynamics, {{**extra, "render_every": 1}}
print(json.dumps(world_steps_per_second(*{case}, {worlds}, {steps}{flown})))
"""


def measure(tree: Path, case: str, worlds: int, steps: int) -> dict:
    """One case in a fresh process of `tree`'s code (its own swarm_mj first on the path)."""
    flown = f', policy="{FLOWN}"' if case == "pixels_flown" else ""
    code = RUNNER.format(case=CASE_CODE[case], worlds=worlds, steps=steps, policy=FLOWN, flown=flown)
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()


def summary(runs: list[dict]) -> dict:
    rate = [r["world_steps_per_s"] for r in runs]
    keys = [k for k in runs[0] if k.endswith("_ratio") or k == "cost_vs_bare_physics"]
    return {"world_steps_per_s": rate, "median": float(np.median(rate)),
            **{k: [r[k] for r in runs] for k in keys}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="the earlier commit (any git revision)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--worlds", type=int, default=16)
    parser.add_argument("--cases", nargs="+", choices=CASES, default=CASES)
    parser.add_argument("--state-steps", type=int, default=8000)
    parser.add_argument("--pixel-steps", type=int, default=800)
    args = parser.parse_args()
    base_rev, head_rev = git("rev-parse", "--short", args.base), git("rev-parse", "--short", "HEAD")
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        git("worktree", "add", "--detach", "-q", str(base), base_rev)
        try:
            runs = {case: {"base": [], "this": []} for case in args.cases}
            for _ in range(args.rounds):
                for case in args.cases:
                    steps = args.state_steps if case == "state" else args.pixel_steps
                    runs[case]["base"].append(measure(base, case, args.worlds, steps))
                    runs[case]["this"].append(measure(ROOT, case, args.worlds, steps))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT, check=False)
    results = []
    for case, sides in runs.items():
        base_s, this_s = summary(sides["base"]), summary(sides["this"])
        results.append({"case": case, "worlds": args.worlds, "base": base_s, "this": this_s,
                        "speedup_of_medians": round(this_s["median"] / base_s["median"], 3),
                        "speedup_by_round": [round(t / b, 3) for t, b in zip(this_s["world_steps_per_s"],
                                                                             base_s["world_steps_per_s"])]})
    emit({"benchmark": "env_ab", "base": base_rev, "this": head_rev,
          "dirty_tree": bool(git("status", "--porcelain", "--untracked-files=no")), "rounds": args.rounds,
          "results": results})


if __name__ == "__main__":
    main()
