"""Evaluation report: results -> report.json dict -> Markdown table in the layout of the paper's Table 5.

Also the atomic file helpers every evaluation output goes through (write a temp file in the same
directory, then os.replace), so a crash or Ctrl-C never leaves a half-written report, plot or video.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path

from swarm_mj import metrics

# Table 5 columns, then extras after (the brief: same layout as the paper, extra columns after).
COLUMNS = [
    ("Efficiency", "efficiency_steps", 0),
    ("Safety—Obstacle", "min_obstacle_clearance", 2),
    ("Safety—Inner", "min_inter_uav_distance", 2),
    ("Consumption", "mean_specific_thrust", 2),
]
EXTRA_COLUMNS = [("Max bearing gap (deg)", "max_bearing_gap_deg", 1), ("Ring spacing (m)", "ring_inter_uav_distance", 2),
                 ("Ring radius (m)", "ring_radius", 2), ("Ring bound (steps)", "ring_bound_steps", 0),
                 ("Steps / bound", "efficiency_ratio", 2)]


def _clean(value):
    """JSON has no NaN/inf: they become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "item"):  # numpy scalars
        return _clean(value.item())
    return value


def result_entry(result) -> dict:
    """One (policy, scenario) block of report.json."""
    summary = metrics.aggregate(result.per_episode)
    spec = result.spec
    return _clean({
        "policy": spec.label,
        "source": spec.source,
        "algo": spec.algo,
        "scenario": result.scenario,
        "observation": result.env_kwargs.get("observation", "state"),
        "dynamics": result.env_kwargs.get("dynamics", "quadrotor"),
        "env_kwargs": result.env_kwargs,
        **summary,
        "per_episode": result.per_episode,
    })


def build_report(results, meta: dict) -> dict:
    return {"meta": _clean(meta), "results": [result_entry(r) for r in results]}


def _cell(stat: dict, digits: int) -> str:
    if not stat or stat.get("mean") is None:
        return "/"  # the paper's mark for "did not reach the target"
    return f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"


def markdown_table(report: dict) -> str:
    """Scenario | Method | Efficiency | Safety—Obstacle | Safety—Inner | Consumption | Success Rate | extras."""
    head = ["Scenario", "Method"] + [c[0] for c in COLUMNS] + ["Success Rate", "No crash"] + [c[0] for c in EXTRA_COLUMNS] + [
        "Crashed drones (obstacle/drone/floor/region)", "Episodes"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    last_scenario = None
    for entry in sorted(report["results"], key=lambda e: _scenario_order(e["scenario"])):
        scenario = entry["scenario"].capitalize() if entry["scenario"] != last_scenario else ""
        last_scenario = entry["scenario"]
        c = entry["collisions"]
        row = [scenario, entry["policy"]] + [_cell(entry[k], d) for _, k, d in COLUMNS]
        row += [f"{100 * entry['success_rate']:.0f}%", f"{100 * entry['crash_free_rate']:.0f}%"]
        row += [_cell(entry[k], d) for _, k, d in EXTRA_COLUMNS]
        row += ["/".join(str(c[k]) for k in metrics.COLLISION_KINDS.values()), str(entry["episodes"])]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def _scenario_order(name: str) -> int:
    order = ("static", "dynamic", "evasive")
    return order.index(name) if name in order else len(order)


def markdown_report(report: dict) -> str:
    meta = report["meta"]
    notes = (
        "Efficiency: steps (0.05 s each) until rounded up, over successful episodes only. "
        "Safety—Obstacle: minimum drone-centre to cylinder-surface distance (m); Safety—Inner: minimum "
        "centre-to-centre distance between drones (m); both the per-episode minimum, over flying drones. "
        "Consumption: mean specific thrust (m/s², hover = 9.81). Max bearing gap: largest angle between "
        "neighbouring drones seen from the target, averaged over the hold that ended in the round-up, the "
        "ring as formed (72° = perfect ring of 5); Ring spacing: the minimum inter-UAV distance over the "
        "same steps (2.35 m on a perfect 2 m ring of 5); Ring radius: the drones' mean distance from the target over "
        "them (an even ring of N at radius R is 2 R sin(180°/N) apart). Ring bound: the fewest steps in which every drone, "
        "from rest at a_max then at v_max, could reach its own slot of a ring of N at 1.9 m (static target, "
        "every episode) plus the 10-step hold; Steps / bound is each round-up's efficiency against it. "
        "No crash: the share of episodes in which no drone crashed. "
        "Crashed drones by cause over all episodes (region: left the field). Values: mean ± std over episodes."
    )
    settings = ", ".join(f"{k}={v}" for k, v in meta.items() if k not in ("argv",))
    return f"# Evaluation report\n\n{settings}\n\n{markdown_table(report)}\n{notes}\n"


# -- atomic outputs ----------------------------------------------------------------------------------
@contextlib.contextmanager
def atomic_path(path: Path, suffix: str | None = None):
    """Yield a temp path beside `path`; on success it replaces `path`, on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix or path.suffix, dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs should read like normal files
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: Path, data) -> None:
    write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")
