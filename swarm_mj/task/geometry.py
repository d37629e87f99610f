"""Distances and angles between drones, obstacles and the target (pure functions, metres and degrees).

Every function takes drones as (..., N, 2) and the target as (..., 2): one world or a batch of them.
`drone_geometry` computes what every env step needs of them in one compiled call: on a swarm's few
drones numpy's ~40 calls for the same terms cost their dispatch, not their arithmetic."""

from __future__ import annotations

import math

import numpy as np

from swarm_mj.jit import kernel

# Below this speed the direction of travel is undefined; such a drone counts as not heading to the target.
MIN_HEADING_SPEED = 0.05
GEOMETRY_TERMS = ("distance_to_target", "heading_deg", "obstacle_clearance", "neighbor_distance", "speed")


def norm(v: np.ndarray) -> np.ndarray:
    """Length over the last axis: np.linalg.norm's own arithmetic for real input, without its checks,
    which cost more than the sum itself on a swarm's few points (the step computes a dozen)."""
    return np.sqrt((v * v).sum(axis=-1))


def drone_geometry(drone_xy: np.ndarray, velocity_xy: np.ndarray, target_xy: np.ndarray, obstacle_xy: np.ndarray,
                   obstacle_radius: float) -> dict[str, np.ndarray]:
    """Each drone's GEOMETRY_TERMS, (..., N) each:
    - distance_to_target, centre to centre;
    - heading_deg, the angle between its velocity and its direction to the target, in [0, 180]; a drone
      slower than MIN_HEADING_SPEED gets 180: hovering away from the target is not heading to it;
    - obstacle_clearance, centre to the nearest cylinder surface (negative inside one; inf with no obstacles);
    - neighbor_distance, centre to centre to the nearest other drone (inf for a lone drone);
    - speed."""
    lead, n, m = drone_xy.shape[:-2], drone_xy.shape[-2], obstacle_xy.shape[-2]
    rows = math.prod(lead)
    out = np.empty((len(GEOMETRY_TERMS), rows, n))
    _drone_geometry(as_rows(drone_xy, lead, n, rows), as_rows(velocity_xy, lead, n, rows),
                    as_rows(target_xy[..., None, :], lead, 1, rows), as_rows(obstacle_xy, lead, m, rows),
                    float(obstacle_radius), out)
    return {name: value.reshape(*lead, n) for name, value in zip(GEOMETRY_TERMS, out)}


def as_rows(points: np.ndarray, lead: tuple, k: int, rows: int) -> np.ndarray:
    """(rows, k, 2) contiguous float64 of (..., k, 2) points broadcast to the drones' leading axes `lead`
    (rows = their product): the layout the compiled kernels read."""
    if points.shape[:-2] != lead:
        points = np.broadcast_to(points, (*lead, k, 2))
    return np.ascontiguousarray(points, dtype=float).reshape(rows, k, 2)


@kernel
def _drone_geometry(xy, vel, target, obstacles, radius, out):
    """drone_geometry's terms, in numpy's order of operations (lengths as sqrt(dx^2 + dy^2))."""
    rows, n = xy.shape[0], xy.shape[1]
    for r in range(rows):
        for i in range(n):
            x, y, vx, vy = xy[r, i, 0], xy[r, i, 1], vel[r, i, 0], vel[r, i, 1]
            tx, ty = target[r, 0, 0] - x, target[r, 0, 1] - y
            dist = math.sqrt(tx * tx + ty * ty)
            speed = math.sqrt(vx * vx + vy * vy)
            cos = (vx * tx + vy * ty) / max(speed * dist, 1e-12)
            heading = math.acos(min(max(cos, -1.0), 1.0)) * (180.0 / math.pi)
            clearance = np.inf
            for j in range(obstacles.shape[1]):
                dx, dy = x - obstacles[r, j, 0], y - obstacles[r, j, 1]
                clearance = min(clearance, math.sqrt(dx * dx + dy * dy))
            nearest = np.inf
            for j in range(n):
                if j != i:
                    dx, dy = x - xy[r, j, 0], y - xy[r, j, 1]
                    nearest = min(nearest, math.sqrt(dx * dx + dy * dy))
            out[0, r, i], out[1, r, i] = dist, 180.0 if speed < MIN_HEADING_SPEED else heading
            out[2, r, i], out[3, r, i], out[4, r, i] = clearance - radius, nearest, speed


def outside_region(drone_xy: np.ndarray, low: float, high: float) -> np.ndarray:
    return np.any((drone_xy < low) | (drone_xy > high), axis=-1)
