"""The teacher a staged pixel run hands DAgger: the best of the state teacher's last checkpoints by flights.

A state SAC teacher's last checkpoint is not always its best: one seed's fell from 98% to 87% of the same
episodes in its last 10,000 env steps, and its DAgger student, which learns to fly as its teacher does,
fell with it (BENCHMARKS.md, "The `pixels` preset on the AMD EPYC VM"). So with dagger.pick_from = K > 1
the teacher keeps every checkpoint, each of its last K flies dagger.pick_episodes episodes (seeds from
dagger.pick_seed, the training scenario, evaluation's 16-21 m starts), and the one that rounds up most often
(then: fewer crashed drones, then: the later) is written as <teacher>/picked.pt. Its counters are the finished
teacher's, with the pick's seconds added: the whole teacher budget was spent, whichever weights are kept.
pick.json records every candidate's flights. Both files are written atomically, so a resumed run reuses them.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import torch

from swarm_mj.training.checkpoint import atomic_write, atomic_write_text, load_checkpoint
from swarm_mj.training.train_config import DaggerConfig

PICKED, RECORD = "picked.pt", "pick.json"
STEP_FILE = re.compile(r"step_(\d+)\.pt")


def candidates(teacher_dir: Path, count: int) -> list[tuple[int, Path]]:
    """(env steps, file) of the teacher's last `count` kept checkpoints (checkpoints/step_<env steps>.pt), oldest first."""
    found = [(int(m.group(1)), p) for p in (teacher_dir / "checkpoints").glob("step_*.pt")
             if (m := STEP_FILE.fullmatch(p.name))]
    return sorted(found)[-count:]


def fly(checkpoint: Path, scenario: str, episodes: int, seed: int) -> dict:
    """Success and crashed drones of one checkpoint over `episodes` evaluation episodes from `seed`."""
    from swarm_mj.evaluate import episode_plan, evaluate, resolve_policy

    result = evaluate(resolve_policy(str(checkpoint)), scenario, episode_plan(episodes, None, seed))
    rows = result.per_episode
    return {"success": sum(r["success"] for r in rows) / len(rows),
            "crashed_drones": sum(sum(r["collisions"].values()) for r in rows), "episodes": len(rows)}


def best(flights: list[dict]) -> dict:
    """The flight that rounds up most often; then the one with fewer crashed drones; then the later."""
    return max(flights, key=lambda f: (f["success"], -f["crashed_drones"], f["env_steps"]))


def pick_teacher(teacher_dir: Path, dagger: DaggerConfig, scenario: str) -> Path:
    """The checkpoint DAgger learns from: <teacher>/policy.pt when pick_from is 1, else <teacher>/picked.pt."""
    picked = teacher_dir / PICKED
    if dagger.pick_from == 1:
        return teacher_dir / "policy.pt"
    if picked.is_file() and (teacher_dir / RECORD).is_file():
        return picked
    found = candidates(teacher_dir, dagger.pick_from)
    if not found:
        raise FileNotFoundError(f"dagger.pick_from={dagger.pick_from} needs the teacher's kept checkpoints; "
                                f"{teacher_dir / 'checkpoints'} holds no step_*.pt")
    start, flights = time.time(), []
    for env_steps, path in found:
        flights.append({"checkpoint": path.name, "env_steps": env_steps,
                        **fly(path, scenario, dagger.pick_episodes, dagger.pick_seed)})
        print(f"teacher at {env_steps:,} env steps: {flights[-1]['success']:.0%} of {dagger.pick_episodes} "
              f"episodes, {flights[-1]['crashed_drones']} crashed drones", flush=True)
    chosen = best(flights)
    final = load_checkpoint(teacher_dir / "policy.pt")["counters"]
    ckpt = load_checkpoint(teacher_dir / "checkpoints" / chosen["checkpoint"])
    seconds = time.time() - start
    ckpt["counters"] = {**final, "wall_seconds": float(final.get("wall_seconds", 0.0)) + seconds,
                        "picked_env_steps": chosen["env_steps"]}
    atomic_write(picked, lambda tmp: torch.save(ckpt, tmp))
    record = {"chosen": chosen["checkpoint"], "scenario": scenario, "seed": dagger.pick_seed,
              "episodes": dagger.pick_episodes, "wall_seconds": round(seconds, 1), "flights": flights}
    atomic_write_text(teacher_dir / RECORD, json.dumps(record, indent=2))
    print(f"DAgger learns from the teacher at {chosen['env_steps']:,} env steps ({teacher_dir / RECORD})")
    return picked
