"""bench/clearance_bound.py: the shortest path that keeps clear of the grown obstacles is the geometry's, and the
ring bound along such paths is the evaluation's bound when nothing stands in the way; bench/planner_bars.py, the
planner that flies such paths, bench/planner_labels.py, which fits its labels, and bench/berth_bars.py's local heading."""

import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from clearance_bound import GrownObstacles, main  # noqa: E402

from swarm_mj.metrics import kinematic_ring_bound  # noqa: E402


def test_the_path_round_a_disc_is_two_tangents_and_the_arc_between():
    d, r = 6.0, 3.2
    discs = GrownObstacles(np.array([[0.0, 0.0]]), r)
    around = discs.path_length(np.array([[-d, 0.0]]), np.array([[d, 0.0], [-d, 4.0]]))
    exact = 2 * math.sqrt(d * d - r * r) + r * (math.pi - 2 * math.acos(r / d))
    assert exact < around[0, 0] < exact * 1.001  # the enclosing polygon is a hair longer than the disc
    assert around[0, 1] == 4.0  # in plain sight: the straight line


def test_with_no_obstacle_in_the_way_the_bound_is_the_evaluations():
    start = np.array([[-20.0, y] for y in (-5.0, -2.5, 0.0, 2.5, 5.0)])
    target = np.array([0.0, 0.0])
    kin = dict(v_max=2.0, a_max=2.0, dt=0.05, hold_steps=10)
    aside = GrownObstacles(np.array([[-10.0, 30.0]]), 3.2)  # far off every path
    assert kinematic_ring_bound(start, target, **kin, path_length=aside.path_length) == kinematic_ring_bound(
        start, target, **kin)
    across = GrownObstacles(np.array([[-10.0, 0.0]]), 3.2)  # across the middle drone's way
    assert kinematic_ring_bound(start, target, **kin, path_length=across.path_length) > kinematic_ring_bound(
        start, target, **kin)


def test_the_bench_writes_its_table(tmp_path, capsys):
    assert main(["--episodes", "2", "--seed", "7", "--clearance", "2.2", "--out", str(tmp_path / "b.json")]) == 0
    result = json.loads((tmp_path / "b.json").read_text())
    assert [r["seed"] for r in result["layouts"]] == [7, 8]
    assert all(r["2.2"] >= r["0"] for r in result["layouts"]) and "| 2.2 m |" in capsys.readouterr().out


def test_the_planner_flies_its_drones_clear_of_the_obstacles_into_a_ring():
    """bench/planner_bars.py on two layouts: every drone keeps more than 2 m from every obstacle surface, and the
    swarm rounds up in a ring (largest gap well under the 110-degree bar)."""
    from planner_bars import main as planner_main

    result = planner_main(["--episodes", "2", "--seed", "900600"])
    assert result["success_rate"] == 1.0 and result["min_obstacle_clearance"]["mean"] > 2.0
    assert result["max_bearing_gap_deg"]["mean"] < 100


def test_a_point_inside_the_clearance_plans_from_its_edge():
    from planner_bars import outside

    grown = GrownObstacles(np.array([[0.0, 0.0], [10.0, 0.0]]), 2.0)
    moved = outside(np.array([[1.0, 0.0], [10.0, -0.5], [5.0, 5.0]]), grown)
    assert np.allclose(moved[0], [2.0, 0.0], atol=1e-5) and np.allclose(moved[1], [10.0, -2.0], atol=1e-5)
    assert np.array_equal(moved[2], [5.0, 5.0])
    # From the edge a clear path exists again: the ring search has somewhere to start.
    assert np.isfinite(grown.path_length(moved[:1], np.array([[-5.0, 0.0]]))).all()


def test_two_drones_closing_on_each_other_are_pushed_apart_harder_than_two_at_rest():
    """The closing-speed term: two paths through one gap between obstacles converge, and distance alone pushed
    too late (two drones met 15 m from the target at 1.9 m/s)."""
    import gymnasium as gym
    from planner_bars import Planner, PlannerGains

    env = gym.make("swarm_mj/RoundUp-v0", observation="state", num_drones=2)
    try:
        planner = Planner(env.unwrapped, PlannerGains())
        pos, target = np.array([[0.0, 0.0], [2.0, 0.0]]), np.array([20.0, 20.0])
        resting = planner._repulsion(0, pos, np.zeros((2, 2)), target)
        closing = planner._repulsion(0, pos, np.array([[1.0, 0.0], [-1.0, 0.0]]), target)
        parting = planner._repulsion(0, pos, np.array([[-1.0, 0.0], [1.0, 0.0]]), target)
    finally:
        env.close()
    assert np.allclose(resting, 0.0) and np.allclose(parting, 0.0)  # 2 m apart: outside d_rep
    assert closing[0] < -0.1 and abs(closing[1]) < 1e-9  # pushed back, away from the other


def test_the_planners_speed_is_capped_by_its_braking_and_by_k_slot_near_the_slot():
    """speed(left, to_slot): v_cap in cruise; within the last metres the smaller of braking at a_brake and k_slot per
    metre to the slot, so planner:k_slot=... changes the approach (BENCHMARKS.md, "Trained to decide every 2 steps")."""
    import gymnasium as gym
    from planner_bars import Planner, PlannerGains

    env = gym.make("swarm_mj/RoundUp-v0", observation="state", num_drones=2)
    try:
        plain, quick = Planner(env.unwrapped, PlannerGains()), Planner(env.unwrapped, PlannerGains(k_slot=2.2))
        assert plain.speed(10.0, 10.0) == quick.speed(10.0, 10.0) == PlannerGains().v_cap
        assert plain.speed(0.5, 0.5) == pytest.approx(0.75) and quick.speed(0.5, 0.5) == pytest.approx(1.1)
        assert quick.speed(0.1, 1.0) == pytest.approx((2 * 1.6 * 0.1) ** 0.5)  # braking binds: 0.1 m of path left
        roomy = Planner(env.unwrapped, PlannerGains(room=0.3))  # planner:room=0.3: stop 0.3 m past the slot
        assert roomy.speed(0.5, 0.5, outside=True) == pytest.approx(1.2) and roomy.speed(0.5, 0.5) == pytest.approx(0.75)
        assert plain.speed(0.5, 0.5, outside=True) == pytest.approx(0.75)
    finally:
        env.close()


def test_the_planner_feeds_a_moving_targets_velocity_forward_only_near_the_slot_with_feed_within():
    """planner:feed_within=2: the target's velocity in full within 2 m of the slot, half at 3 m, none from 4 m out,
    where it would only push a drone off its path round a cylinder; the default feeds it everywhere (as before)."""
    import gymnasium as gym
    from planner_bars import Planner, PlannerGains

    env = gym.make("swarm_mj/RoundUp-v0", observation="state", num_drones=2)
    try:
        near = Planner(env.unwrapped, PlannerGains(feed_within=2.0))
        assert [near.feed_weight(d) for d in (0.0, 2.0, 3.0, 4.0, 12.0)] == pytest.approx([1, 1, 0.5, 0, 0])
        assert Planner(env.unwrapped, PlannerGains()).feed_weight(12.0) == 1.0
    finally:
        env.close()


def test_the_planner_replanning_at_every_decision_rounds_up_a_moving_target():
    """Replanned from the present state every 4 steps (how it labels a learner's decisions), with the target's
    velocity fed forward."""
    from planner_bars import main as planner_main

    result = planner_main(["--episodes", "1", "--seed", "900930", "--scenario", "dynamic", "--replan-every", "4",
                           "--rotations", "12"])
    assert result["success_rate"] == 1.0 and result["max_bearing_gap_deg"]["mean"] < 100


def test_the_label_bench_stores_every_teachers_label_for_each_decision_the_planner_flew():
    """bench/planner_labels.py: one row per flying drone and decision, each teacher's label in the action box, the
    planner flying (and rounding up), what the observation leaves out beside it, and a fit reported on held-out
    episodes."""
    from planner_labels import collect, held_out_loss

    obs, labels, episode, success, extras = collect(1, 906000)
    assert set(labels) == {"planner", "planner_no_neighbour_push", "planner_1m_clearance", "apf_ring", "planner_keep_slots",
                           "berth_2_nearest"}
    assert all(len(y) == len(obs) == len(episode) for y in labels.values()) and obs.shape[1] > 20
    assert all(np.abs(y).max() <= 1.0 for y in labels.values())
    assert success == [1.0]
    assert not np.allclose(labels["planner"], labels["apf_ring"])  # two teachers, two labels on the same states
    assert not np.allclose(labels["planner"], labels["berth_2_nearest"])
    # What the observation leaves out, per row: all 4 obstacles nearest first, the slot, the path's next corner.
    two = (len(obs), 2)
    assert {k: v.shape for k, v in extras.items()} == {"every_obstacle": (len(obs), 8), "slot": two, "path_corner": two,
                                                        "keep_slot": two, "keep_path_corner": two}
    near = np.linalg.norm(extras["every_obstacle"].reshape(len(obs), 4, 2), axis=-1)
    assert np.all(np.diff(near, axis=1) >= 0)
    # the drones close on their slots: the first decisions' slots are far, the last ones' within a metre (0.2 units)
    assert np.linalg.norm(extras["slot"][0]) > 2.0 and np.linalg.norm(extras["slot"][-1]) < 0.2
    # the kept ring moves only with the target (static here): each drone's slot stays where it was first put, its own
    # position (entries 2-3, by the 15 m half-width) plus the slot's offset (by 5 m) the same at every decision
    assert len(obs) % 5 == 0  # every drone flew every decision: row r is drone r % 5
    slot_world = (obs[:, 2:4] * 15.0 + extras["keep_slot"] * 5.0).reshape(-1, 5, 2)
    assert np.allclose(slot_world, slot_world[0], atol=1e-2)
    assert np.linalg.norm(extras["keep_slot"][0]) > 2.0  # ... while the drone closes on it
    train = np.arange(len(obs)) < len(obs) // 2
    loss = held_out_loss(obs, labels["planner"], train, (32,), 50, 0)
    assert 0.0 < loss["train"] < 1.0 and 0.0 < loss["held_out"] < 4.0


def test_a_planner_that_holds_its_action_acts_every_nth_step_and_afresh_after_a_reset():
    import gymnasium as gym
    from planner_bars import Planner

    env = gym.make("swarm_mj/RoundUp-v0", observation="state")
    try:
        env.reset(seed=900900)
        planner = Planner(env.unwrapped, hold=4, replan_every=4, rotations=6)
        actions = []
        for _ in range(5):
            actions.append(planner.act())
            env.step(actions[-1])
        planner.reset()
        fresh = planner.act()
    finally:
        env.close()
    assert all(np.array_equal(actions[0], a) for a in actions[1:4])
    assert not np.array_equal(actions[0], actions[4]) and np.array_equal(fresh, planner.held)


def test_the_planner_bench_keeps_a_clearance_given_in_gains_unless_the_flag_names_one():
    from planner_bars import main as planner_main

    by_gains = planner_main(["--episodes", "1", "--seed", "900600", "--gains", "clearance=2.6,k_close=2"])
    assert by_gains["gains"]["clearance"] == 2.6 == by_gains["clearance"] and by_gains["gains"]["k_close"] == 2.0
    by_flag = planner_main(["--episodes", "1", "--seed", "900600", "--gains", "clearance=2.6", "--clearance", "2.3"])
    assert by_flag["gains"]["clearance"] == 2.3


def test_the_local_heading_is_the_tangent_round_a_disc_in_the_way_and_never_deeper_inside_one():
    from berth_bars import free_heading

    goal, disc = np.array([10.0, 0.0]), np.array([[0.0, 0.0]])
    assert np.allclose(free_heading(np.array([-10.0, 0.0]), goal, np.empty((0, 2)), 3.0), [1.0, 0.0])
    heading = free_heading(np.array([-10.0, 0.0]), goal, disc, 3.0)
    assert math.isclose(abs(math.atan2(heading[1], heading[0])), math.asin(0.3), abs_tol=2e-3)  # the tangent
    offset = disc[0] - np.array([-10.0, 0.0])
    assert abs(heading[0] * offset[1] - heading[1] * offset[0]) >= 3.0 - 1e-6  # the flight along it keeps out of the disc
    inside = free_heading(np.array([-2.0, 0.5]), goal, disc, 3.0)
    assert inside @ (disc[0] - np.array([-2.0, 0.5])) <= 1e-6  # not toward the centre it is within
    goal_inside = free_heading(np.array([-10.0, 0.0]), np.array([1.0, 0.0]), disc, 3.0)
    assert np.allclose(goal_inside, [1.0, 0.0])  # a goal inside the disc: flown to anyway


def test_capped_berths_never_meet_and_a_gap_between_two_discs_stays_open_for_the_heading():
    from berth_bars import BerthGains, berth_radii, free_heading

    centres = np.array([[0.0, 3.0], [0.0, -3.0], [20.0, 0.0]])  # surfaces 4 m apart, a third far off
    whole = berth_radii(centres, 1.0, BerthGains(clearance=2.4))
    assert np.allclose(whole, 3.4)  # the gap between the first two is closed: 3.4 + 3.4 > 6
    capped = berth_radii(centres, 1.0, BerthGains(clearance=2.4, gap_slack=0.1))
    assert np.allclose(capped, [2.9, 2.9, 3.4])  # half the 4 m gap less 0.1 m; the far one keeps its whole berth
    heading = free_heading(np.array([-10.0, 0.0]), np.array([10.0, 0.0]), centres[:2], capped[:2])
    assert np.allclose(heading, [1.0, 0.0])  # straight through the gap that the whole berths closed
    blocked = free_heading(np.array([-10.0, 0.0]), np.array([10.0, 0.0]), centres[:2], whole[:2])
    assert abs(blocked[1]) > 0.3


def test_the_local_teacher_rounds_up_with_its_drones_outside_their_berth():
    from berth_bars import main as berth

    out = berth(["--episodes", "1", "--seed", "901200", "--nearest", "0"])
    assert out["success_rate"] == 1.0 and out["min_obstacle_clearance"]["mean"] > 2.0


def test_a_planner_keeping_its_slots_replans_its_paths_into_the_first_ring():
    import gymnasium as gym
    from planner_bars import Planner

    env = gym.make("swarm_mj/RoundUp-v0", observation="state", scenario="dynamic")
    try:
        env.reset(seed=900901)
        planner = Planner(env.unwrapped, replan_every=1, rotations=6, keep_slots=True)
        planner.act()
        offsets, paths = planner.slots - env.unwrapped.target_xy[:2], planner.paths
        for _ in range(8):
            env.step(planner.act())
        planner.act()
        assert np.allclose(planner.slots - env.unwrapped.target_xy[:2], offsets)  # the ring moves with the target
        assert not np.array_equal(planner.paths[0], paths[0])  # from where the drone is now
        planner.reset()
        assert planner.offsets is None  # a new episode plans a new ring
    finally:
        env.close()
