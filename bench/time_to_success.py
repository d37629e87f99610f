"""Time to success: train with train.py's loop, then evaluate 20 episodes with evaluate.py's code.

Prints JSON: the train budget in env steps, wall seconds, the evaluated success rate and Table-5
metrics, and where the success rate first crossed each threshold during training (from metrics.csv,
a running mean of 20 training episodes). The arguments are train.py's: a preset, then any flag, e.g.

    MUJOCO_GL=egl python bench/time_to_success.py state --env.dynamics point_mass --seed 1

An interrupted run is evaluated as it stands with `--resume RUN_DIR --total-steps N` (N at or below the
steps it reached); a larger N continues its training first.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # idle OpenMP threads must not spin on 2 cores

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from common import emit  # noqa: E402

from swarm_mj import evaluate as ev  # noqa: E402
from swarm_mj.metrics import aggregate  # noqa: E402
from swarm_mj.training.presets import parse_cli  # noqa: E402
from swarm_mj.training.train_config import TrainConfig  # noqa: E402
from swarm_mj.train import read_metrics, train  # noqa: E402

EVAL_EPISODES = 20
EVAL_SEED = 1_000  # evaluation layouts are never the training seeds' first layouts


def first_crossing(rows: list[dict], threshold: float, window: int = 20) -> int | None:
    """Env step at which the running training success rate first reached threshold."""
    success = np.array([r["success"] for r in rows], float)
    for i in range(window - 1, len(rows)):
        if success[i - window + 1: i + 1].mean() >= threshold:
            return int(rows[i]["env_step"])
    return None


def evaluate_run(run_dir: str | Path, scenario: str) -> dict:
    """Table-5 summary of a run's policy over the EVAL_EPISODES layouts from EVAL_SEED."""
    spec = ev.resolve_policy(str(run_dir))
    result = ev.evaluate(spec, scenario, ev.episode_plan(EVAL_EPISODES, None, EVAL_SEED))
    return aggregate(result.per_episode)


def main() -> None:
    cfg = parse_cli(sys.argv[1:], prog="time_to_success.py")
    out = train(cfg)  # with --resume DIR and --total-steps at or below its steps: just evaluates DIR
    # The run's own config: with --resume the command line holds only the runtime flags, not the scenario.
    cfg = TrainConfig.from_dict(json.loads((Path(out) / "config.json").read_text()))
    summary = evaluate_run(out, cfg.env.scenario)
    rows = read_metrics(Path(out) / "metrics.csv", 10**9)
    emit({
        "benchmark": "time_to_success", "run_dir": str(out), "algo": cfg.algo, "obs": cfg.obs,
        "dynamics": cfg.env.dynamics, "scenario": cfg.env.scenario, "pool": getattr(cfg, "pool", "shared"),
        "env_steps": rows[-1]["env_step"] if rows else 0,
        "train_wall_seconds": rows[-1]["wall_seconds"] if rows else 0.0,  # the run's own clock, across resumes
        "train_episodes": len(rows),
        "train_success_running20_first_reached": {str(t): first_crossing(rows, t) for t in (0.5, 0.8, 0.9)},
        "eval_episodes": EVAL_EPISODES, "eval_success_rate": summary.get("success_rate"), "eval": summary,
        "hyperparameters": {k: v for k, v in cfg.to_dict().items() if k not in ("out", "resume")},
    })


if __name__ == "__main__":
    main()
