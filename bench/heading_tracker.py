"""How far the depth shield's heading tracker (swarm_mj.depth_shield.HeadingTracker) strays from the drones' true
yaw, and whether the yaw loop's torque limit, which the tracker leaves out, is why (BENCHMARKS.md, "Guides round
the camera policy", the shield's heading).

It flies one episode and tracks every drone's heading twice from the same proprio entries: as the shield does (the
yaw loop as a linear PD), and with the loop's yaw acceleration capped at the yaw actuator's torque limit over the
airframe's yaw inertia (assets/quadrotor.xml), as MuJoCo flies it. By default the episode is the one where the
tracker strayed most: `results/pixels_targets.pt` routed round its depth map (bench/camera_guides.py --guide goal)
behind the 0.3 m shield, seed 907795, its drones hovering in a jam near the ring for 200 steps.

    MUJOCO_GL=egl python bench/heading_tracker.py
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from camera_guides import RouteGuided  # noqa: E402
from common import machine  # noqa: E402

from swarm_mj.depth_shield import DepthShield, DepthShielded, HeadingTracker  # noqa: E402


class TorqueLimitedTracker(HeadingTracker):
    """The shield's tracker with the yaw loop's acceleration capped at `limit` rad/s² (torque limit / inertia)."""

    def __init__(self, v_max: float, dt: float, substep: float, limit: float) -> None:
        super().__init__(v_max, dt, substep)
        self.limit = float(limit)

    def yaw_accel(self, error: np.ndarray) -> np.ndarray:
        return np.clip(super().yaw_accel(error), -self.limit, self.limit)


def yaw_accel_limit(env) -> float:
    """rad/s²: the yaw actuator's torque limit over the airframe's yaw inertia."""
    u = env.unwrapped
    return float(u.sim.batch.dynamics.ctrl.yaw_hi / u.sim.batch.worlds.index.inertia[0, 2])


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="results/pixels_targets.pt")
    p.add_argument("--seed", type=int, default=907795)
    p.add_argument("--unguided", action="store_true", help="fly the policy behind the shield alone, no route")
    args = p.parse_args(argv)
    from swarm_mj.evaluate import EpisodeSpec, env_kwargs_for, make_env, resolve_policy, run_episode

    spec = resolve_policy(args.policy)
    env = make_env(env_kwargs_for(spec, "static", None))
    u = env.unwrapped
    cfg, substep = u.config, u.model.opt.timestep
    policy = spec.policy if args.unguided else RouteGuided(spec.policy, cfg, substep, 2.4)
    controller = DepthShielded(policy, DepthShield.for_env(cfg, 0.3, substep))
    trackers = {"linear (the shield's)": HeadingTracker(cfg.v_max, cfg.dt, substep, cfg.dynamics),
                "torque-limited": TorqueLimitedTracker(cfg.v_max, cfg.dt, substep, yaw_accel_limit(env))}
    errors = {name: [] for name in trackers}

    def on_step(obs, info, step):
        yaw = np.asarray(u.sim.yaw, float)
        for name, tracker in trackers.items():
            heading = tracker.update(np.asarray(obs["proprio"]))[1]
            errors[name].append(np.degrees(np.abs(np.angle(np.exp(1j * (heading - yaw))))))

    try:
        run_episode(env, controller, EpisodeSpec(args.seed, None), on_step)
    finally:
        env.close()
    out = {"bench": "bench/heading_tracker.py", "machine": machine(), **vars(args),
           "yaw_accel_limit": yaw_accel_limit(env), "error_deg": {
               name: {"mean": float(np.mean(e)), "p99": float(np.percentile(e, 99)), "max": float(np.max(e))}
               for name, e in errors.items()}}
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
