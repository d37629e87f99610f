"""Does a run stopped by SIGTERM and resumed train what an uninterrupted run trains, at a real budget?

Trains a run's config twice, side by side, each in its own process with one torch thread: once straight
through, once stopped by SIGTERM (as a scheduler's preemption) once its metrics pass `--stop-at` env steps,
then resumed (`--resume`) to the same budget. Both keep their pool (`--save-pool`). Compares the two
`policy.pt` weight for weight, and the episodes of their `metrics.csv` (wall time aside); with `--reference`,
also against an existing run of that config trained without a stop (e.g. a comparison's run).

    MUJOCO_GL=egl python bench/exact_resume.py runs/compare_recipe/ddpg_static_seed2 --stop-at 75000 \\
        --reference runs/compare_recipe/ddpg_static_seed2 --out runs/exact_resume \\
        > bench/results/exact_resume_epyc.json
"""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit  # noqa: E402

from swarm_mj.training.checkpoint import load_checkpoint  # noqa: E402
from swarm_mj.training.train_config import TrainConfig  # noqa: E402

TRAIN = ("import json, sys; from swarm_mj.train import train; from swarm_mj.training.train_config import TrainConfig; "
         "train(TrainConfig.from_dict(json.load(open(sys.argv[1]))))")


@dataclasses.dataclass
class Args:
    config: tyro.conf.Positional[str]  # a run directory (its config.json) or a config.json
    stop_at: int = 75_000  # env steps after which the stopped copy gets SIGTERM
    out: str = "runs/exact_resume"  # OUT/straight and OUT/stopped
    reference: str | None = None  # an existing uninterrupted run of the same config, compared too
    poll: float = 2.0  # s between looks at the stopped copy's metrics


def config_of(path: str) -> dict:
    p = Path(path)
    return json.loads((p / "config.json" if p.is_dir() else p).read_text())


def start(cfg: TrainConfig, folder: Path) -> subprocess.Popen:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "run_config.json").write_text(json.dumps(cfg.to_dict()))
    with (folder / "train.log").open("a") as log:  # the child keeps its own copy of the file
        return subprocess.Popen([sys.executable, "-c", TRAIN, str(folder / "run_config.json")], stdout=log,
                                stderr=subprocess.STDOUT)


def last_env_step(run: Path) -> int:
    metrics = run / "metrics.csv"
    if not metrics.is_file():
        return 0
    lines = metrics.read_text().splitlines()
    return int(lines[-1].split(",")[0]) if len(lines) > 1 else 0


def episodes(run: Path) -> list[str]:
    return [line.rsplit(",", 1)[0] for line in (run / "metrics.csv").read_text().splitlines()]


def largest_difference(a: Path, b: Path) -> float:
    """Over every floating-point tensor of the two policies' agent state (networks, targets, optimisers)."""
    def tensors(d, prefix=""):
        for k, v in (d.items() if isinstance(d, dict) else enumerate(d)):
            if isinstance(v, dict | list):
                yield from tensors(v, f"{prefix}{k}/")
            elif isinstance(v, torch.Tensor) and v.dtype.is_floating_point:
                yield f"{prefix}{k}", v
    x, y = (dict(tensors(load_checkpoint(p / "policy.pt")["agent"])) for p in (a, b))
    if x.keys() != y.keys():
        raise ValueError(f"{a} and {b} hold different networks")
    return max(float((x[k] - y[k]).abs().max()) for k in x)


def main(args: Args) -> dict:
    base = TrainConfig.from_dict(config_of(args.config))
    out = Path(args.out)
    straight, stopped = out / "straight", out / "stopped"
    plain = base.replace(save_pool=True, torch_threads=1, resume=None)
    t0 = time.time()
    procs = {"straight": start(plain.replace(out=str(straight)), straight),
             "stopped": start(plain.replace(out=str(stopped)), stopped)}
    while procs["stopped"].poll() is None and last_env_step(stopped) < args.stop_at:
        time.sleep(args.poll)
    procs["stopped"].send_signal(signal.SIGTERM)
    procs["stopped"].wait()
    stopped_at = load_checkpoint(stopped / "checkpoints" / "latest.pt")["counters"]["env_steps"]
    resumed = start(plain.replace(out=str(stopped), resume=str(stopped)), stopped)
    codes = {"straight": procs["straight"].wait(), "resumed": resumed.wait()}
    if any(codes.values()):
        raise SystemExit(f"exact_resume: a training process failed {codes}; see {out}/*/train.log")
    result = {"bench": "bench/exact_resume.py", "config": args.config, "algo": base.algo, "scenario": base.env.scenario,
              "seed": base.seed, "total_steps": base.total_steps, "stopped_at_env_step": stopped_at,
              "largest_weight_difference": largest_difference(straight, stopped),
              "same_episodes": episodes(straight) == episodes(stopped), "wall_seconds": round(time.time() - t0, 1)}
    if args.reference:
        ref = Path(args.reference)
        result["reference"] = {"run": str(ref), "largest_weight_difference": largest_difference(ref, stopped),
                               "same_episodes": episodes(ref) == episodes(stopped)}
    emit(result)
    return result


if __name__ == "__main__":
    main(tyro.cli(Args))
