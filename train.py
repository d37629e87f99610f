"""Train a swarm round-up policy: `python train.py [PRESET] [flags]`.

Presets (swarm_mj.training.presets): `pixels` (the default: a camera-only quadrotor policy), `state`, `paper`.
`python train.py --help` lists them; `python train.py PRESET --help` lists every flag with its default.
Flags given without a preset apply to the default one; `--resume RUN` continues a run with its own config.
"""

import sys

from swarm_mj.training.checkpoint import CheckpointError
from swarm_mj.training.presets import parse_cli
from swarm_mj.training.workers import WorkerFailed
from swarm_mj.train import train

if __name__ == "__main__":
    config = parse_cli(sys.argv[1:])  # bad flags and values: tyro's one error box, exit code 2
    try:
        print(f"run directory: {train(config)}")
    except (CheckpointError, ValueError, WorkerFailed) as err:  # a bad --resume directory, checkpoint or worker: one line
        print(f"train.py: error: {err}", file=sys.stderr)
        sys.exit(2)
