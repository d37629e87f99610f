"""The paper's figures from episode records and report entries (PNG, matplotlib Agg, headless).

Fig. 6 learning curve (from a run's metrics.csv), Fig. 7 top-down trajectories per layout, Fig. 8 swarm
snapshots of a dynamic episode, Fig. 9 distance to target over time, Fig. 10 safety bars, Fig. 11 energy
bars. Each function draws one file, written atomically.
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarm_mj.report import atomic_path  # noqa: E402

SNAPSHOT_STEPS = (100, 150, 200, 300, 600)  # paper Fig. 8


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return Path(path)


def _track(record: dict) -> tuple[np.ndarray, np.ndarray]:
    """(T+1,N,2) drone and (T+1,2) target positions including the start state."""
    drones = np.concatenate([record["start_positions"][None, :, :2], record["positions"][:, :, :2]])
    target = np.concatenate([record["start_target"][None, :2], record["target"][:, :2]])
    return drones, target


def _arena(ax, record: dict, geo: dict) -> None:
    lo, hi = geo["region_low"], geo["region_high"]
    ax.add_patch(plt.Rectangle((lo, lo), hi - lo, hi - lo, fill=False, ls="--", color="0.4", lw=1))
    for x, y in record["obstacle_xy"]:
        ax.add_patch(plt.Circle((x, y), geo["obstacle_radius"], color="0.35", alpha=0.8))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _draw_swarm(ax, record: dict, geo: dict, upto: int, legend: bool) -> None:
    drones, target = _track(record)
    upto = min(upto, len(drones) - 1)
    colors = plt.cm.tab10(np.arange(drones.shape[1]) % 10)
    ax.plot(target[: upto + 1, 0], target[: upto + 1, 1], color="red", lw=1.2, ls=":", label="target path")
    for i in range(drones.shape[1]):
        tr = drones[: upto + 1, i]
        ax.plot(tr[:, 0], tr[:, 1], color=colors[i], lw=1.2, label=f"UAV {i}" if legend else None)
        ax.plot(*tr[0], "o", color=colors[i], ms=4, mfc="none")
        ax.add_patch(plt.Circle(tr[-1], geo["drone_radius"], color=colors[i]))
    ax.plot(*target[upto], "*", color="red", ms=12, label="target")
    ax.add_patch(plt.Circle(target[upto], geo["d_goal"], fill=False, color="red", ls="--", lw=0.8))


def _zoom(ax, record: dict, margin: float = 3.0) -> None:
    """Frame the action: drones, target and obstacles, not the whole 30 m region."""
    drones, target = _track(record)
    pts = np.concatenate([drones.reshape(-1, 2), target, record["obstacle_xy"]])
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])


def plot_trajectories(records: list, path: Path, geo: dict, title: str) -> Path:
    """Fig. 7: one top-down panel per episode (up to 4), start circles, final positions, capture ring."""
    records = records[:4]
    fig, axes = plt.subplots(1, len(records), figsize=(4.6 * len(records), 4.6), squeeze=False)
    for ax, rec in zip(axes[0], records):
        _arena(ax, rec, geo)
        _draw_swarm(ax, rec, geo, len(rec["positions"]), legend=ax is axes[0][0])
        _zoom(ax, rec)
        outcome = f"rounded up at step {_captured(rec)}" if _captured(rec) else "not rounded up"
        ax.set_title(f"{rec['label']}: {outcome}", fontsize=9)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return _save(fig, path)


def plot_snapshots(record: dict, path: Path, geo: dict, title: str, steps=SNAPSHOT_STEPS) -> Path:
    """Fig. 8: the swarm at fixed steps of one episode; steps past the end show the final state."""
    fig, axes = plt.subplots(1, len(steps), figsize=(3.8 * len(steps), 4.0), squeeze=False)
    last = len(record["positions"])
    for ax, step in zip(axes[0], steps):
        _arena(ax, record, geo)
        _draw_swarm(ax, record, geo, step, legend=False)
        _zoom(ax, record)
        ax.set_title(f"step {step}" + (f" (ended at {last})" if step > last else ""), fontsize=9)
    fig.suptitle(title)
    return _save(fig, path)


def _captured(record: dict):
    hits = np.flatnonzero(record["rounded_up"])
    return int(hits[0]) + 1 if hits.size else None


def plot_distance(records: list, path: Path, d_goal: float, dt: float, title: str) -> Path:
    """Fig. 9: each drone's distance to the target over time, with d_goal and the capture step."""
    records = records[:4]
    fig, axes = plt.subplots(1, len(records), figsize=(4.6 * len(records), 3.6), squeeze=False)
    for ax, rec in zip(axes[0], records):
        d = rec["distance_to_target"]
        steps = np.arange(1, len(d) + 1)
        for i in range(d.shape[1]):
            ax.plot(steps, d[:, i], lw=1.2, label=f"UAV {i}")
        ax.axhline(d_goal, color="red", ls="--", lw=1, label=f"d_goal = {d_goal:g} m")
        if _captured(rec):
            ax.axvline(_captured(rec), color="green", ls=":", lw=1, label="rounded up")
        ax.set_xlabel(f"step ({dt:g} s each)")
        ax.set_ylabel("distance to target (m)")
        ax.set_title(rec["label"], fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def _bars(ax, entries: list, keys: list, labels: list) -> None:
    width = 0.8 / max(len(entries), 1)
    x = np.arange(len(keys))
    for j, e in enumerate(entries):
        means = [e[k]["mean"] if e[k]["mean"] is not None else np.nan for k in keys]
        stds = [e[k]["std"] if e[k]["std"] is not None else 0.0 for k in keys]
        ax.bar(x + (j - (len(entries) - 1) / 2) * width, means, width, yerr=stds, capsize=3, label=e["policy"])
    ax.set_xticks(x, labels)
    ax.grid(axis="y", alpha=0.3)


def plot_safety(entries: list, path: Path, title: str) -> Path:
    """Fig. 10: minimum obstacle clearance and minimum inter-UAV distance per policy (mean ± std)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    _bars(ax, entries, ["min_obstacle_clearance", "min_inter_uav_distance"],
          ["min. clearance to obstacle surface", "min. distance between UAVs"])
    # Contact thresholds differ per bar group: surface clearance = 1 airframe radius, centre distance = 2.
    ax.hlines([0.25, 0.5], [-0.45, 0.55], [0.45, 1.45], colors="red", linestyles=":", lw=1.5,
              label="contact: 0.25 m to a surface, 0.5 m between centres")
    ax.set_ylabel("distance (m)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_energy(entries: list, path: Path, title: str) -> Path:
    """Fig. 11: mean specific thrust per policy and scenario (mean ± std), hover at 9.81."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    scenarios = sorted({e["scenario"] for e in entries}, key=["static", "dynamic", "evasive"].index)
    policies = list(dict.fromkeys(e["policy"] for e in entries))
    width = 0.8 / max(len(policies), 1)
    for j, pol in enumerate(policies):
        xs, means, stds = [], [], []
        for k, sc in enumerate(scenarios):
            e = next((e for e in entries if e["policy"] == pol and e["scenario"] == sc), None)
            if e and e["mean_specific_thrust"]["mean"] is not None:
                xs.append(k + (j - (len(policies) - 1) / 2) * width)
                means.append(e["mean_specific_thrust"]["mean"])
                stds.append(e["mean_specific_thrust"]["std"])
        ax.bar(xs, means, width, yerr=stds, capsize=3, label=pol)
    ax.axhline(9.81, color="0.3", ls="--", lw=1, label="hover (9.81)")
    ax.set_xticks(np.arange(len(scenarios)), scenarios)
    ax.set_ylabel("mean specific thrust (m/s²)")
    ax.set_ylim(bottom=min(8.0, ax.get_ylim()[0]))
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def read_metrics_csv(path: Path) -> dict:
    """Columns of a train.py metrics.csv as float arrays (env_step, episode, team_return, success, ...)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    out = {}
    for key in rows[0]:
        try:
            out[key] = np.array([float(r[key]) for r in rows])
        except (TypeError, ValueError):
            continue
    return out


def plot_learning_curve(curves: dict, path: Path, title: str, window: int = 20) -> Path:
    """Fig. 6: team return per training episode over env steps, raw and moving average, per policy."""
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    for label, cols in curves.items():
        x, y = cols["env_step"], cols["team_return"]
        line, = ax.plot(x, y, lw=0.6, alpha=0.35)
        if len(y) >= 2:
            w = max(1, min(window, len(y) // 2))
            smooth = np.convolve(y, np.ones(w) / w, mode="valid")
            ax.plot(x[w - 1:], smooth, color=line.get_color(), lw=1.8, label=f"{label} ({w}-episode mean)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("team return per episode (sum over 5 UAVs)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)
