"""Pixel policy by distillation: DAgger from a state SAC run, then 20 evaluation episodes.

Prints JSON: the teacher's and the distillation's env steps and wall seconds, each round's flown
success and imitation loss (distill.csv), and the student's evaluated success rate and Table-5
metrics on the same 20 layouts as bench/time_to_success.py (seeds 1000-1019). Any DistillConfig flag
may follow, e.g.

    MUJOCO_GL=egl python bench/distill_pixels.py --teacher runs/state_quadrotor --out runs/pixel_student
"""

from __future__ import annotations

import csv
import os
import sys
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # idle OpenMP threads must not spin on 2 cores

import tyro  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from common import emit  # noqa: E402
from time_to_success import EVAL_EPISODES, evaluate_run  # noqa: E402

from swarm_mj.training.checkpoint import load_checkpoint, resolve_checkpoint  # noqa: E402
from swarm_mj.training.distill import DistillConfig, distill  # noqa: E402


def main() -> None:
    cfg = tyro.cli(DistillConfig)
    out = distill(cfg)
    ckpt = load_checkpoint(out / "policy.pt")
    teacher = load_checkpoint(resolve_checkpoint(cfg.teacher))
    scenario = ckpt["env_kwargs"]["scenario"]
    start = time.time()
    student = evaluate_run(out, scenario)
    student_wall = time.time() - start
    teacher_eval = evaluate_run(cfg.teacher, scenario)
    with (out / "distill.csv").open() as f:
        rounds = list(csv.DictReader(f))
    counters = ckpt["counters"]
    emit({
        "benchmark": "distill_pixels", "run_dir": str(out), "teacher": cfg.teacher,
        "dynamics": ckpt["dynamics"], "scenario": scenario, "camera_size": list(cfg.camera_size),
        "teacher_env_steps": counters["teacher_env_steps"], "distill_env_steps": counters["distill_env_steps"],
        "total_env_steps": counters["env_steps"],
        "teacher_train_wall_seconds": teacher["counters"].get("wall_seconds"),
        "distill_wall_seconds": float(rounds[-1]["wall_seconds"]), "rounds": rounds,
        "eval_episodes": EVAL_EPISODES, "eval_success_rate": student.get("success_rate"), "eval": student,
        "eval_wall_seconds": student_wall,
        "teacher_eval_success_rate": teacher_eval.get("success_rate"), "teacher_eval": teacher_eval,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(cfg).items()},
    })


if __name__ == "__main__":
    main()
