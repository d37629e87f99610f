"""A braking geofence between a policy and the motors, as a flight controller's fence (PX4's, ArduPilot's) keeps
a drone inside its mission area whatever its planner asks for.

On each axis, a drone that could no longer stop inside the region from its speed toward the nearer edge, at
a_max and with `margin` metres to spare, gets full braking away from that edge on that axis (action -1 or +1);
its other axis keeps the policy's action. The rule reads only the drone's own velocity and position, the first
four entries of its `state` and of its `proprio` (swarm_mj.task.observations): what a camera-only actor already
reads. Off unless asked for: `evaluate.py POLICY --geofence M`, `python -m swarm_mj.export POLICY OUT --geofence M`.

Why: against the fleeing target most misses of the camera-only policy are a drone crossing the region edge
(BENCHMARKS.md, "A braking geofence"). The same function serves numpy (evaluation) and torch (the ONNX graph).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_mj.config import EnvConfig


@dataclass(frozen=True)
class Fence:
    half: float  # m from the region centre to its edge, on each axis
    v_max: float  # the observation's velocity scale
    a_max: float  # the braking an action of -1 or +1 gives
    margin: float  # m left between the stopping point and the edge

    @classmethod
    def for_env(cls, cfg: EnvConfig, margin: float) -> Fence:
        return cls(cfg.region_half, cfg.v_max, cfg.a_max, check_margin(margin))


def check_margin(margin, guard: str = "geofence") -> float:
    """`margin` as float, or one ValueError naming the guard (the geofence, the depth shield) and the value."""
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not math.isfinite(margin) or margin <= 0:
        raise ValueError(f"{guard} margin={margin!r} is not allowed; it must be a positive number of metres")
    return float(margin)


def own_key(keys) -> str:
    """The observation entry (of `keys`, or a dict's) that starts with the drone's own velocity and position."""
    return "proprio" if "proprio" in keys else "state"


def fenced(fence: Fence, action, own, xp=np):
    """`action` (..., 2) with braking where the drone's own entries `own` (..., >= 4: velocity / v_max, then
    position from the centre / half) leave it no room to stop; numpy arrays with xp=np, tensors with xp=torch."""
    velocity, position = own[..., 0:2] * fence.v_max, own[..., 2:4] * fence.half
    reach = 0.5 / fence.a_max
    outward = (velocity + abs(velocity)) * 0.5  # the speed toward the + edge, else 0
    inward = outward - velocity  # toward the - edge
    high = fence.half - position < reach * outward * outward + fence.margin
    low = fence.half + position < reach * inward * inward + fence.margin
    return xp.where(high, -1.0, xp.where(low, 1.0, action))


class Geofenced:
    """A controller (act(obs, eval_mode) -> (N, 2)) with the fence between it and the env."""

    def __init__(self, controller, fence: Fence) -> None:
        self.controller, self.fence = controller, fence

    def reset(self) -> None:
        if hasattr(self.controller, "reset"):
            self.controller.reset()

    def act(self, obs: dict, eval_mode: bool = True) -> np.ndarray:
        action = np.asarray(self.controller.act(obs, eval_mode=eval_mode), dtype=np.float32)
        return fenced(self.fence, action, np.asarray(obs[own_key(obs)], dtype=np.float32)).astype(np.float32)
