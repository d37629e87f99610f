"""How the target moves: standing still, a known trajectory, or fleeing the swarm.

Known trajectories (dynamic scenario, paper Fig. 8) are offsets from the target's start, expressed in
the approach frame (x along the swarm-to-target axis) so that a layout can keep obstacles off the path.
All of them move at `cfg.target_speed`, slower than the drones' v_max.
"""

from __future__ import annotations

import numpy as np

from swarm_mj.config import EnvConfig

LINE_HALF_LENGTH = 4.0  # m: the line trajectory sweeps back and forth across the approach axis
CIRCLE_RADIUS = 3.0
FIGURE8_AMPLITUDE = 4.0
FLEE_RADIUS = 6.0  # m: the evasive target reacts to drones closer than this
EDGE_MARGIN = 2.0  # m kept between the evasive target and the region edge / obstacle surfaces


def trajectory_offset(kind: str, t: np.ndarray, speed: float) -> np.ndarray:
    """(K, 2) offsets from the start at times t (s), in the approach frame."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if kind == "line":
        # Triangle wave across the axis: starts at 0, out to +L, back through 0 to -L, ...
        period = 4.0 * LINE_HALF_LENGTH / speed
        phase = (t / period) % 1.0
        y = LINE_HALF_LENGTH * np.where(phase < 0.25, 4 * phase, np.where(phase < 0.75, 2 - 4 * phase, 4 * phase - 4))
        return np.stack([np.zeros_like(y), y], axis=1)
    if kind == "circle":
        # The circle passes through the start point; its centre lies beyond, away from the swarm.
        w = speed / CIRCLE_RADIUS
        return CIRCLE_RADIUS * np.stack([1.0 - np.cos(w * t), np.sin(w * t)], axis=1)
    if kind == "figure8":
        # Lemniscate of Gerono through the start; peak speed ~ speed (A*w*sqrt(2) with w below).
        w = speed / (FIGURE8_AMPLITUDE * np.sqrt(2.0))
        return FIGURE8_AMPLITUDE * np.stack([np.sin(w * t) * np.cos(w * t), np.sin(w * t)], axis=1)
    raise ValueError(f"trajectory={kind!r} is not allowed; choose one of ['line', 'circle', 'figure8']")


def trajectory_path(kind: str, cfg: EnvConfig) -> np.ndarray:
    """The whole episode's offsets, for keeping obstacles off the path at layout time."""
    t = np.arange(0, cfg.max_steps + 1, 5) * cfg.dt
    return trajectory_offset(kind, t, cfg.target_speed)


class KnownTrajectory:
    """A target on a known trajectory: position and velocity at each step."""

    def __init__(self, kind: str, start_xy: np.ndarray, axis_angle: float, cfg: EnvConfig):
        c, s = np.cos(axis_angle), np.sin(axis_angle)
        self._rot = np.array([[c, s], [-s, c]])
        self._start = np.asarray(start_xy, dtype=np.float64)
        self._kind, self._cfg = kind, cfg
        self.axis_angle = float(axis_angle)

    def args(self) -> tuple[str, np.ndarray, float]:
        """(kind, start_xy, axis_angle): what builds this trajectory again, with the same cfg."""
        return self._kind, self._start.copy(), self.axis_angle

    def state(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        t = step * self._cfg.dt
        h = 1e-3
        p0, p1 = trajectory_offset(self._kind, np.array([t - h, t + h]), self._cfg.target_speed) @ self._rot
        pos = trajectory_offset(self._kind, np.array([t]), self._cfg.target_speed)[0] @ self._rot
        return self._start + pos, (p1 - p0) / (2 * h)


def evasive_velocity(target_xy, drone_xy, active, obstacle_xy, cfg: EnvConfig) -> np.ndarray:
    """Flee velocity: away from nearby drones (weighted 1/d^2), pushed off the region edge and obstacles.

    Surrounded on all sides the pushes cancel and the target slows down: that is a round-up.
    """
    push = np.zeros(2)
    away = target_xy[None, :] - drone_xy[active]
    dist = np.linalg.norm(away, axis=1)
    near = dist < FLEE_RADIUS
    if near.any():
        push += (away[near] / np.maximum(dist[near], 1e-6)[:, None] ** 3).sum(axis=0)
    for axis in range(2):
        to_low = target_xy[axis] - cfg.region_low
        to_high = cfg.region_high - target_xy[axis]
        push[axis] += max(0.0, EDGE_MARGIN - to_low) - max(0.0, EDGE_MARGIN - to_high)
    if len(obstacle_xy):
        off = target_xy[None, :] - obstacle_xy
        d = np.linalg.norm(off, axis=1)
        close = d - cfg.obstacle_radius < EDGE_MARGIN
        push += (off[close] / np.maximum(d[close], 1e-6)[:, None]).sum(axis=0)
    norm = np.linalg.norm(push)
    if norm < 1e-9:
        return np.zeros(2)
    # Full speed when a drone is close or a wall is hit; proportionally slower for weak pushes.
    return push / norm * cfg.evasive_speed * min(1.0, norm * 4.0)
