"""Each metric against a hand-built trajectory whose answer is known by construction."""

import math

import numpy as np
import pytest

from swarm_mj import constants as C
from swarm_mj import metrics as M


def ring(n, radius=1.5, center=(0.0, 0.0), angles_deg=None):
    angles = np.radians(np.arange(n) * 360.0 / n if angles_deg is None else np.asarray(angles_deg, float))
    return np.stack([center[0] + radius * np.cos(angles), center[1] + radius * np.sin(angles)], axis=1)


def make_record(T=6, N=3):
    """Drones flying in +x on parallel lanes 1 m apart; target ahead; rounded up from step 4."""
    pos = np.zeros((T, N, 3))
    for t in range(T):
        for i in range(N):
            pos[t, i] = [0.5 * t, 1.0 * i, 2.0]
    return {
        "positions": pos,
        "target": np.tile([10.0, 0.0, 0.0], (T, 1)),
        "crashed": np.zeros((T, N), bool),
        "crash_kind": np.zeros((T, N), int),
        "rounded_up": np.array([False] * 4 + [True] * (T - 4)),
        "obstacle_clearance": np.full((T, N), 3.0),
        "specific_thrust": np.full((T, N), 9.81),
    }


def test_active_mask_keeps_crash_step_and_drops_after():
    crashed = np.zeros((5, 2), bool)
    crashed[2, 1] = True  # set only on the crash step
    act = M.active_mask(crashed)
    assert act[:, 0].all()
    assert act[:, 1].tolist() == [True, True, True, False, False]
    sticky = crashed.copy()
    sticky[2:, 1] = True  # same answer when the flag stays set
    assert (M.active_mask(sticky) == act).all()


def test_success_and_efficiency():
    r = np.array([False, False, True, True])
    assert M.success(r) and M.efficiency_steps(r) == 3
    assert not M.success(np.zeros(4, bool)) and M.efficiency_steps(np.zeros(4, bool)) is None


def test_min_obstacle_clearance_ignores_crashed_after_crash():
    clear = np.full((4, 2), 2.0)
    clear[1, 0] = 0.1  # drone 0 touches at step 1 (its crash step: counted)
    clear[3, 1] = 1.5
    crashed = np.zeros((4, 2), bool)
    assert M.min_obstacle_clearance(clear, M.active_mask(crashed)) == pytest.approx(0.1)
    clear[1, 0], clear[3, 0] = 2.0, -5.0  # junk after a crash at step 2 must not count
    crashed[2, 0] = True
    assert M.min_obstacle_clearance(clear, M.active_mask(crashed)) == pytest.approx(1.5)


def test_min_inter_uav_distance_lanes_and_crashed_partner():
    rec = make_record()
    act = M.active_mask(rec["crashed"])
    assert M.min_inter_uav_distance(rec["positions"], act) == pytest.approx(1.0)
    # Drone 1 crashes at step 0: the closest surviving pair is 0-2, 2 m apart.
    crashed = np.zeros((6, 3), bool)
    crashed[0, 1] = True
    assert M.min_inter_uav_distance(rec["positions"], M.active_mask(crashed)) == pytest.approx(1.0)
    pos = rec["positions"].copy()
    pos[1:, 1] = [0.0, 0.0, 0.0]  # parked on the drone-0 lane start: would be 0 if it counted
    pos[0, 1] = [0.0, 1.0, 2.0]
    assert M.min_inter_uav_distance(pos, M.active_mask(crashed)) == pytest.approx(1.0)


def test_mean_specific_thrust_active_only():
    thrust = np.array([[10.0, 12.0], [10.0, 99.0], [10.0, 99.0]])
    crashed = np.array([[False, True], [False, True], [False, True]])
    assert M.mean_specific_thrust(thrust, M.active_mask(crashed)) == pytest.approx((10 * 3 + 12) / 4)


def test_collision_counts_by_kind():
    kinds = np.zeros((5, 5), int)
    kinds[2, 0] = C.CRASH_OBSTACLE
    kinds[3:, 0] = C.CRASH_OBSTACLE  # sticky: still one drone
    kinds[1, 1] = kinds[1, 2] = C.CRASH_DRONE
    kinds[4, 3] = C.CRASH_FLOOR
    kinds[4, 4] = C.CRASH_REGION
    assert M.collision_counts(kinds) == {"obstacle": 1, "drone": 2, "floor": 1, "region": 1}


def test_bearing_gap_perfect_ring_is_72():
    assert M.max_bearing_gap_deg(ring(5, center=(3.0, -2.0)), np.array([3.0, -2.0, 0.0])) == pytest.approx(72.0)


def test_bearing_gap_uneven_ring_and_one_side():
    pts = ring(5, angles_deg=[0, 30, 60, 90, 180])  # gaps 30,30,30,90,180
    gaps = M.bearing_gaps_deg(pts, np.zeros(2))
    assert sorted(gaps.round(6).tolist()) == [30, 30, 30, 90, 180]
    assert M.max_bearing_gap_deg(pts, np.zeros(2)) == pytest.approx(180.0)
    # Radius does not matter, only bearing; wrap-around across 0 deg is handled.
    pts = ring(4, angles_deg=[350, 10, 100, 190]) * np.array([[1.0], [3.0], [0.5], [2.0]])
    assert M.max_bearing_gap_deg(pts, np.zeros(2)) == pytest.approx(160.0)


def test_episode_metrics_and_aggregate():
    rec = make_record()
    m = M.episode_metrics(rec)
    assert m["success"] and m["efficiency_steps"] == 5
    assert m["min_obstacle_clearance"] == pytest.approx(3.0)
    assert m["min_inter_uav_distance"] == pytest.approx(1.0)
    assert m["mean_specific_thrust"] == pytest.approx(9.81)
    assert m["collisions"] == {"obstacle": 0, "drone": 0, "floor": 0, "region": 0}
    assert m["steps"] == 6
    # Lanes seen from (10,0): bearings 180, 180-atan(1/7.5)... all on one side: gap > 300.
    assert m["max_bearing_gap_deg"] > 300

    fail = make_record()
    fail["rounded_up"][:] = False
    fail["crash_kind"][3, 2] = C.CRASH_OBSTACLE
    fail["crashed"][3, 2] = True
    fail["obstacle_clearance"][:, 0] = 1.0
    f = M.episode_metrics(fail)
    assert not f["success"] and f["efficiency_steps"] is None and math.isnan(f["max_bearing_gap_deg"])

    agg = M.aggregate([m, f])
    assert agg["episodes"] == 2 and agg["success_rate"] == 0.5
    assert agg["collisions"] == {"obstacle": 1, "drone": 0, "floor": 0, "region": 0}
    assert agg["crash_free_rate"] == 0.5  # one of the two episodes lost a drone
    assert agg["efficiency_steps"] == {"mean": 5.0, "std": 0.0, "n": 1}
    assert agg["min_obstacle_clearance"]["mean"] == pytest.approx(2.0)
    assert agg["min_obstacle_clearance"]["std"] == pytest.approx(1.0)
    none = M.aggregate([f])
    assert none["efficiency_steps"] == {"mean": None, "std": None, "n": 0}


def test_time_to_cover_accelerates_then_cruises():
    # a = v = 2: 1 m of ramp in 1 s, then 2 m/s.
    assert M.time_to_cover(0.25, 2.0, 2.0) == pytest.approx(0.5)
    assert M.time_to_cover(1.0, 2.0, 2.0) == pytest.approx(1.0)
    assert M.time_to_cover(5.0, 2.0, 2.0) == pytest.approx(3.0)


def test_bottleneck_assignment_minimises_the_latest_arrival():
    times = np.array([[1.0, 9.0, 9.0], [2.0, 3.0, 9.0], [9.0, 4.0, 5.0]])
    assert M.bottleneck_assignment(times) == 5.0  # 0->0, 1->1, 2->2; any swap needs a 9
    # Greedy (each drone its own fastest slot) would clash on slot 0; the bottleneck is 4.
    assert M.bottleneck_assignment(np.array([[1.0, 4.0], [2.0, 9.0]])) == 4.0


def test_kinematic_ring_bound_of_drones_already_on_their_slots_is_the_hold():
    slots = ring(5, radius=M.RING_RADIUS)
    assert M.kinematic_ring_bound(slots, np.zeros(2), v_max=2.0, a_max=2.0, dt=0.05, hold_steps=10) == 10
    # All five 11 m out on one line through the target: the farthest slot is 11 + 1.9 m away at most.
    line = np.stack([np.full(5, -11.0), np.linspace(-2, 2, 5)], axis=1)
    bound = M.kinematic_ring_bound(line, np.zeros(2), v_max=2.0, a_max=2.0, dt=0.05, hold_steps=10)
    nearest = math.ceil(M.time_to_cover(11.0 - M.RING_RADIUS, 2.0, 2.0) / 0.05) + 10
    farthest = math.ceil(M.time_to_cover(np.hypot(11.0 + M.RING_RADIUS, 2.0), 2.0, 2.0) / 0.05) + 10
    assert nearest < bound < farthest


def test_ring_metrics_read_the_hold_that_ended_in_the_round_up():
    """A swarm that is bunched until the last 10 steps, then on a perfect ring: the ring's numbers."""
    T, N = 30, 5
    pos = np.zeros((T, N, 3))
    pos[:, :, 0] = np.linspace(-1, 1, N)  # bunched on one side
    pos[-10:, :, :2] = ring(N, radius=2.0)
    rec = {"positions": pos, "target": np.zeros((T, 3)), "crashed": np.zeros((T, N), bool),
           "crash_kind": np.zeros((T, N), int), "rounded_up": np.array([False] * (T - 1) + [True]),
           "obstacle_clearance": np.full((T, N), 3.0), "specific_thrust": np.full((T, N), 9.81),
           "start_positions": pos[0], "start_target": np.zeros(3),
           "kinematics": {"v_max": 2.0, "a_max": 2.0, "dt": 0.05, "hold_steps": 10, "static": True}}
    m = M.episode_metrics(rec)
    assert m["max_bearing_gap_deg"] == pytest.approx(72.0)
    assert m["ring_inter_uav_distance"] == pytest.approx(2 * 2.0 * math.sin(math.pi / 5))  # 2.35 m
    assert m["ring_radius"] == pytest.approx(2.0)  # the ring's, not the bunched steps' before it
    assert m["ring_bound_steps"] > 10 and m["efficiency_ratio"] == pytest.approx(T / m["ring_bound_steps"])
    moving = M.episode_metrics(rec | {"kinematics": rec["kinematics"] | {"static": False}})
    assert moving["ring_bound_steps"] is None and math.isnan(moving["efficiency_ratio"])
