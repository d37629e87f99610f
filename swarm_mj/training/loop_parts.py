"""Pieces of the training loop that every learner shares: counters, the per-episode bookkeeping that
becomes metrics.csv, and the metrics / learning-curve / pool files (the off-policy pool writer is
swarm_mj.training.decisions).

Episode bookkeeping reads only the env's team reward and info, never a learner, so SAC, DDPG and PPO
(shared or independent) produce the same metrics.csv rows.
"""

from __future__ import annotations

import csv
import dataclasses
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarm_mj.training.checkpoint import atomic_write, atomic_write_text

METRIC_FIELDS = ("env_step", "episode", "team_return", "success", "steps", "crashes", "wall_seconds")
INFO_KEYS = ("agent_rewards", "crashed", "rounded_up")  # what the loop reads of the env's step info


@dataclass
class Counters:
    env_steps: int = 0
    episodes: int = 0
    wall_seconds: float = 0.0

    @classmethod
    def from_dict(cls, data: dict) -> Counters:
        # Older checkpoints also carry update_debt, which now lives with the off-policy learner.
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


class Schedule:
    """The env steps at which the loop next logs the learner, evaluates and checkpoints; `due` says
    whether one is due now and, if so, moves it on by its period (a period of 0: never)."""

    def __init__(self, env_steps: int, **every: int) -> None:
        self.every = every
        self.next = {name: env_steps + period for name, period in every.items() if period}

    def due(self, name: str, env_steps: int) -> bool:
        if name not in self.next or env_steps < self.next[name]:
            return False
        self.next[name] += self.every[name]
        return True


@dataclass
class EpisodeStats:
    """Running per-env episode sums, reset when that env's episode ends."""
    team_return: np.ndarray
    steps: np.ndarray
    rows: list[dict] = field(default_factory=list)


def step_info(infos: dict, k: int, ended: bool, keys: tuple[str, ...] = INFO_KEYS) -> dict:
    """Env k's info of the step just taken: after a SAME_STEP autoreset it is in final_info."""
    source = infos["final_info"] if ended else infos
    return {key: source[key][k] for key in keys}


def record_episodes(stats: EpisodeStats, team_reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                    infos: dict, counters: Counters) -> list[dict]:
    """Add this step to the running sums; return the metrics.csv rows of the episodes that just ended."""
    finished = []
    for k in range(len(team_reward)):
        stats.team_return[k] += team_reward[k]
        stats.steps[k] += 1
        if not (terminated[k] or truncated[k]):
            continue
        info = step_info(infos, k, True)
        counters.episodes += 1
        finished.append({"env_step": counters.env_steps, "episode": counters.episodes,
                         "team_return": float(stats.team_return[k]), "success": int(bool(info["rounded_up"])),
                         "steps": int(stats.steps[k]), "crashes": int(np.asarray(info["crashed"], bool).sum()),
                         "wall_seconds": round(counters.wall_seconds, 2)})
        stats.team_return[k], stats.steps[k] = 0.0, 0
    return finished


# ---- files ------------------------------------------------------------------------------------------
def write_csv(path: Path, rows: list[dict], fieldnames: tuple[str, ...]) -> None:
    """The whole table, written atomically (a reader never sees half a file)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fieldnames)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def write_metrics(path: Path, rows: list[dict]) -> None:
    write_csv(path, rows, METRIC_FIELDS)


def read_metrics(path: Path, max_episode: int) -> list[dict]:
    if not path.is_file():
        return []
    with path.open() as f:
        rows = [r for r in csv.DictReader(f) if int(r["episode"]) <= max_episode]
    return [{k: (float(v) if k in ("team_return", "wall_seconds") else int(v)) for k, v in r.items()} for r in rows]


def plot_learning_curve(path: Path, rows: list[dict], title: str) -> None:
    """Episode team return vs env step, raw and smoothed (paper Fig. 6)."""
    if not rows:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["env_step"] for r in rows])
    returns = np.array([r["team_return"] for r in rows])
    window = max(1, min(50, len(returns) // 10))
    smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, returns, alpha=0.25, label="episode")
    ax.plot(steps[window - 1:], smooth, label=f"mean of {window}")
    ax.set(xlabel="env step", ylabel="team return", title=title)
    ax.legend()
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    plt.close(fig)


def save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:
            np.savez(f, **arrays)
    atomic_write(path, write)


def load_arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}
