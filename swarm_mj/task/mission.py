"""A mission order's ring slots (EnvConfig.mission_slots, not in the paper).

At reset a ground station that knows the drones' and the target's GPS fixes and the field's map gives each
drone a slot of a ring of the flying drones round the target, at the kinematic ring bound's 1.9 m: the ring's
rotation and the drone-to-slot assignment whose latest arrival, flying the shortest paths that keep
EnvConfig.mission_clearance (2.4 m unless set) from every cylinder's surface (task/paths.py), is soonest, and
among those assignments the least total path, so that the routes do not cross. It is the ring the path-planner teacher keeps
(bench/planner_bars.py --keep-slots). The slots are kept as offsets from the target: they move with a moving one.

With EnvConfig.mission_route the order is a route too: each drone is told the next corner of its shortest path to
its slot round the field's map, kept mission_clearance from the cylinders' surfaces and planned afresh from where
it is (its slot itself when the straight line is clear), as a waypoint mission uploaded with the map would. It is
the corner of the path-planner teacher's own plan (swarm_mj/baselines/planner.py flying the order's slots).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from swarm_mj.config import EnvConfig
from swarm_mj.metrics import RING_RADIUS, fastest_ring, straight_lines
from swarm_mj.task.paths import GrownObstacles, outside

MISSION_ROTATIONS = 24  # ring rotations searched (of its 360/N symmetry)
UNASSIGNED = 1e6  # a slot a drone cannot reach by the latest arrival


def soonest_ring(start: np.ndarray, target: np.ndarray, *, v_max: float, a_max: float, radius: float = RING_RADIUS,
                 rotations: int = MISSION_ROTATIONS, path_length=straight_lines) -> np.ndarray:
    """(N, 2) the slots, drone by drone, of the ring whose latest arrival along `path_length` is soonest
    (straight flights when no ring is reachable along it); among the assignments meeting that arrival, the
    least total path."""
    ring = dict(v_max=v_max, a_max=a_max, radius=radius, rotations=rotations)
    latest, slots, times = fastest_ring(start, target, path_length=path_length, **ring)
    if slots is None:  # no ring reachable along clear paths (a slot inside the clearance): fly straight
        latest, slots, times = fastest_ring(start, target, **ring)
    lengths = path_length(start, slots) if np.isfinite(latest) else np.zeros_like(times)
    _, chosen = linear_sum_assignment(np.where(times <= latest + 1e-9, np.nan_to_num(lengths, posinf=1e3), UNASSIGNED))
    return slots[chosen]


def ring_slot_offsets(cfg: EnvConfig, drone_xy: np.ndarray, target_xy: np.ndarray, obstacle_xy: np.ndarray,
                      present: np.ndarray) -> np.ndarray:
    """(N, 2) each present drone's slot minus the target's position; absent drones get 0 (they never read it)."""
    flying = np.flatnonzero(present)
    offsets = np.zeros((len(drone_xy), 2))
    if not len(flying):
        return offsets
    grown = mission_obstacles(cfg, obstacle_xy)
    start = outside(np.asarray(drone_xy, float)[flying, :2], grown)  # a start inside the clearance: from its edge
    target = np.asarray(target_xy, float)[:2]
    slots = soonest_ring(start, target, v_max=cfg.v_max, a_max=cfg.a_max, path_length=grown.path_length)
    offsets[flying] = slots - target
    return offsets


def mission_obstacles(cfg: EnvConfig, obstacle_xy: np.ndarray) -> GrownObstacles:
    """The field's cylinders grown by the order's clearance: what its slots and routes are planned round."""
    return GrownObstacles(obstacle_xy, cfg.obstacle_radius + cfg.mission_clearance)


def route_corners(grown: GrownObstacles, drone_xy: np.ndarray, slot_xy: np.ndarray, present: np.ndarray) -> np.ndarray:
    """(N, 2) the next corner of each present drone's shortest path round `grown` to its slot, planned from where
    it is (from the clearance's edge when it has cut into it, as the planner plans); its slot when the line is
    clear; absent drones get their own position (they never read it)."""
    corners, flying = np.array(drone_xy, float), np.flatnonzero(present)
    corners[flying] = grown.next_corners(outside(corners[flying], grown), np.asarray(slot_xy, float)[flying])
    return corners
