"""Train a swarm round-up policy. `python train.py` = SAC, pixel observations, static scenario, paper
hyperparameters, 300,000 env steps, output in runs/<timestamp>. `python train.py --help` lists flags."""

import os

# Idle OpenMP workers must sleep, not spin: on a busy 2-core machine spinning threads made a torch
# update 300x slower (0.5 vs 150 updates/s). Set before torch loads its OpenMP runtime.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import tyro  # noqa: E402

from swarm_mj.rl.train_config import TrainConfig  # noqa: E402
from swarm_mj.train import train  # noqa: E402

if __name__ == "__main__":
    print(f"run directory: {train(tyro.cli(TrainConfig))}")
