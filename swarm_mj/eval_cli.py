"""`evaluate.py POLICY... [options]`: evaluate policies and write report.json, report.md, plots, videos.

Input problems (unknown policy, missing or corrupt checkpoint, bad --layouts, incompatible override) are
found before anything is written and end with ONE line on stderr and exit code 2. Outputs are written
atomically, videos last-moved into place, so an error never leaves half-written files behind.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from swarm_mj.config import ROUTE_MAPS, EnvConfig, fresh_frame_every  # noqa: E402
from swarm_mj.evaluate import (EvalError, episode_plan, env_kwargs_for, evaluate, parse_layouts,  # noqa: E402
                               parse_scenarios, resolve_policy)
from swarm_mj import depth_shield  # noqa: E402
from swarm_mj.geofence import check_margin  # noqa: E402
from swarm_mj.report import build_report, markdown_report, write_json, write_text  # noqa: E402


class OneLineParser(argparse.ArgumentParser):
    """argparse prints usage plus the error; the contract here is one line and exit code 2."""

    def error(self, message):
        raise EvalError(message)


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="evaluate.py", description=__doc__.splitlines()[0])
    p.add_argument("policies", nargs="+", metavar="POLICY",
                   help="run directory or checkpoint file from train.py, or a builtin: apf, random, planner (a "
                        "path planner round the layout), planner-depth (round what the depth cameras map); "
                        "apf:FIELD=VALUE,... changes the APF's gains (swarm_mj.baselines.apf.APFGains), "
                        "planner:FIELD=VALUE,... a planner's (swarm_mj.baselines.planner.PlannerGains)")
    p.add_argument("--scenario", default="static", help="static, dynamic, evasive, or a comma list")
    p.add_argument("--layouts", default=None, help="comma list of fixed test layouts: up,down,left,right")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per policy and scenario (default 20; with --layouts one per layout)")
    p.add_argument("--seed", type=int, default=0, help="first episode seed (episode i uses seed+i)")
    p.add_argument("--max-steps", type=int, default=None, help="episode limit (default: the env's 600)")
    p.add_argument("--video", action="store_true", help="write H.264 videos of filmed episodes")
    p.add_argument("--video-episodes", type=int, default=2,
                   help="without --layouts: film this many first episodes (default 2)")
    p.add_argument("--out", default="eval_out", help="output directory (default eval_out)")
    p.add_argument("--obs", default=None, help="override the observation mode: state or pixels")
    p.add_argument("--dynamics", default=None, help="override the dynamics: quadrotor or point_mass")
    p.add_argument("--num-drones", type=int, default=None,
                   help="fly a swarm of this size (1-16) instead of the trained one: the observation lists the "
                        "nearest neighbours, whatever the swarm's size")
    p.add_argument("--num-obstacles", type=int, default=None,
                   help="this many obstacles (0-16; up to 12 fit a random layout) instead of the trained number")
    p.add_argument("--geofence", type=float, default=None, metavar="M",
                   help="fly every policy behind a braking geofence that stops each drone M metres inside the "
                        "region (swarm_mj.geofence; default: none)")
    p.add_argument("--depth-shield", type=float, default=None, metavar="M",
                   help="fly every camera policy behind a braking shield that stops each drone M metres short of "
                        "what its depth cameras show ahead (swarm_mj.depth_shield; default: none)")
    p.add_argument("--obstacle-berth", type=float, default=None, metavar="M",
                   help="with --depth-shield: stop each drone M metres short of an obstacle instead (a column of "
                        "its depth images that shows a pillar; swarm_mj.depth_shield; default: the shield's margin)")
    p.add_argument("--route-map", default=None, metavar="MAP",
                   help="for policies told a mission route (--env.mission-route): plan it round this map instead of "
                        f"the trained one, one of {list(ROUTE_MAPS)} (depth: what the drones' depth cameras have "
                        "shown so far; default: the policy's)")
    p.add_argument("--route-clearance", type=float, default=None, metavar="M",
                   help="for policies told a mission order (--env.mission-slots): plan its slots and route to keep M "
                        "metres from the obstacle surfaces (default: the policy's own, 2.4 for every shipped one)")
    p.add_argument("--action-repeat", type=int, default=None, metavar="K",
                   help="trained policies decide every K steps (K x 0.05 s) instead of their training's action "
                        "repeat, holding each action in between; a camera policy's cameras then render every "
                        "gcd(K, its render_every) steps, so that each decision reads a fresh frame (default: the "
                        "policy's)")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    return p


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "policy"


def filmed_indices(plan, layouts, video_episodes: int) -> set[int]:
    """With layouts: the first episode of each layout; otherwise the first `video_episodes`."""
    if layouts:
        first = {}
        for i, ep in enumerate(plan):
            first.setdefault(ep.layout, i)
        return set(first.values())
    return set(range(min(video_episodes, len(plan))))


def decide_every(repeat: int | None, specs) -> None:
    """--action-repeat: each trained policy decides every `repeat` steps; its cameras render at least that often."""
    if repeat is None:
        return
    if isinstance(repeat, bool) or repeat < 1:
        raise EvalError(f"--action-repeat {repeat} is not valid; it must be a whole number of steps, at least 1")
    for s in specs:
        if s.policy is None:
            raise EvalError(f"--action-repeat cannot fly {s.label}: a scripted controller acts at every step")
    for s in specs:
        s.policy.set_action_repeat(repeat)
        if s.env_kwargs.get("observation") == "pixels":
            s.env_kwargs["render_every"] = fresh_frame_every(repeat, s.env_kwargs.get("render_every", EnvConfig().render_every))
        s.label = f"{s.label}+repeat-{repeat}"


def check_inputs(args):
    """Everything that can be wrong with the inputs, checked before any output or episode."""
    scenarios = parse_scenarios(args.scenario)
    layouts = parse_layouts(args.layouts)
    if args.episodes is not None and args.episodes < 1:
        raise EvalError(f"--episodes {args.episodes} is not valid; it must be at least 1")
    if args.video_episodes < 0:
        raise EvalError(f"--video-episodes {args.video_episodes} is not valid; it must be >= 0")
    specs = [resolve_policy(name, args.obs, args.dynamics) for name in args.policies]
    field = {k: v for k, v in (("num_drones", args.num_drones), ("num_obstacles", args.num_obstacles)) if v is not None}
    if args.obstacle_berth is not None and args.depth_shield is None:
        raise EvalError(f"--obstacle-berth {args.obstacle_berth} needs --depth-shield: it widens the shield's margin")
    for flag, margin in (("--geofence", args.geofence), ("--depth-shield", args.depth_shield),
                         ("--obstacle-berth", args.obstacle_berth), ("--route-clearance", args.route_clearance)):
        try:
            if margin is not None:
                check_margin(margin)
        except ValueError:
            raise EvalError(f"{flag} {margin} is not valid; it must be a positive number of metres") from None
    if args.depth_shield is not None:
        for s in specs:
            reason = depth_shield.why_not(EnvConfig(**env_kwargs_for(s, scenarios[0], args.max_steps)))
            if reason:
                raise EvalError(f"--depth-shield cannot fly {s.label}: {reason}")
    if args.route_map is not None and args.route_map not in ROUTE_MAPS:
        raise EvalError(f"--route-map {args.route_map!r} is not valid; choose one of {list(ROUTE_MAPS)}")
    for s in specs:
        if args.route_map is not None and not s.env_kwargs.get("mission_route"):
            raise EvalError(f"--route-map cannot fly {s.label}: it was not told a mission route (--env.mission-route)")
        if args.route_clearance is not None and not s.env_kwargs.get("mission_slots"):
            raise EvalError(f"--route-clearance cannot fly {s.label}: it was not told a mission order "
                            "(--env.mission-slots)")
    decide_every(args.action_repeat, specs)
    for s in specs:
        s.env_kwargs.update(field)
        if args.route_map is not None:
            s.env_kwargs["route_map"], s.label = args.route_map, f"{s.label}+route-{args.route_map}"
        if args.route_clearance is not None:
            s.env_kwargs["mission_clearance"] = args.route_clearance
            s.label = f"{s.label}+route-clearance-{args.route_clearance:g}"
        if args.depth_shield is not None:
            s.depth_shield, s.obstacle_berth, s.label = args.depth_shield, args.obstacle_berth, f"{s.label}+depth-shield"
        if args.geofence is not None:
            s.geofence, s.label = args.geofence, f"{s.label}+geofence"
    labels = [s.label for s in specs]
    for s in specs:
        if labels.count(s.label) > 1:  # keep table rows and file names apart
            s.label = f"{s.label}#{labels[: specs.index(s) + 1].count(s.label)}"
    for s in specs:
        for sc in scenarios:
            env_kwargs_for(s, sc, args.max_steps)
    return scenarios, layouts, specs


def run(args) -> Path:
    scenarios, layouts, specs = check_inputs(args)
    plan = episode_plan(args.episodes, layouts, args.seed)
    out = Path(args.out)
    created = not out.exists()
    recorders, results = [], []
    filmed = filmed_indices(plan, layouts, args.video_episodes) if args.video else set()
    try:
        from tqdm import tqdm

        bar = tqdm(total=len(specs) * len(scenarios) * len(plan), desc="episodes", unit="ep",
                   disable=args.no_progress, file=sys.stderr)
        for spec in specs:
            for sc in scenarios:
                bar.set_postfix_str(f"{spec.label} {sc}")
                results.append(evaluate(spec, sc, plan, args.max_steps, progress=bar,
                                        video_hook=_video_hook(out, spec, sc, plan, filmed, recorders)))
        bar.close()
        write_outputs(out, results, _meta(args, scenarios, layouts, plan))
        for rec in recorders:
            rec.commit()
    except BaseException:
        for rec in recorders:
            rec.abort()
        if created:
            _remove_empty_dirs(out)
        raise
    return out


def _video_hook(out, spec, scenario, plan, filmed, recorders):
    def hook(i):
        if i not in filmed:
            return None

        def factory(env):
            from swarm_mj.viz.video import EpisodeRecorder

            path = out / "videos" / f"{slug(spec.label)}_{scenario}_{slug(plan[i].label)}.mp4"
            rec = EpisodeRecorder(path, env, fps=int(round(1.0 / env.unwrapped.config.dt)))
            recorders.append(rec)
            return rec

        return factory

    return hook


def _meta(args, scenarios, layouts, plan) -> dict:
    return {"scenarios": scenarios, "layouts": layouts, "episodes": len(plan), "seed": args.seed,
            "max_steps": args.max_steps or EnvConfig().max_steps,
            "num_drones": args.num_drones, "num_obstacles": args.num_obstacles, "geofence": args.geofence,
            "depth_shield": args.depth_shield, "obstacle_berth": args.obstacle_berth, "route_map": args.route_map,
            "route_clearance": args.route_clearance,
            "action_repeat": args.action_repeat, "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.system()}",
            "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def write_outputs(out: Path, results, meta: dict) -> None:
    from swarm_mj.viz.plots import (plot_distance, plot_energy, plot_learning_curve, plot_safety,
                                    plot_snapshots, plot_trajectories, read_metrics_csv)

    report = build_report(results, meta)
    for r in results:
        r_entry = next(e for e in report["results"] if e["policy"] == r.spec.label and e["scenario"] == r.scenario)
        r_entry["wall_seconds"] = round(r.wall_seconds, 2)
    plots = out / "plots"
    for r in results:
        cfg = EnvConfig(**r.env_kwargs)
        geo = {k: getattr(cfg, k) for k in ("region_low", "region_high", "obstacle_radius", "drone_radius", "d_goal")}
        name, title = f"{slug(r.spec.label)}_{r.scenario}", f"{r.spec.label}, {r.scenario}"
        plot_trajectories(r.records, plots / f"trajectories_{name}.png", geo, f"Trajectories: {title}")
        plot_distance(r.records, plots / f"distance_{name}.png", cfg.d_goal, cfg.dt, f"Distance to target: {title}")
        if r.scenario != "static":
            plot_snapshots(r.records[0], plots / f"snapshots_{name}.png", geo, f"Swarm snapshots: {title}")
    for sc in meta["scenarios"]:
        entries = [e for e in report["results"] if e["scenario"] == sc]
        plot_safety(entries, plots / f"safety_{sc}.png", f"Safety, {sc} (mean ± std over episodes)")
    plot_energy(report["results"], plots / "energy.png", "Energy consumption (mean ± std over episodes)")
    curves = {}
    for r in results:
        csv_path = r.spec.run_dir / "metrics.csv" if r.spec.run_dir else None
        if csv_path and csv_path.is_file() and r.spec.label not in curves:
            cols = read_metrics_csv(csv_path)
            if "env_step" in cols and "team_return" in cols:
                curves[r.spec.label] = cols
    if curves:
        plot_learning_curve(curves, plots / "learning_curve.png", "Learning curve")
    write_json(out / "report.json", report)
    write_text(out / "report.md", markdown_report(report))


def _remove_empty_dirs(out: Path) -> None:
    for d in sorted([p for p in out.rglob("*") if p.is_dir()] + [out], key=lambda p: len(p.parts), reverse=True):
        try:
            d.rmdir()
        except OSError:
            pass


def main(argv=None) -> int:
    try:
        out = run(build_parser().parse_args(argv))
    except EvalError as exc:
        print(f"evaluate.py: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("evaluate.py: interrupted; no outputs written", file=sys.stderr)
        return 130
    except Exception as exc:  # anything unexpected: still one line, distinct exit code
        print(f"evaluate.py: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {out / 'report.md'}")
    return 0
