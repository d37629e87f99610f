"""Distil a state-observation SAC run into a pixel-camera actor (DAgger), e.g.

    MUJOCO_GL=egl python distill.py --teacher runs/state_run --out runs/pixel_student

The student directory is a pixel-mode SAC run: `evaluate.py` reads it, `train.py --resume` continues it.
A stopped run goes on at its next round with the same command and `--resume`."""

import sys

import tyro

from swarm_mj.training.checkpoint import CheckpointError
from swarm_mj.training.distill import DistillConfig, distill

if __name__ == "__main__":
    config = tyro.cli(DistillConfig)
    try:
        print(f"student run directory: {distill(config)}")
    except (CheckpointError, ValueError) as err:
        print(f"distill.py: error: {err}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print(f"distill.py: interrupted; the last finished round's student is in "
              f"{config.out_dir() / 'checkpoints' / 'latest.pt'}, and the same command with --resume goes on "
              "at the next round", file=sys.stderr)
        sys.exit(130)
