"""Per-drone egocentric observations, normalised (DESIGN.md section 1).

`state` (18): own velocity (2), own position relative to the region centre (2), target relative
position (2), target velocity (2), nearest 2 obstacles' relative positions (4), nearest 3 other drones'
relative positions (6). `proprio` (8) is its first 8 entries: what GPS and the mission order give.

Scales: velocities by v_max; the own position by the region half-width (15 m by default); every
relative offset (target, obstacles, neighbours) by LOCAL_SCALE (5 m): the capture ring (2 m) and the
penalty bands (2.2 m) need metre resolution near the drone. With the target offset on the 15 m scale
the 2 m ring was 0.13 wide in input units and a one-drone, obstacle-free SAC run reached 25% success
in 100k steps; on the 5 m scale, 80% (BENCHMARKS.md, "Learning diagnostics"). Everything is clipped to [-OBS_LIMIT, OBS_LIMIT]. A missing obstacle or neighbour (fewer than 2
or 3 exist) reads as an object at the far corner (OBS_LIMIT, OBS_LIMIT): out of reach, never "here".
"""

from __future__ import annotations

import numpy as np

from swarm_mj.config import EnvConfig

STATE_DIM = 18
PROPRIO_DIM = 8
NEAREST_OBSTACLES = 2
NEAREST_DRONES = 3
LOCAL_SCALE = 5.0
OBS_LIMIT = 5.0


def _nearest_offsets(origin_xy: np.ndarray, others_xy: np.ndarray, k: int, exclude_self: bool) -> np.ndarray:
    """(N, k, 2) offsets from each origin to its k nearest points, nearest first, padded with far values."""
    n = len(origin_xy)
    out = np.full((n, k, 2), OBS_LIMIT * LOCAL_SCALE)
    if len(others_xy) == 0:
        return out
    offsets = others_xy[None, :, :] - origin_xy[:, None, :]
    dist = np.linalg.norm(offsets, axis=2)
    if exclude_self:
        np.fill_diagonal(dist, np.inf)
    available = len(others_xy) - (1 if exclude_self else 0)
    take = min(k, available)
    if take <= 0:
        return out
    order = np.argsort(dist, axis=1)[:, :take]
    out[:, :take] = np.take_along_axis(offsets, order[:, :, None], axis=1)
    return out


def state_observation(
    cfg: EnvConfig,
    drone_xy: np.ndarray,
    drone_vel_xy: np.ndarray,
    target_xy: np.ndarray,
    target_vel_xy: np.ndarray,
    obstacle_xy: np.ndarray,
) -> np.ndarray:
    """(N, 18) float32 state observation for every drone."""
    n = len(drone_xy)
    half = cfg.region_half
    parts = [
        drone_vel_xy / cfg.v_max,
        (drone_xy - cfg.region_center) / half,
        (target_xy[None, :] - drone_xy) / LOCAL_SCALE,
        np.broadcast_to(target_vel_xy / cfg.v_max, (n, 2)),
        _nearest_offsets(drone_xy, obstacle_xy, NEAREST_OBSTACLES, False).reshape(n, -1) / LOCAL_SCALE,
        _nearest_offsets(drone_xy, drone_xy, NEAREST_DRONES, True).reshape(n, -1) / LOCAL_SCALE,
    ]
    obs = np.concatenate(parts, axis=1)
    return np.clip(obs, -OBS_LIMIT, OBS_LIMIT).astype(np.float32)


def proprio_from_state(state: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(state[:, :PROPRIO_DIM])
