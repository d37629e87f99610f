"""Train a swarm round-up policy. `python train.py` = SAC, pixel observations, static scenario, paper
hyperparameters, 300,000 env steps, output in runs/<timestamp>. `python train.py --help` lists flags."""

import sys

import tyro

from swarm_mj.rl.checkpoint import CheckpointError
from swarm_mj.rl.train_config import TrainConfig
from swarm_mj.train import train

if __name__ == "__main__":
    config = tyro.cli(TrainConfig)  # bad flags and values: tyro's one error box, exit code 2
    try:
        print(f"run directory: {train(config)}")
    except (CheckpointError, ValueError) as err:  # a bad --resume directory or checkpoint: one line
        print(f"train.py: error: {err}", file=sys.stderr)
        sys.exit(2)
