"""Training throughput with K = 0 (in-process), 1, 2 Ray rollout workers, each flying B batched worlds
(`--num-worlds`, B = 1 unless `--worlds` names more): env steps/s and updates/s of real `train.py` runs,
each in a fresh process (and a fresh local Ray), side by side on this machine.

Cases: the `state` preset (quadrotor, state SAC, one torch thread) and camera-only SAC on the `pixels`
preset's ring of three 40 x 40 cameras without its teacher stage, each learning (updates from 1,000
transitions) and collecting only (no update: what more workers add where the learner is not the bound).
Each run's rate is over its loop (counters.wall_seconds: after Ray and the workers have started); the
start-up is reported apart.
Rounds alternate the order of K so that a drift of the machine's speed hits every K alike. Writes
JSON with the machine, each run, each case's median rates and their ratios to K = 0.

    MUJOCO_GL=egl python bench/ray_throughput.py --out bench/results/ray_throughput.json
    MUJOCO_GL=egl python bench/ray_throughput.py --cases state state_collect --workers 0 1 --worlds 1 8
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("MUJOCO_GL", "egl")

import tyro  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from common import machine  # noqa: E402

from swarm_mj.training.checkpoint import atomic_write_text, load_checkpoint  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PIXELS = ["pixels", "--dagger.teacher-steps", "0", "--agent.aux-state-weight", "1.0"]
# case -> (train.py flags, transitions before the first update). The *_collect cases never update: the
# rate of collection alone, what K workers add where the learner is not the bound.
CASES = {
    "state": (["state"], 1_000),
    "pixels": (PIXELS, 1_000),
    "state_collect": (["state"], 10**9),
    "pixels_collect": (PIXELS, 10**9),
}


@dataclass
class Args:
    cases: tuple[str, ...] = ("state", "pixels", "state_collect", "pixels_collect")
    workers: tuple[int, ...] = (0, 1, 2)
    worlds: tuple[int, ...] = (1,)  # batched worlds per process (--num-worlds)
    rounds: int = 2
    state_steps: int = 20_000  # env steps per state run (updates from 1,000 transitions: 800 env steps at action repeat 4)
    pixel_steps: int = 3_000  # env steps per pixel run
    out: str | None = None


def label(k: int, b: int) -> str:
    return f"K={k}" if b == 1 else f"K={k} B={b}"


def run(case: str, k: int, b: int, steps: int, out: Path) -> dict:
    preset, learning_starts = CASES[case]
    flags = [*preset, "--total-steps", str(steps), "--workers", str(k), "--num-worlds", str(b), "--out", str(out),
             "--agent.learning-starts", str(learning_starts), "--checkpoint-every", str(10 * steps)]
    t0 = time.time()
    proc = subprocess.run([sys.executable, str(ROOT / "train.py"), *flags], cwd=ROOT, capture_output=True, text=True,
                          env=os.environ | {"TQDM_DISABLE": "1"})
    total = time.time() - t0
    if proc.returncode:
        raise SystemExit(f"ray_throughput: {case} with {k} workers of {b} worlds failed:\n"
                         f"{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    policy = load_checkpoint(out / "policy.pt")
    loop = float(policy["counters"]["wall_seconds"])
    steps_done, updates = int(policy["counters"]["env_steps"]), int(policy["agent"]["num_updates"])
    return {"case": case, "workers": k, "worlds": b, "env_steps": steps_done, "updates": updates, "loop_seconds": round(loop, 2),
            "startup_seconds": round(total - loop, 2), "env_steps_per_s": round(steps_done / loop, 1),
            "updates_per_s": round(updates / loop, 2)}


def summary(runs: list[dict], case: str, configs: list[tuple[int, int]]) -> dict:
    """Each (K, B)'s median rates, and their ratios to in-process with one world (K = 0, B = 1)."""
    med = {c: {m: statistics.median(r[m] for r in runs if (r["case"], r["workers"], r["worlds"]) == (case, *c))
               for m in ("env_steps_per_s", "updates_per_s", "startup_seconds")} for c in configs}
    base = med.get((0, 1))
    out = {}
    for (k, b), m in med.items():
        out[label(k, b)] = dict(m)
        for rate in ("env_steps_per_s", "updates_per_s"):
            if base and base[rate]:
                out[label(k, b)][f"{rate}_ratio_to_K0"] = round(m[rate] / base[rate], 3)
    return out


def main(args: Args) -> dict:
    runs = []
    configs = [(k, b) for k in args.workers for b in args.worlds]
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            order = configs if r % 2 == 0 else configs[::-1]
            for case in args.cases:
                steps = args.state_steps if case.startswith("state") else args.pixel_steps
                for k, b in order:
                    runs.append(run(case, k, b, steps, Path(tmp) / f"{case}_k{k}_b{b}_r{r}"))
                    print(json.dumps(runs[-1]), flush=True)
    result = {"bench": "ray_throughput", "machine": machine(), "runs": runs,
              "summary": {c: summary(runs, c, configs) for c in args.cases}}
    text = json.dumps(result, indent=2)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(Path(args.out), text)
    print(text)
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
