"""Per-drone observations in world axes, normalised (docs/task.md, "Observations").

`state` (18): own velocity (2), own position relative to the region centre (2), target relative
position (2), target velocity (2), nearest 2 obstacles' relative positions (4), nearest 3 other drones'
relative positions (6). `proprio` (8) is its first 8 entries: what GPS and the mission order give.
With `EnvConfig.neighbour_velocities` (not in the paper) 6 more entries follow: the same 3 neighbours'
velocities relative to the drone's own, by v_max, so that whether a neighbour closes in or draws away is
in the state rather than left to be guessed from one frame (24 in all). With `EnvConfig.proprio_neighbours`
(not in the paper) the pixel actor's `proprio` also carries the neighbour entries of `state` (positions,
and velocities when those are on), as if the drones shared their GPS fixes by radio: the cameras then
have to find only the obstacles. With `EnvConfig.visible_neighbours` (not in the paper) the neighbour
entries list only drones the depth camera could see (`hidden_neighbours`), the others read as missing.
With `EnvConfig.mission_slots` (not in the paper) `state` and `proprio` end with 2 more: the offset to
the drone's ring slot given by the mission order (task/mission.py), on the 5 m scale of the target's;
with `EnvConfig.mission_route` 2 more after them: the offset to the next corner of its route to that slot.

Scales: velocities by v_max; the own position by the region half-width (15 m by default); every
relative offset (target, obstacles, neighbours) by LOCAL_SCALE (5 m; the neighbours' by
`EnvConfig.neighbour_scale`, 5 m unless set): the capture ring (2 m) and the
penalty bands (2.2 m) need metre resolution near the drone. With the target offset on the 15 m scale
the 2 m ring was 0.13 wide in input units and a one-drone, obstacle-free SAC run reached 25% success
in 100k steps; on the 5 m scale, 80% (BENCHMARKS.md, "Learning diagnostics"). Everything is clipped to
[-OBS_LIMIT, OBS_LIMIT]. A missing obstacle or neighbour (fewer than 2 or 3 exist) reads as an object at
the far corner (OBS_LIMIT, OBS_LIMIT): out of reach, never "here".
"""

from __future__ import annotations

import math

import numpy as np

from swarm_mj.config import EnvConfig
from swarm_mj.jit import kernel
from swarm_mj.task.geometry import as_rows, norm

STATE_DIM = 18
PROPRIO_DIM = 8
NEAREST_OBSTACLES = 2
NEAREST_DRONES = 3
LOCAL_SCALE = 5.0
OBS_LIMIT = 5.0
FAR = 1e3  # m: where a missing obstacle or neighbour is put; clipped to the far corner on any scale
# Where the neighbours' entries begin in `state` (12): after proprio and the nearest obstacles' offsets.
NEIGHBOUR_START = PROPRIO_DIM + 2 * NEAREST_OBSTACLES
NEIGHBOUR_VELOCITY_DIM = 2 * NEAREST_DRONES
MISSION_DIM = 2  # the offset to the mission order's slot, last in `state` and `proprio`
ROUTE_DIM = 2  # the offset to its route's next corner, after the slot's (mission_route)


def mission_dim(cfg: EnvConfig) -> int:
    """The mission order's entries at the end of `state` and `proprio`: the slot's, then the route's corner."""
    return (MISSION_DIM if cfg.mission_slots else 0) + (ROUTE_DIM if cfg.mission_route else 0)


def state_dim(cfg: EnvConfig) -> int:
    return STATE_DIM + (NEIGHBOUR_VELOCITY_DIM if cfg.neighbour_velocities else 0) + mission_dim(cfg)


def proprio_dim(cfg: EnvConfig) -> int:
    if cfg.proprio_neighbours:  # the neighbour entries of `state` and, when on, the mission's after them
        return PROPRIO_DIM + state_dim(cfg) - NEIGHBOUR_START
    return PROPRIO_DIM + mission_dim(cfg)


def _nearest(origin_xy: np.ndarray, others_xy: np.ndarray, k: int, hidden: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """(..., N, k, 2) offsets from each origin to its k nearest points not `hidden` ((..., N, M) bool),
    nearest first (a tie: the lower index first), padded with far values, and (..., N, k) indices of
    those points (-1 for padding)."""
    lead, n, m = origin_xy.shape[:-2], origin_xy.shape[-2], others_xy.shape[-2]
    rows = math.prod(lead)
    if hidden is None:
        hidden = np.zeros((rows, n, m), bool)
    elif hidden.shape[:-2] != lead:
        hidden = np.broadcast_to(hidden, (*lead, n, m))
    out, index = np.full((rows, n, k, 2), FAR), np.full((rows, n, k), -1)
    _select_nearest(as_rows(origin_xy, lead, n, rows), as_rows(others_xy, lead, m, rows),
                    np.ascontiguousarray(hidden).reshape(rows, n, m), out, index)
    return out.reshape(*lead, n, k, 2), index.reshape(*lead, n, k)


@kernel
def _select_nearest(origin, others, hidden, out, index):
    """_nearest's selection, compiled: on a swarm's few points numpy's sort and gathers cost their calls,
    not their work. Per origin, an insertion into the k nearest so far, by the distance sqrt(dx^2 + dy^2)."""
    rows, n, m = hidden.shape
    k = index.shape[-1]
    best = np.empty(k)
    for r in range(rows):
        for i in range(n):
            found = 0
            for j in range(m):
                if hidden[r, i, j]:
                    continue
                dx, dy = others[r, j, 0] - origin[r, i, 0], others[r, j, 1] - origin[r, i, 1]
                d = math.sqrt(dx * dx + dy * dy)
                slot = found
                while slot > 0 and best[slot - 1] > d:  # strictly farther: ties keep the lower index first
                    slot -= 1
                if slot >= k:
                    continue
                for q in range(min(found, k - 1), slot, -1):
                    best[q] = best[q - 1]
                    index[r, i, q] = index[r, i, q - 1]
                    out[r, i, q, 0], out[r, i, q, 1] = out[r, i, q - 1, 0], out[r, i, q - 1, 1]
                best[slot], index[r, i, slot] = d, j
                out[r, i, slot, 0], out[r, i, slot, 1] = dx, dy
                found = min(found + 1, k)


def hidden_neighbours(cfg: EnvConfig, drone_xy: np.ndarray, yaw: np.ndarray | None) -> np.ndarray:
    """(..., N, N) True where drone j is not a neighbour drone i may list: itself always, and with
    `cfg.visible_neighbours` every drone outside i's depth cameras (bearing off every camera's axis by
    more than half its horizontal field of view, or distance at or beyond depth_max)."""
    n = drone_xy.shape[-2]
    hidden = np.broadcast_to(np.eye(n, dtype=bool), (*drone_xy.shape[:-2], n, n))
    if not cfg.visible_neighbours:
        return hidden
    offsets = drone_xy[..., None, :, :] - drone_xy[..., :, None, :]
    bearing = np.arctan2(offsets[..., 1], offsets[..., 0]) - np.asarray(yaw)[..., :, None]
    axes = np.radians(cfg.camera_yaws_deg)
    off_axis = np.abs(np.angle(np.exp(1j * (bearing[..., None] - axes)))).min(axis=-1)  # wrapped to [0, pi]
    return hidden | (off_axis > cfg.camera_half_width) | (norm(offsets) >= cfg.depth_max)


def _neighbour_velocities(drone_vel_xy: np.ndarray, index: np.ndarray) -> np.ndarray:
    """(..., N, k, 2) velocities of the listed neighbours minus each drone's own; 0 for padding."""
    listed = np.take_along_axis(drone_vel_xy[..., None, :, :], np.maximum(index, 0)[..., None], axis=-2)
    relative = listed - drone_vel_xy[..., :, None, :]
    return np.where(index[..., None] >= 0, relative, 0.0)


def state_observation(
    cfg: EnvConfig,
    drone_xy: np.ndarray,
    drone_vel_xy: np.ndarray,
    target_xy: np.ndarray,
    target_vel_xy: np.ndarray,
    obstacle_xy: np.ndarray,
    yaw: np.ndarray | None = None,
    absent: np.ndarray | None = None,
    slot_xy: np.ndarray | None = None,
    corner_xy: np.ndarray | None = None,
) -> np.ndarray:
    """(..., N, state_dim(cfg)) float32 state observation for every drone of one world (drones (N, 2),
    target (2,), obstacles (M, 2)) or of a batch (a leading axis on each); `yaw` (..., N) headings are
    needed only with cfg.visible_neighbours; drones `absent` (..., N) this episode are nobody's neighbour;
    `slot_xy` (..., N, 2), each drone's mission slot, only with cfg.mission_slots; `corner_xy` (..., N, 2), its
    route's next corner, only with cfg.mission_route."""
    lead = drone_xy.shape[:-1]  # (..., N)
    half = cfg.region_half
    hidden = hidden_neighbours(cfg, drone_xy, yaw)
    if absent is not None:
        hidden = hidden | np.asarray(absent, bool)[..., None, :]
    neighbours, index = _nearest(drone_xy, drone_xy, NEAREST_DRONES, hidden)
    parts = [
        drone_vel_xy / cfg.v_max,
        (drone_xy - cfg.region_center) / half,
        (target_xy[..., None, :] - drone_xy) / LOCAL_SCALE,
        np.broadcast_to((target_vel_xy / cfg.v_max)[..., None, :], (*lead, 2)),
        _nearest(drone_xy, obstacle_xy, NEAREST_OBSTACLES)[0].reshape(*lead, -1) / LOCAL_SCALE,
        neighbours.reshape(*lead, -1) / cfg.neighbour_scale,
    ]
    if cfg.neighbour_velocities:
        parts.append(_neighbour_velocities(drone_vel_xy, index).reshape(*lead, -1) / cfg.v_max)
    if cfg.mission_slots:
        if slot_xy is None:
            raise ValueError("mission_slots is on: state_observation needs each drone's slot_xy (..., N, 2)")
        parts.append((slot_xy - drone_xy) / LOCAL_SCALE)
    if cfg.mission_route:
        if corner_xy is None:
            raise ValueError("mission_route is on: state_observation needs each drone's corner_xy (..., N, 2)")
        parts.append((corner_xy - drone_xy) / LOCAL_SCALE)
    obs = np.concatenate(parts, axis=-1)
    return np.clip(obs, -OBS_LIMIT, OBS_LIMIT).astype(np.float32)


def proprio_from_state(state: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    if cfg.proprio_neighbours:  # own 8 entries, then every neighbour entry (state[12:]) and the slot's
        return np.concatenate([state[..., :PROPRIO_DIM], state[..., NEIGHBOUR_START:]], axis=-1)
    if cfg.mission_slots:  # own 8 entries, then the mission's (the slot's, and the route's corner)
        return np.concatenate([state[..., :PROPRIO_DIM], state[..., -mission_dim(cfg):]], axis=-1)
    return np.ascontiguousarray(state[..., :PROPRIO_DIM])
