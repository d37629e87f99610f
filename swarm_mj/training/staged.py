"""A pixel run with a state-teacher stage (TrainConfig.dagger.teacher_steps > 0), as one command:

1. teacher: state SAC on the same env (observation="state") for teacher_steps env steps, in <out>/teacher;
   with dagger.pick_from > 1, the best of its last checkpoints by flights (swarm_mj.training.teacher_pick);
2. DAgger: the camera actor learns the teacher's actions on the frames it flies into (swarm_mj.training.distill),
   in <out> itself, which then is an ordinary pixel-mode SAC run;
3. SAC: asymmetric SAC from that student until total_steps (skipped when the budget is spent).

Each stage is skipped when its output is complete, so an interrupted run resumes where it stopped: the
teacher from its checkpoint, the DAgger stage at the round after its last finished one.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

from swarm_mj.training.checkpoint import atomic_write_text, load_checkpoint
from swarm_mj.training.teacher_pick import pick_teacher
from swarm_mj.training.train_config import DaggerConfig, TrainConfig


def teacher_config(cfg: TrainConfig, teacher_dir: Path) -> TrainConfig:
    """The same run on the privileged state: same env otherwise, same learner, the teacher's budget. Its
    pool is checkpointed (about 30 MB at the preset's 150,000 env steps), so that a teacher stopped and
    resumed trains the teacher an uninterrupted run would (swarm_mj.training.loop_state)."""
    resume = str(teacher_dir) if (teacher_dir / "checkpoints" / "latest.pt").is_file() else None
    d = cfg.dagger
    return cfg.replace(env=cfg.env.replace(observation="state"), dagger=DaggerConfig(), total_steps=d.teacher_steps,
                       out=str(teacher_dir), resume=resume, torch_threads=d.teacher_threads, eval_every=0,
                       save_pool=True, keep_checkpoints=cfg.keep_checkpoints or d.pick_from > 1)  # the pick flies the kept ones


def rounds_done(out: Path) -> int:
    table = out / "distill.csv"
    if not table.is_file() or not (out / "checkpoints" / "latest.pt").is_file():
        return 0
    with table.open() as f:
        return sum(1 for _ in csv.DictReader(f))


def print_plan(cfg: TrainConfig, out: Path) -> None:
    from swarm_mj.training.presets import reference_minutes

    d = cfg.dagger
    sac = max(0, cfg.total_steps - d.env_steps)
    pick = f", the best of its last {d.pick_from} checkpoints by {d.pick_episodes} flights each" if d.pick_from > 1 else ""
    print(f"plan ({out}): 1. state teacher {d.teacher_steps:,} env steps{pick} -> 2. DAgger {d.rounds} rounds x "
          f"{d.steps_per_round:,} env steps, {d.updates_per_round:,} actor updates each -> 3. asymmetric SAC "
          f"{sac:,} env steps")
    print(f"ETA: {reference_minutes(cfg)} on the reference machine (2-core x86_64 CPU, no GPU); each stage's "
          "bar shows its own ETA on this one")


def train_staged(cfg: TrainConfig, run_loop: Callable[[TrainConfig], Path]) -> Path:
    from swarm_mj.training.distill import DistillConfig, distill

    out = Path(cfg.default_out())
    cfg = cfg.replace(out=str(out))
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "config.json").is_file():
        atomic_write_text(out / "config.json", json.dumps(cfg.replace(resume=None).to_dict(), indent=2))
    print_plan(cfg, out)
    teacher_dir = out / "teacher"
    if not (teacher_dir / "policy.pt").is_file():
        print("stage 1/3: state teacher")
        run_loop(teacher_config(cfg, teacher_dir))
        if not (teacher_dir / "policy.pt").is_file():  # interrupted: its checkpoint is saved
            return out
    if rounds_done(out) < cfg.dagger.rounds:
        print("stage 2/3: DAgger into the camera actor")
        try:
            taught = pick_teacher(teacher_dir, cfg.dagger, cfg.env.scenario)
            distill(DistillConfig(teacher=str(taught), out=str(out), dagger=cfg.dagger, seed=cfg.seed,
                                  device=cfg.device, torch_threads=cfg.torch_threads, resume=True),
                    train_cfg=cfg.replace(resume=None))
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM (swarm_mj.train)
            done = rounds_done(out)
            print(f"interrupted: the teacher and {done} finished DAgger round{'s' * (done != 1)} are kept; "
                  f"`train.py --resume {out}` goes on at round {done}")
            return out
    reached = int(load_checkpoint(out / "checkpoints" / "latest.pt")["counters"]["env_steps"])
    if reached < cfg.total_steps:
        print("stage 3/3: asymmetric SAC from the student")
        run_loop(cfg.replace(resume=str(out)))
    return out
