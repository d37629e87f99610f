"""Train a swarm round-up policy. `python train.py` = SAC, pixel observations, static scenario, paper
hyperparameters, 300,000 env steps, output in runs/<timestamp>. `python train.py --help` lists flags."""

import tyro

from swarm_mj.rl.train_config import TrainConfig
from swarm_mj.train import train

if __name__ == "__main__":
    print(f"run directory: {train(tyro.cli(TrainConfig))}")
