"""RESULTS.md for bench/compare.py: the Table 5 layout (ours, mean ± std over seeds, beside the paper's),
fixed-layout results, learning curves averaged over seeds, trajectory figures, and a reading made from
the numbers. Reads only the run directories (metrics.csv) and the evaluations (report.json, plots/)."""

from __future__ import annotations

import json
import math
import os
import shutil
import time
import warnings
from pathlib import Path

import numpy as np
from common import machine

from compare_reading import REFERENCES, reading
from paper_table5 import PAPER

from swarm_mj.config import LAYOUTS
from swarm_mj.eval_cli import slug
from swarm_mj.report import write_text
from swarm_mj.training.loop_parts import read_metrics

# (column, report.json key, decimals), as in the paper's Table 5.
COLUMNS = (("Efficiency", "efficiency_steps", 0), ("Safety—Obstacle", "min_obstacle_clearance", 2),
           ("Safety—Inner", "min_inter_uav_distance", 2), ("Consumption", "mean_specific_thrust", 2))


def _stat(values) -> tuple[float, float] | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return (float(np.mean(vals)), float(np.std(vals))) if vals else None


def _cell(stat: tuple[float, float] | None, digits: int, pct: bool = False) -> str:
    if stat is None:
        return "/"
    scale, unit = (100.0, "%") if pct else (1.0, "")
    return f"{stat[0] * scale:.{digits}f} ± {stat[1] * scale:.{digits}f}{unit}"


def guarded_dir(name: str, guards: list[str]) -> str:
    """The folder, under a group's report folder, of a --policies row flown behind evaluate.py's guards (named by
    both, so that other guards evaluate afresh)."""
    return "guarded/" + slug(" ".join([name, *guards]).lower())


def load_entries(evals: dict, runs: dict) -> dict[str, dict[str, list[dict]]]:
    """group -> method name (or a reference's, REFERENCES) -> report.json entries, one per seed: the group's report,
    and those of its guarded --policies rows in the folders below it."""
    out: dict[str, dict[str, list[dict]]] = {}
    for group, path in evals.items():
        table: dict[str, list[dict]] = {}
        guarded = sorted(d for d in (Path(path) / "guarded").glob("*") if (d / "report.json").is_file())
        for folder, key in [(Path(path), ""), *((d, f"guarded/{d.name}|") for d in guarded)]:
            for e in json.loads((folder / "report.json").read_text())["results"]:
                src = Path(e["source"])
                run = src.parent.parent if src.parent.name == "checkpoints" else src.parent
                # A run is known by its directory, a --policies file by its own (resolved) path, a guarded row's
                # by its folder's name beside it.
                name = REFERENCES.get(e["policy"]) or runs.get(key + str(run.resolve()),
                                                               runs.get(key + str(src.resolve()), (None,)))[0]
                if name:
                    table.setdefault(name, []).append(e)
        out[group] = table
    return out


def summarise(entries: list[dict]) -> dict:
    """Over seeds: each seed's episode mean; one entry (a reference, or a row of one file) keeps its std over episodes."""
    if len(entries) == 1:
        e = entries[0]
        stats = {k: (e[k]["mean"], e[k]["std"]) if e[k]["mean"] is not None else None for _, k, _ in COLUMNS}
        stats["success_rate"] = (e["success_rate"], 0.0)
    else:
        stats = {k: _stat(e[k]["mean"] for e in entries) for _, k, _ in COLUMNS}
        stats["success_rate"] = _stat(e["success_rate"] for e in entries)
    stats["crashes"] = _stat(sum(e["collisions"].values()) / max(e["episodes"], 1) for e in entries)
    stats["seeds"] = len(entries)
    return stats


def table5(summaries: dict[str, dict[str, dict]], order: dict[str, list[str]]) -> str:
    head = ["Scenario", "Method", *[c for c, _, _ in COLUMNS], "Success Rate", "Seeds"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for scenario, names in order.items():
        first = True
        for name in names:
            if name not in summaries[scenario]:
                continue
            s = summaries[scenario][name]
            row = [scenario.capitalize() if first else "", name, *[_cell(s[k], d) for _, k, d in COLUMNS],
                   _cell(s["success_rate"], 0, pct=True), str(s["seeds"])]
            lines.append("| " + " | ".join(row) + " |")
            first = False
            if name in PAPER[scenario]:
                lines.append("| | *" + name + " (paper)* | " + " | ".join(PAPER[scenario][name]) + " | 20 runs |")
    return "\n".join(lines) + "\n"


def layouts_table(entries: dict[str, list[dict]], names: list[str]) -> str:
    lines = ["| Method | " + " | ".join(LAYOUTS) + " |", "|---|" + "---|" * len(LAYOUTS)]
    for name in names:
        eps = [ep for e in entries.get(name, []) for ep in e["per_episode"]]
        if not eps:
            continue
        cells = []
        for layout in LAYOUTS:
            here = [ep for ep in eps if ep["layout"] == layout]
            wins = [ep["efficiency_steps"] for ep in here if ep["success"]]
            cells.append(f"{len(wins)}/{len(here)}" + (f", {np.mean(wins):.0f} steps" if wins else ""))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ---- learning curves --------------------------------------------------------------------------------
def seed_curve(run: Path, grid: np.ndarray, key: str = "team_return") -> np.ndarray | None:
    """A run's `key` per training episode (team return, or success: 1 if it rounded up), moving mean over
    ~5% of its episodes, sampled on the env-step grid."""
    rows = read_metrics(run / "metrics.csv", 10**9)
    if len(rows) < 2:
        return None
    x = np.array([r["env_step"] for r in rows], float)
    y = np.array([r[key] for r in rows], float)
    w = max(1, min(50, len(y) // 20))
    smooth = np.convolve(y, np.ones(w) / w, mode="valid")
    xs = x[w - 1:]
    return np.where((grid >= xs[0]) & (grid <= xs[-1]), np.interp(grid, xs, smooth), np.nan)


# What the curves show, side by side: the return falls as round-ups come sooner (an episode that ends at
# the round-up collects fewer of the capture's +100 steps), so the round-up rate is beside it.
CURVE_PANELS = (("team_return", "team return per episode"), ("success", "training episodes rounded up"))


def plot_curves(path: Path, curves: dict[str, list[Path]], total_steps: int, title: str) -> bool:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.linspace(0, total_steps, 200)
    fig, axes = plt.subplots(1, len(CURVE_PANELS), figsize=(12, 4))
    drawn = False
    for ax, (key, label) in zip(axes, CURVE_PANELS):
        for name, runs in curves.items():
            ys = [c for c in (seed_curve(r, grid, key) for r in runs) if c is not None]
            if not ys:
                continue
            ys = np.array(ys)
            with warnings.catch_warnings():  # grid points no seed reached yet are NaN on purpose
                warnings.simplefilter("ignore", RuntimeWarning)
                mean, std = np.nanmean(ys, axis=0), np.nanstd(ys, axis=0)
            ax.plot(grid, mean, label=f"{name} ({len(ys)} seeds)")
            ax.fill_between(grid, mean - std, mean + std, alpha=0.2)
            drawn = True
        ax.set(xlabel="env step", ylabel=label)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    if drawn:
        axes[0].legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return drawn


def final_training(runs: list[Path]) -> dict[str, float] | None:
    """Means over seeds of the last 10% of training episodes: team return, round-up rate, crashed drones."""
    per_run = []
    for r in runs:
        rows = read_metrics(r / "metrics.csv", 10**9)
        if rows:
            tail = rows[-max(1, len(rows) // 10):]
            per_run.append({k: float(np.mean([x[k] for x in tail])) for k in ("team_return", "success", "crashes")})
    return {k: float(np.mean([p[k] for p in per_run])) for k in per_run[0]} if per_run else None


def overrides(cfg) -> str:
    """The --gamma / --lr / --batch-size given for every method alike, as ' except, ...', or ''."""
    given = [f"{k}={getattr(cfg, k)}" for k in ("gamma", "lr", "batch_size") if getattr(cfg, k) is not None]
    return f" except, for every method alike: {', '.join(given)}" if given else ""


def learner_knobs(out: Path) -> str:
    """The reward scale and crash penalty the runs were trained with, read from their config.json: the
    agent section for SAC and DDPG, the ppo section for PPO (flat configs of older runs: the top level)."""
    seen = set()
    for path in sorted(out.glob("*/config.json")):
        c = json.loads(path.read_text())
        section = c.get("ppo" if c.get("algo") == "ppo" else "agent", c)
        seen.add((section.get("reward_scale"), section.get("crash_penalty")))
    return "; ".join(f"learner reward scale {rs} and crash penalty {cp:,.0f}" for rs, cp in sorted(seen)) or "no runs"


# ---- the file ---------------------------------------------------------------------------------------
def copy_figures(evals: dict, entries: dict, fig_dir: Path) -> dict[str, list[Path]]:
    """Trajectory (and safety/energy) PNGs of each method's first seed, copied next to RESULTS.md."""
    copied: dict[str, list[Path]] = {}
    for group, path in evals.items():
        plots = Path(path) / "plots"
        for name, es in entries[group].items():
            scenario = es[0]["scenario"]
            src = plots / f"trajectories_{slug(es[0]['policy'])}_{scenario}.png"
            if src.is_file():
                dst = fig_dir / f"traj_{group}_{slug(name.lower())}.png"
                shutil.copyfile(src, dst)
                copied.setdefault(group, []).append(dst)
        for extra in (f"safety_{group.split('_')[0]}.png", "energy.png"):
            if (plots / extra).is_file() and "layouts" not in group:
                shutil.copyfile(plots / extra, fig_dir / f"{group}_{extra}")
                copied.setdefault(group, []).append(fig_dir / f"{group}_{extra}")
    return copied


def row_names(cfg, methods) -> dict[str, tuple[str, int]]:
    """Each run directory and --policies file, resolved, -> (its row in the tables, its seed there)."""
    out = Path(cfg.out)
    runs = {str(m.run_dir(out, s).resolve()): (m.name, s) for m in methods for s in cfg.seeds}
    guards = cfg.policy_guards()
    runs.update({(f"{guarded_dir(name, guards[name])}|" if name in guards else "") + str(Path(path).resolve()): (name, seed)
                 for name, paths in cfg.extra_policies().items() for seed, path in enumerate(paths)})
    return runs


def write_results(cfg, methods, evals: dict, wall_seconds: float, recipe: str = "") -> Path:
    """RESULTS.md; `recipe` (compare.recipe_line) says which of the state preset's knobs the runs took."""
    out, results = Path(cfg.out), Path(cfg.results)
    fig_dir = Path(cfg.figures)
    fig_dir.mkdir(parents=True, exist_ok=True)
    extra = cfg.extra_policies()
    entries = load_entries(evals, row_names(cfg, methods))
    summaries = {g: {n: summarise(es) for n, es in entries[g].items()} for g in ("static", "dynamic")}
    flown = [REFERENCES[r] for r in cfg.references]
    names = {sc: [m.name for m in methods if m.scenario == sc] + list(extra) + flown for sc in ("static", "dynamic")}
    link = lambda p: os.path.relpath(p, results.parent)  # noqa: E731
    dirs = {m: [m.run_dir(out, s) for s in cfg.seeds if (m.run_dir(out, s) / "metrics.csv").is_file()] for m in methods}
    curve_files = []
    for sc in ("static", "dynamic"):
        curves = {m.name: dirs[m] for m in methods if m.scenario == sc and m.pool == "shared" and m.obs == "state"}
        if plot_curves(fig_dir / f"curves_{sc}.png", curves, cfg.total_steps, f"Learning curves, {sc} (mean ± std over seeds)"):
            curve_files.append(fig_dir / f"curves_{sc}.png")
    pool_runs = {sc: {m.name: dirs[m] for m in methods if m.scenario == sc and m.algo == "sac" and m.obs == "state"}
                 for sc in ("static", "dynamic")}
    for sc, name in (("static", "curves_pool.png"), ("dynamic", "curves_pool_dynamic.png")):
        if len(pool_runs[sc]) > 1 and plot_curves(fig_dir / name, pool_runs[sc], cfg.total_steps,
                                                  f"SAC, {sc}: shared vs independent pools"):
            curve_files.append(fig_dir / name)
    figures = copy_figures(evals, entries, fig_dir)
    train_wall = [r[-1]["wall_seconds"] for d in dirs.values() for run in d if (r := read_metrics(run / "metrics.csv", 10**9))]
    mach = machine()
    text = [
        "# Algorithm comparison (paper Table 5)\n",
        f"Generated by `bench/compare.py` on {time.strftime('%Y-%m-%d %H:%M')}.\n",
        f"- Budget: {cfg.total_steps:,} env steps per run; seeds {list(cfg.seeds)}; observations {cfg.obs} "
        f"(SAC pixel row only with --obs pixels); dynamics {cfg.dynamics}; training episode limit {cfg.max_steps}.",
        "- Hyperparameters: " + recipe + "the paper's Tables 2-4" + overrides(cfg)
        + f"; {learner_knobs(Path(cfg.out))} (README: not in the paper, never applied to the env's reward).",
        f"- Evaluation: {cfg.episodes} random layouts per scenario from seed {cfg.eval_seed}, plus the four fixed "
        f"layouts on static; episode limit {cfg.eval_max_steps or 600}.",
        f"- Machine: {mach.get('cpu') or mach.get('processor')}, {mach.get('cpu_count')} cores, "
        f"GPU {mach.get('cuda') or 'none'}; "
        f"{mach.get('platform')}; torch {mach.get('torch')}, mujoco {mach.get('mujoco')}.",
        f"- Wall time: {sum(train_wall):,.0f} s of training over {len(train_wall)} runs (as logged by each run); "
        f"this invocation {wall_seconds:,.0f} s.\n",
        "## Table 5\n",
        "Ours: each seed's mean over its evaluation episodes, then mean ± std over seeds (a scripted reference: one controller, "
        "mean ± std over episodes; so is a --policies row of one file). Efficiency counts steps to the round-up over "
        "successful episodes only; "
        "\"/\" = no episode rounded up. Safety in m, consumption as mean specific thrust in m/s² (hover 9.81).\n",
        table5(summaries, names),
        "## Fixed layouts (static)\n",
        "Rounded up / episodes over seeds, and mean steps when rounded up.\n",
        layouts_table(entries.get("static_layouts", {}), names["static"]),
        "## Learning curves\n",
        *[f"![{p.stem}]({link(p)})\n" for p in curve_files],
        "## Trajectories and evaluation figures\n",
        *[f"- {g}: " + ", ".join(f"[{p.stem}]({link(p)})" for p in ps) for g, ps in figures.items()],
        "\n## Reading (generated from the numbers above)\n",
        reading(summaries, {sc: {n: final_training(r) for n, r in rs.items()} for sc, rs in pool_runs.items()},
                cfg.total_steps),
    ]
    # A reading written by people lives beside the figures, so regenerating the numbers keeps it.
    human = fig_dir / "reading.md"
    if human.is_file():
        text += ["\n## Reading (by the developers)\n", human.read_text().strip(), ""]
    results.parent.mkdir(parents=True, exist_ok=True)
    write_text(results, "\n".join(text))
    return results
