"""Evaluate policies on the round-up task: episodes -> records -> metrics -> report (+ plots, videos).

Everything a run needs is checked first (policy names, checkpoint files, layouts, env keywords), so a bad
input fails before any output exists; outputs are then written each to a temp file and moved into place.
Report writing lives in `swarm_mj.report`, the CLI in `swarm_mj.eval_cli`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarm_mj import metrics
from swarm_mj.config import DYNAMICS, LAYOUTS, OBSERVATIONS, SCENARIOS, EnvConfig
from swarm_mj.baselines.apf import APFController, APFGains, RandomController
from swarm_mj.baselines.planner import MappedPlanner, Planner, PlannerGains, camera_env
from swarm_mj.depth_shield import DepthShield, DepthShielded
from swarm_mj.geofence import Fence, Geofenced

PLANNERS = {"planner": Planner, "planner-depth": MappedPlanner}
BUILTINS = {"apf": APFController, "random": RandomController, **PLANNERS}
# Builtins whose gains "NAME:FIELD=VALUE,..." changes, and the gains dataclass each reads.
BUILTIN_GAINS = {"apf": APFGains, **dict.fromkeys(PLANNERS, PlannerGains)}
# The planners as they were measured (BENCHMARKS.md): replanned every 4 steps, 12 rotations of the ring searched.
PLANNER_OPTIONS = {"replan_every": 4, "rotations": 12}


class EvalError(Exception):
    """A user-facing problem with the inputs: reported as one line, exit code 2."""


@dataclass
class PolicySpec:
    """One policy to evaluate and the env keywords it must run under."""

    label: str
    source: str  # builtin name or checkpoint path
    algo: str
    env_kwargs: dict
    policy: object = None  # loaded Policy for checkpoints; None for builtins (built per env)
    run_dir: Path | None = None  # where metrics.csv (learning curve) may live
    gains: object = None  # a builtin's gains (APFGains, PlannerGains): "NAME:field=value,..." changes its defaults
    geofence: float | None = None  # m: the braking geofence's margin (swarm_mj.geofence), None: no fence
    depth_shield: float | None = None  # m: the depth cameras' braking shield's margin (swarm_mj.depth_shield)
    obstacle_berth: float | None = None  # m: the shield's margin before an obstacle; None: depth_shield's


@dataclass
class EpisodeSpec:
    seed: int
    layout: str | None  # None: random layout drawn from the seed
    label: str = ""

    def options(self):
        return {"layout": self.layout} if self.layout else None


@dataclass
class PolicyResult:
    spec: PolicySpec
    scenario: str
    env_kwargs: dict
    records: list = field(default_factory=list)
    per_episode: list = field(default_factory=list)
    wall_seconds: float = 0.0


# -- resolving inputs ----------------------------------------------------------------------------------
def parse_layouts(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in LAYOUTS]
    if not names or bad:
        raise EvalError(f"--layouts {text!r} is not valid; use a comma list of {','.join(LAYOUTS)}")
    return names


def parse_scenarios(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in SCENARIOS]
    if not names or bad:
        raise EvalError(f"--scenario {text!r} is not valid; use one or a comma list of {','.join(SCENARIOS)}")
    return names


def _checkpoint_module():
    try:
        from swarm_mj.training import checkpoint
    except ImportError as exc:  # the learning half is optional for builtin-only evaluation
        raise EvalError(f"cannot load checkpoints: {exc}") from None
    return checkpoint


def _run_dir(path: Path) -> Path:
    """The train.py run directory a checkpoint belongs to: the one holding metrics.csv, if any."""
    start = path if path.is_dir() else path.parent
    for cand in (start, start.parent):
        if (cand / "metrics.csv").is_file():
            return cand
    return start


def resolve_policy(name: str, observation: str | None = None, dynamics: str | None = None) -> PolicySpec:
    """Turn a CLI POLICY argument into a PolicySpec, applying and checking --obs / --dynamics overrides."""
    if observation is not None and observation not in OBSERVATIONS:
        raise EvalError(f"--obs {observation!r} is not valid; choose one of {list(OBSERVATIONS)}")
    if dynamics is not None and dynamics not in DYNAMICS:
        raise EvalError(f"--dynamics {dynamics!r} is not valid; choose one of {list(DYNAMICS)}")
    overrides = {k: v for k, v in (("observation", observation), ("dynamics", dynamics)) if v is not None}
    if name in BUILTINS or name.partition(":")[0] in BUILTIN_GAINS:
        # Builtins read the privileged state, so any observation mode and dynamics are fine, but for the planner
        # round the depth cameras' map, which flies the `pixels` preset's camera ring.
        source = name.partition(":")[0]
        gains = parse_gains(name, BUILTIN_GAINS[source]) if source in BUILTIN_GAINS else None
        env = {}
        if source == "planner-depth":
            if overrides.get("observation", "pixels") != "pixels":
                raise EvalError(f"{name}: it maps the obstacles from the depth cameras; --obs "
                                f"{overrides['observation']!r} has none (choose pixels)")
            env = camera_env("static")
        return PolicySpec(name, source, source, {**env, **overrides}, gains=gains)
    path = Path(name)
    if not path.exists():
        raise EvalError(f"policy {name!r} is neither a builtin ({', '.join(BUILTINS)}) nor an existing file or run directory")
    ck = _checkpoint_module()
    try:
        ckpt = Path(ck.resolve_checkpoint(path))
        policy = ck.load_policy(ckpt, device="cpu")
    except ck.CheckpointError as exc:
        raise EvalError(f"{name}: {exc}") from None
    except Exception as exc:  # a corrupt file can fail inside torch/pickle with any error type
        first_line = str(exc).splitlines()[0] if str(exc) else ""
        raise EvalError(f"{name}: not a readable checkpoint ({type(exc).__name__}: {first_line})") from None
    trained = dict(getattr(policy, "env_kwargs", {}) or {})
    trained_obs = getattr(policy, "observation", None) or trained.get("observation", "state")
    if observation is not None and observation != trained_obs:
        raise EvalError(f"{name}: trained with --obs {trained_obs}; its network cannot read {observation!r} observations")
    kwargs = {**trained, "observation": trained_obs, **overrides}
    kwargs.setdefault("dynamics", getattr(policy, "dynamics", None) or "quadrotor")
    algo = str(getattr(policy, "algo", "policy"))
    run_dir = _run_dir(path)
    label = f"{algo}:{run_dir.name if path.is_dir() or ckpt.parent.name == 'checkpoints' else ckpt.stem}"
    return PolicySpec(label, str(ckpt), algo, kwargs, policy=policy, run_dir=run_dir)


def parse_gains(name: str, gains_type=APFGains):
    """APFGains (or another controller's gains dataclass) from "apf:ring_radius=1.85,v_cap=1.95": the defaults
    with the named fields changed ("apf" alone: the defaults)."""
    allowed = [f.name for f in dataclasses.fields(gains_type)]
    head = name.partition(":")[0]
    changes = {}
    for item in filter(None, name.partition(":")[2].split(",")):
        key, _, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = float("nan")
        if key.strip() not in allowed or not math.isfinite(number) or number <= 0:
            raise EvalError(f"policy {name!r}: {item!r} is not allowed; write {head}:FIELD=POSITIVE_NUMBER,... with "
                            f"FIELD one of {allowed}")
        changes[key.strip()] = number
    return dataclasses.replace(gains_type(), **changes)


def env_kwargs_for(spec: PolicySpec, scenario: str, max_steps: int | None) -> dict:
    """Keywords for gymnasium.make: the policy's trained config with the evaluation choices on top."""
    kw = {k: v for k, v in spec.env_kwargs.items() if k != "render_mode"}
    kw["scenario"] = scenario
    kw.pop("scenario_mix", None)  # a policy trained on a mix is judged on each scenario alone
    kw.pop("swarm_size_mix", None)  # ... and with all its num_drones flying (evaluate.py --num-drones sets them)
    kw.pop("obstacle_count_mix", None)  # ... and all its num_obstacles standing (--num-obstacles)
    # Every method is judged over the same episode limit (the env default, 600), not its training one.
    kw["max_steps"] = max_steps if max_steps is not None else EnvConfig().max_steps
    # ... and from the same start distribution, whatever a policy's training started it from.
    kw["approach_range"] = list(EnvConfig().approach_range)
    try:
        EnvConfig(**kw)  # validates every keyword up front, before any episode or output
    except (TypeError, ValueError) as exc:
        raise EvalError(f"{spec.label}: invalid env settings: {exc}") from None
    return kw


def episode_plan(episodes: int | None, layouts: list[str] | None, seed: int) -> list[EpisodeSpec]:
    """Random layouts from seed, seed+1, ...; or the fixed layouts cycled (one each by default)."""
    if layouts:
        count = len(layouts) if episodes is None else episodes
        return [EpisodeSpec(seed + i, layouts[i % len(layouts)], f"{layouts[i % len(layouts)]}-{i}") for i in range(count)]
    count = 20 if episodes is None else episodes
    return [EpisodeSpec(seed + i, None, f"seed{seed + i}") for i in range(count)]


# -- running -----------------------------------------------------------------------------------------
def make_env(kwargs: dict):
    import gymnasium as gym

    import swarm_mj  # noqa: F401  (registers swarm_mj/RoundUp-v0)
    import swarm_mj.envs  # noqa: F401

    return gym.make("swarm_mj/RoundUp-v0", **kwargs)


def make_controller(spec: PolicySpec, env, seed: int):
    """The policy as it flies: behind the depth shield, then the geofence, where those are asked for."""
    controller = _bare_controller(spec, env, seed)
    cfg = env.unwrapped.config
    if spec.depth_shield is not None:
        controller = DepthShielded(controller, DepthShield.for_env(cfg, spec.depth_shield, env.unwrapped.model.opt.timestep,
                                                                    spec.obstacle_berth))
    if spec.geofence is not None:
        controller = Geofenced(controller, Fence.for_env(cfg, spec.geofence))
    return controller


def _bare_controller(spec: PolicySpec, env, seed: int):
    if spec.policy is not None:
        return spec.policy
    if spec.source == "random":
        return RandomController(env.unwrapped, seed=seed)
    if spec.source in PLANNERS:
        return PLANNERS[spec.source](env.unwrapped, spec.gains, **PLANNER_OPTIONS)
    return APFController(env.unwrapped, spec.gains)


RECORD_KEYS = ("positions", "velocities", "crashed", "crash_kind", "distance_to_target",
               "obstacle_clearance", "neighbor_distance", "specific_thrust", "agent_rewards")


def kinematics(cfg: EnvConfig) -> dict:
    """What the kinematic ring bound needs (swarm_mj.metrics); defined for a static target only."""
    return {"v_max": cfg.v_max, "a_max": cfg.a_max, "dt": cfg.dt, "hold_steps": cfg.hold_steps,
            "static": cfg.scenario == "static"}


def run_episode(env, controller, episode: EpisodeSpec, on_step=None) -> dict:
    """Play one episode; return its record (per-step arrays plus the start state and the layout).

    `on_step(obs, info, step)` is called after reset (step 0) and after each step: the video hook.
    """
    obs, info = env.reset(seed=episode.seed, options=episode.options())
    start_positions = np.asarray(info["positions"], float).copy()
    start_target = np.asarray(info["target_position"], float).copy()
    if hasattr(controller, "reset"):
        controller.reset()
    if on_step:
        on_step(obs, info, 0)
    rows = {k: [] for k in RECORD_KEYS}
    target, rounded, rewards = [], [], []
    done, step = False, 0
    while not done:
        action = np.asarray(controller.act(obs, eval_mode=True), dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        step += 1
        for k in RECORD_KEYS:
            rows[k].append(np.asarray(info[k]))
        target.append(np.asarray(info["target_position"], float))
        rounded.append(bool(info["rounded_up"]))
        rewards.append(float(reward))
        if on_step:
            on_step(obs, info, step)
        done = terminated or truncated
    unwrapped = env.unwrapped
    record = {k: np.stack(v) for k, v in rows.items()}
    record.update(
        target=np.stack(target), rounded_up=np.array(rounded), team_reward=np.array(rewards),
        start_positions=start_positions, start_target=start_target,
        obstacle_xy=np.asarray(unwrapped.obstacle_xy, float).reshape(-1, 2).copy(),
        kinematics=kinematics(unwrapped.config),
        seed=episode.seed, layout=episode.layout, label=episode.label,
    )
    return record


def evaluate(spec: PolicySpec, scenario: str, plan: list[EpisodeSpec], max_steps: int | None = None,
             progress=None, video_hook=None) -> PolicyResult:
    """Run every episode of the plan for one policy and scenario.

    video_hook(i) returns None (episode i is not filmed) or a factory env -> recorder: an on_step
    callback with finish(); the caller keeps track of recorders to commit or abort them.
    """
    kwargs = env_kwargs_for(spec, scenario, max_steps)
    result = PolicyResult(spec, scenario, kwargs)
    env = make_env(kwargs)
    video_env = None  # filmed episodes run in a pixel-mode twin so the drone camera can be shown
    try:
        for i, episode in enumerate(plan):
            on_step = video_hook(i) if video_hook else None
            if on_step is not None and video_env is None:
                video_env = make_env({**kwargs, "observation": "pixels", "render_mode": "rgb_array"})
            run_env = video_env if on_step is not None else env
            controller = make_controller(spec, run_env, episode.seed)
            if on_step is not None:
                on_step = on_step(run_env)
            t0 = time.perf_counter()
            record = run_episode(run_env, controller, episode, on_step)
            result.wall_seconds += time.perf_counter() - t0
            if on_step is not None:
                on_step.finish()
            result.records.append(record)
            m = metrics.episode_metrics(record)
            result.per_episode.append({"seed": episode.seed, "layout": episode.layout, **m})
            if progress is not None:
                progress.update(1)
    finally:
        env.close()
        if video_env is not None:
            video_env.close()
    return result
