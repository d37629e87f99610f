"""Evaluation metrics (paper sec. 5.3, Table 5) as pure functions over one episode's arrays.

An episode record is a dict of per-step arrays, step t = the state after the t-th env.step:
  positions (T,N,3), target (T,3), crashed (T,N) bool, crash_kind (T,N) int, rounded_up (T,) bool,
  obstacle_clearance (T,N), specific_thrust (T,N); and, from the evaluator, start_positions (N,3),
  start_target (3,) and `kinematics` (v_max, a_max, dt, hold_steps; None for a moving target).
`episode_metrics` turns one record into a flat dict of numbers; `aggregate` turns many into mean/std.
Nothing here touches the env, so every metric can be checked against a hand-built trajectory.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_mj.constants import CRASH_DRONE, CRASH_FLOOR, CRASH_NONE, CRASH_OBSTACLE, CRASH_REGION


def active_mask(crashed: np.ndarray) -> np.ndarray:
    """(T,N) True while a drone still flies at step t, counting the step it crashes on.

    The crash step is kept because that is where the clearance hits its minimum; the steps after are
    dropped because a crashed drone is out of the episode (docs/task.md) and its frozen or falling state
    says nothing about the policy. Works whether `crashed` is sticky or only set on the crash step.
    """
    crashed = np.asarray(crashed, dtype=bool)
    ever = np.logical_or.accumulate(crashed, axis=0)
    before = np.zeros_like(ever)
    before[1:] = ever[:-1]
    return ~before


def rounded_up_step(rounded_up: np.ndarray) -> int | None:
    """Index of the first step flagged rounded up, or None if the episode never got there."""
    hits = np.flatnonzero(np.asarray(rounded_up, dtype=bool))
    return int(hits[0]) if hits.size else None


def success(rounded_up: np.ndarray) -> bool:
    return rounded_up_step(rounded_up) is not None


def efficiency_steps(rounded_up: np.ndarray) -> int | None:
    """Steps taken until rounded up (1-based count of env steps), None on failure (the paper's "/")."""
    step = rounded_up_step(rounded_up)
    return None if step is None else step + 1


def min_obstacle_clearance(clearance: np.ndarray, active: np.ndarray) -> float:
    """Smallest drone-centre-to-cylinder-surface distance over flying drones and steps."""
    values = np.asarray(clearance, dtype=float)[np.asarray(active, dtype=bool)]
    return float(values.min()) if values.size else math.nan


def min_inter_uav_distance(positions: np.ndarray, active: np.ndarray) -> float:
    """Smallest centre-to-centre distance between two drones that both still fly at that step.

    Recomputed from positions (not the env's nearest-neighbour field) so a crashed drone lying on the
    floor cannot set the swarm's minimum.
    """
    pos = np.asarray(positions, dtype=float)
    act = np.asarray(active, dtype=bool)
    n = pos.shape[1]
    if n < 2:
        return math.nan
    diff = pos[:, :, None, :] - pos[:, None, :, :]
    dist = np.linalg.norm(diff, axis=-1)  # (T,N,N)
    pair_ok = act[:, :, None] & act[:, None, :] & ~np.eye(n, dtype=bool)[None]
    values = dist[pair_ok]
    return float(values.min()) if values.size else math.nan


def mean_specific_thrust(thrust: np.ndarray, active: np.ndarray) -> float:
    """Mean ||thrust||/mass in m/s^2 over flying (drone, step) pairs; hover reads 9.81."""
    values = np.asarray(thrust, dtype=float)[np.asarray(active, dtype=bool)]
    return float(values.mean()) if values.size else math.nan


COLLISION_KINDS = {CRASH_OBSTACLE: "obstacle", CRASH_DRONE: "drone", CRASH_FLOOR: "floor", CRASH_REGION: "region"}


def collision_counts(crash_kind: np.ndarray) -> dict[str, int]:
    """Crashed drones by cause, each drone counted once at its first crash.

    A drone-drone contact therefore counts 2 (both drones are lost).
    """
    kinds = np.asarray(crash_kind, dtype=int)
    counts = dict.fromkeys(COLLISION_KINDS.values(), 0)
    for i in range(kinds.shape[1]):
        hit = np.flatnonzero(kinds[:, i] != CRASH_NONE)
        if not hit.size:
            continue
        counts[COLLISION_KINDS[int(kinds[hit[0], i])]] += 1
    return counts


def bearing_gaps_deg(positions_xy: np.ndarray, target_xy: np.ndarray) -> np.ndarray:
    """Angles (deg) between angularly neighbouring drones seen from the target, summing to 360."""
    rel = np.asarray(positions_xy, dtype=float) - np.asarray(target_xy, dtype=float)[None, :2]
    angles = np.sort(np.degrees(np.arctan2(rel[:, 1], rel[:, 0])) % 360.0)
    return np.diff(np.concatenate([angles, angles[:1] + 360.0]))


def max_bearing_gap_deg(positions_xy: np.ndarray, target_xy: np.ndarray) -> float:
    """Largest bearing gap: 360/N for a perfect ring (72 for 5), 360 when all drones sit on one side."""
    if len(positions_xy) < 2:
        return 360.0
    return float(bearing_gaps_deg(positions_xy, target_xy).max())


RING_RADIUS = 1.9  # m: the kinematic bound's ring of slots, just inside the 2 m capture radius


def time_to_cover(distance: np.ndarray, v_max: float, a_max: float) -> np.ndarray:
    """Seconds to fly `distance` from rest: accelerate at a_max up to v_max, then straight at v_max."""
    d = np.asarray(distance, dtype=float)
    ramp = v_max**2 / (2 * a_max)  # metres covered while accelerating to v_max
    return np.where(d <= ramp, np.sqrt(2 * d / a_max), v_max / a_max + (d - ramp) / v_max)


def _perfect_matching(allowed: np.ndarray) -> bool:
    """Does the bipartite graph allowed[drone, slot] match every drone? (Kuhn's augmenting paths)"""
    n = allowed.shape[0]
    owner = [-1] * allowed.shape[1]

    def augment(i: int, seen: list[bool]) -> bool:
        for j in np.flatnonzero(allowed[i]):
            if not seen[j]:
                seen[j] = True
                if owner[j] < 0 or augment(owner[j], seen):
                    owner[j] = i
                    return True
        return False

    return all(augment(i, [False] * allowed.shape[1]) for i in range(n))


def bottleneck_assignment(times: np.ndarray) -> float:
    """Smallest achievable latest arrival when each drone takes its own slot: min over assignments of
    the max of times[drone, slot] (binary search over the candidate values, a matching check each)."""
    values = np.unique(times)
    lo, hi = 0, len(values) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if _perfect_matching(times <= values[mid]):
            hi = mid
        else:
            lo = mid + 1
    return float(values[lo])


def straight_lines(start: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """(N, K) straight-line distances from each start (N, 2) to each goal (K, 2)."""
    return np.linalg.norm(start[:, None, :] - goals[None, :, :], axis=-1)


def fastest_ring(start_xy: np.ndarray, target_xy: np.ndarray, *, v_max: float, a_max: float,
                 radius: float = RING_RADIUS, rotations: int = 72, path_length=straight_lines
                 ) -> tuple[float, np.ndarray, np.ndarray]:
    """The ring of N slots at `radius` round a static target (its rotation searched over `rotations` phases of
    its 360/N symmetry) whose slots every drone, from rest at a_max then v_max, could reach soonest: (the latest
    arrival in s with the best assignment, the slots (N, 2), times[drone, slot] in s). `path_length(starts (N, 2),
    slots (K, 2)) -> (N, K)` metres: straight lines unless given (bench/clearance_bound.py's paths round the
    obstacles)."""
    start = np.asarray(start_xy, dtype=float)[:, :2]
    n = len(start)
    best = (math.inf, None, None)
    for phase in np.linspace(0.0, 2 * math.pi / n, rotations, endpoint=False):
        angles = phase + 2 * math.pi * np.arange(n) / n
        slots = np.asarray(target_xy, dtype=float)[:2] + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        times = time_to_cover(path_length(start, slots), v_max, a_max)
        latest = bottleneck_assignment(times)
        if latest < best[0]:
            best = (latest, slots, times)
    return best


def kinematic_ring_bound(start_xy: np.ndarray, target_xy: np.ndarray, *, v_max: float, a_max: float, dt: float,
                         hold_steps: int, radius: float = RING_RADIUS, rotations: int = 72,
                         path_length=straight_lines) -> int:
    """Fewest env steps in which every drone, from rest, could reach its own slot of a ring of N at
    `radius` around a static target, plus the hold (fastest_ring). No policy can round up faster than this
    while forming a ring; steps-to-round-up over it is the efficiency ratio."""
    latest, _, _ = fastest_ring(start_xy, target_xy, v_max=v_max, a_max=a_max, radius=radius, rotations=rotations,
                                path_length=path_length)
    return int(math.ceil(latest / dt - 1e-9)) + int(hold_steps)


def ring_window(step: int, hold_steps: int) -> slice:
    """The steps of the hold that ended in the round-up: the ring as formed (all drones inside)."""
    return slice(max(0, step - hold_steps + 1), step + 1)


def ring_metrics(record: dict, step: int, hold_steps: int) -> tuple[float, float, float]:
    """(mean largest bearing gap, mean of the per-step minimum inter-UAV distance, mean distance of the drones
    from the target) over the formed ring. An even ring of N at that radius R is 2 R sin(180° / N) apart, so the
    radius tells a spacing lost to a tight ring from one lost to drones bunched along it."""
    window = ring_window(step, hold_steps)
    pos, target = record["positions"][window], record["target"][window]
    gap = float(np.mean([max_bearing_gap_deg(p[:, :2], t[:2]) for p, t in zip(pos, target)]))
    flying = np.ones(pos.shape[:2], dtype=bool)  # a successful episode has no crash
    spacing = float(np.mean([min_inter_uav_distance(p[None], flying[:1]) for p in pos]))
    radius = float(np.linalg.norm(pos[:, :, :2] - target[:, None, :2], axis=-1).mean())
    return gap, spacing, radius


def episode_metrics(record: dict) -> dict:
    """All Table 5 numbers (plus extras) for one episode record."""
    active = active_mask(record["crashed"])
    step = rounded_up_step(record["rounded_up"])
    kin = record.get("kinematics")
    hold = int(kin["hold_steps"]) if kin else 10
    gap = spacing = radius = ratio = math.nan
    if step is not None:
        gap, spacing, radius = ring_metrics(record, step, hold)
    bound = None
    if kin and kin.get("static") and "start_positions" in record:
        bound = kinematic_ring_bound(record["start_positions"], record["start_target"], v_max=kin["v_max"],
                                     a_max=kin["a_max"], dt=kin["dt"], hold_steps=hold)
        if step is not None:
            ratio = (step + 1) / bound
    return {
        "success": step is not None,
        "efficiency_steps": None if step is None else step + 1,
        "min_obstacle_clearance": min_obstacle_clearance(record["obstacle_clearance"], active),
        "min_inter_uav_distance": min_inter_uav_distance(record["positions"], active),
        "mean_specific_thrust": mean_specific_thrust(record["specific_thrust"], active),
        "max_bearing_gap_deg": gap,
        "ring_inter_uav_distance": spacing,
        "ring_radius": radius,
        "ring_bound_steps": bound,
        "efficiency_ratio": ratio,
        "collisions": collision_counts(record["crash_kind"]),
        "steps": int(len(record["rounded_up"])),
    }


MEAN_STD_KEYS = ("efficiency_steps", "min_obstacle_clearance", "min_inter_uav_distance",
                 "mean_specific_thrust", "max_bearing_gap_deg", "ring_inter_uav_distance", "ring_radius", "ring_bound_steps",
                 "efficiency_ratio")


def mean_std(values) -> dict:
    """{'mean','std','n'} over the finite values (population std); mean/std None when there are none."""
    arr = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if not arr.size:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(arr.mean()), "std": float(arr.std()), "n": int(arr.size)}


def aggregate(per_episode: list[dict]) -> dict:
    """Success rate, total collisions and mean/std of each metric over episodes.

    Efficiency, its ratio to the ring bound and the ring's bearing gap and spacing only exist for
    successful episodes, so their n is the success count; the bound exists for every static episode.
    """
    n = len(per_episode)
    out = {
        "episodes": n,
        "success_rate": (sum(bool(m["success"]) for m in per_episode) / n) if n else 0.0,
        # Issue 17's safety bar: the share of episodes in which no drone crashed, whatever the cause.
        "crash_free_rate": (sum(not any(m["collisions"].values()) for m in per_episode) / n) if n else 0.0,
        "collisions": {k: int(sum(m["collisions"][k] for m in per_episode)) for k in COLLISION_KINDS.values()},
    }
    for key in MEAN_STD_KEYS:
        out[key] = mean_std(m[key] for m in per_episode)
    return out
