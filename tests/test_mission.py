"""The mission order's ring slots (EnvConfig.mission_slots): each drone is given a slot of the soonest ring along
clear paths at reset, read as the last two entries of its state and proprio, kept in angle round a moving target."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import swarm_mj  # noqa: E402
from swarm_mj.config import EnvConfig  # noqa: E402
from swarm_mj.metrics import fastest_ring, time_to_cover  # noqa: E402
from swarm_mj.task.mission import MISSION_ROTATIONS, mission_obstacles, ring_slot_offsets, route_corners  # noqa: E402
from swarm_mj.task.observations import LOCAL_SCALE  # noqa: E402
from swarm_mj.task.paths import GrownObstacles, outside  # noqa: E402


def make(**kw):
    return gym.make(swarm_mj.ENV_ID, mission_slots=True, **kw)


def test_the_slots_are_a_ring_of_one_drone_a_slot_with_the_soonest_latest_arrival_along_clear_paths():
    cfg = EnvConfig()
    rng = np.random.default_rng(0)
    kin = dict(v_max=cfg.v_max, a_max=cfg.a_max)
    for obstacles in (np.zeros((0, 2)), np.array([[-4.0, -3.0], [2.0, -6.0]])):
        grown = GrownObstacles(obstacles, cfg.obstacle_radius + cfg.mission_clearance)
        for _ in range(4):
            drones, target = rng.uniform(-15, -8, (5, 2)), rng.uniform(2, 5, 2)
            offsets = ring_slot_offsets(cfg, drones, target, obstacles, np.ones(5, bool))
            np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), 1.9)
            angles = np.sort(np.degrees(np.arctan2(offsets[:, 1], offsets[:, 0])) % 360)
            np.testing.assert_allclose(np.diff(np.r_[angles, angles[0] + 360]), 72.0, atol=1e-6)  # one drone a slot
            start = outside(drones, grown)
            latest, _, _ = fastest_ring(start, target, rotations=MISSION_ROTATIONS, path_length=grown.path_length, **kin)
            arrivals = time_to_cover(np.diag(grown.path_length(start, target + offsets)), **kin)
            assert arrivals.max() == pytest.approx(latest)
            if not len(obstacles):  # no map: the kinematic ring bound's own ring
                assert latest == pytest.approx(fastest_ring(drones, target, rotations=MISSION_ROTATIONS, **kin)[0])


def test_absent_drones_get_no_slot_and_the_flying_ones_share_the_ring():
    offsets = ring_slot_offsets(EnvConfig(), np.array([[0.0, 0], [10, 0], [0, 10], [1e3, 1e3]]), np.array([5.0, 5]),
                                np.zeros((0, 2)), np.array([True, True, True, False]))
    np.testing.assert_array_equal(offsets[3], 0.0)
    np.testing.assert_allclose(np.linalg.norm(offsets[:3], axis=1), 1.9)


def test_state_and_proprio_end_with_the_offset_to_the_slot():
    env = make(observation="pixels", camera_size=(16, 16), neighbour_velocities=True)
    assert env.observation_space["state"].shape == (5, 26) and env.observation_space["proprio"].shape == (5, 10)
    obs, info = env.reset(seed=4)
    for _ in range(3):
        obs, *_, info = env.step(env.action_space.sample())
    slot = env.unwrapped.target_xy + env.unwrapped.slot_offsets
    want = (slot - info["positions"][:, :2]) / LOCAL_SCALE
    np.testing.assert_allclose(obs["state"][:, -2:], want, atol=1e-6)
    np.testing.assert_array_equal(obs["proprio"][:, -2:], obs["state"][:, -2:])
    np.testing.assert_array_equal(obs["proprio"][:, :8], obs["state"][:, :8])
    env.close()


def test_the_slots_keep_their_angle_round_a_moving_target():
    env = make(scenario="dynamic", observation="state")
    env.reset(seed=2)
    given, start = env.unwrapped.slot_offsets.copy(), env.unwrapped.target_xy.copy()
    for _ in range(40):
        env.step(np.zeros((5, 2), np.float32))
    assert np.linalg.norm(env.unwrapped.target_xy - start) > 0.5  # the target moved ...
    np.testing.assert_array_equal(env.unwrapped.slot_offsets, given)  # ... and the slots with it
    env.close()


def test_the_env_checker_passes_and_without_the_order_the_state_is_as_before():
    env = make(observation="state")
    from gymnasium.utils.env_checker import check_env

    check_env(env.unwrapped, skip_render_check=True)
    plain = gym.make(swarm_mj.ENV_ID, observation="state")
    a, _ = env.reset(seed=7)
    b, _ = plain.reset(seed=7)
    np.testing.assert_array_equal(a["state"][:, :-2], b["state"])
    env.close()
    plain.close()


def test_a_bad_value_is_one_clear_error():
    with pytest.raises(ValueError, match="mission_slots='yes'"):
        EnvConfig(mission_slots="yes")
    for clearance in (0.0, -1.0, float("nan"), "wide", True):
        with pytest.raises(ValueError, match=f"mission_clearance={clearance!r} is not allowed"):
            EnvConfig(mission_clearance=clearance)


def test_the_route_is_the_next_corner_of_the_planners_own_path_to_the_slot():
    from swarm_mj.baselines.planner import Planner

    env = make(mission_route=True, observation="pixels", camera_size=(16, 16), approach_range=(16.0, 21.0))
    assert env.observation_space["state"].shape == (5, 22) and env.observation_space["proprio"].shape == (5, 12)
    obs, _ = env.reset(seed=3)
    planner = Planner(env.unwrapped, replan_every=1)
    turned = 0
    for _ in range(120):
        action = planner.act()
        here = np.asarray(env.unwrapped.sim.positions)[:, :2]
        corners = np.array([path[1] for path in planner.paths])
        np.testing.assert_allclose(obs["state"][:, -2:], np.clip((corners - here) / LOCAL_SCALE, -5, 5), atol=1e-6)
        np.testing.assert_allclose(obs["state"][:, -4:-2], np.clip((planner.slots - here) / LOCAL_SCALE, -5, 5),
                                   atol=1e-6)
        turned += int((np.linalg.norm(corners - planner.slots, axis=1) > 1e-6).sum())
        obs, *_ = env.step(action)
    assert turned > 0  # some drone's straight line to its slot was blocked: its route turned at a corner
    np.testing.assert_array_equal(obs["proprio"][:, -4:], obs["state"][:, -4:])  # slot, then corner
    env.close()


def test_a_route_corner_is_the_slot_in_plain_sight_and_a_clear_leg_behind_an_obstacle():
    from swarm_mj.task.paths import clear_of

    cfg = EnvConfig()
    grown = mission_obstacles(cfg, np.array([[0.0, 0.0]]))
    drones, slots = np.array([[-10.0, 0.0], [-10.0, 8.0], [50.0, 50.0]]), np.array([[10.0, 0.0], [10.0, 8.0], [0, 0]])
    corners = route_corners(grown, drones, slots, np.array([True, True, False]))
    assert np.linalg.norm(corners[0] - slots[0]) > 5  # the cylinder stands on the line: the route turns first
    assert clear_of(drones[:1], corners[:1], grown.centres, grown.radius)[0, 0]
    np.testing.assert_array_equal(corners[1], slots[1])  # 8 m off the cylinder: the line is clear
    np.testing.assert_array_equal(corners[2], drones[2])  # absent: nothing planned


def test_a_wider_planned_clearance_turns_the_route_wider_of_the_obstacles():
    drones, slots, present = np.array([[-10.0, 0.0]]), np.array([[10.0, 0.0]]), np.array([True])
    corners = {}
    for clearance in (2.4, 3.4):
        cfg = EnvConfig(mission_clearance=clearance)
        grown = mission_obstacles(cfg, np.array([[0.0, 0.0]]))
        assert grown.radius == pytest.approx(cfg.obstacle_radius + clearance)
        corners[clearance] = route_corners(grown, drones, slots, present)[0]
        assert np.linalg.norm(corners[clearance]) >= grown.radius  # the corner keeps the clearance asked for
    assert np.linalg.norm(corners[3.4]) > np.linalg.norm(corners[2.4]) + 0.9  # a metre more: a metre wider


def test_the_env_plans_its_route_at_the_configured_clearance():
    cfg, turned = EnvConfig(), {}
    for clearance in (2.4, 3.4):
        env = make(mission_route=True, mission_clearance=clearance, approach_range=(16.0, 21.0))
        obs, _ = env.reset(seed=3)
        here = np.asarray(env.unwrapped.sim.positions)[:, :2]
        corner, slot = (here + obs["state"][:, k] * LOCAL_SCALE for k in (slice(-2, None), slice(-4, -2)))
        turns = np.linalg.norm(corner - slot, axis=1) > 1e-6  # drones whose straight line to the slot is blocked
        centres = np.asarray(env.unwrapped.obstacle_xy)[:, :2]
        nearest = np.linalg.norm(corner[turns, None] - centres[None], axis=-1).min(1)
        assert turns.any() and (nearest >= cfg.obstacle_radius + clearance - 1e-6).all()
        turned[clearance] = nearest.mean()
        env.close()
    assert turned[3.4] > turned[2.4] + 0.9


def test_a_route_round_the_depth_map_is_the_mapped_planners_own_corner():
    from swarm_mj.baselines.planner import MappedPlanner, camera_env

    env = gym.make(swarm_mj.ENV_ID, **(camera_env("static", mission_slots=True) | dict(mission_route=True,
                                                                                      route_map="depth")))
    obs, _ = env.reset(seed=3)
    planner, mapped = MappedPlanner(env.unwrapped, replan_every=1), []
    for _ in range(80):
        action = planner.act(obs)
        here = np.asarray(env.unwrapped.sim.positions)[:, :2]
        corners = np.array([path[1] for path in planner.paths])
        np.testing.assert_allclose(obs["proprio"][:, -2:], np.clip((corners - here) / LOCAL_SCALE, -5, 5), atol=1e-6)
        mapped.append(len(env.unwrapped.batch.depth_maps[0].centres))
        obs, *_ = env.step(action)
    assert 0 < mapped[0] < mapped[-1] == len(env.unwrapped.obstacle_xy)  # mapped as the swarm flew in
    env.reset(seed=4)
    assert len(env.unwrapped.batch.depth_maps[0].centres) <= mapped[0] + 2  # a new episode's map starts afresh
    env.close()


def test_a_route_without_the_slots_is_one_clear_error():
    with pytest.raises(ValueError, match="mission_route=True is not allowed without mission_slots=True"):
        EnvConfig(mission_route=True)
    with pytest.raises(ValueError, match="mission_route='yes'"):
        EnvConfig(mission_slots=True, mission_route="yes")
    with pytest.raises(ValueError, match="route_map='depth' is not allowed with observation='state'"):
        EnvConfig(mission_slots=True, mission_route=True, route_map="depth", observation="state")
    with pytest.raises(ValueError, match="route_map='sketch'"):
        EnvConfig(route_map="sketch")


def test_next_corners_are_each_paths_second_point_for_many_drones_at_once():
    grown = GrownObstacles(np.array([[-4.0, -3.0], [2.0, -6.0], [-8.0, 4.0]]), 3.4)
    rng = np.random.default_rng(1)
    starts, goals = outside(rng.uniform(-16, 8, (40, 2)), grown), rng.uniform(-16, 8, (40, 2))
    want = np.array([grown.path(s, g)[1] for s, g in zip(starts, goals)])
    np.testing.assert_array_equal(grown.next_corners(starts, goals), want)
    assert (np.linalg.norm(want - goals, axis=1) > 1e-9).sum() >= 5  # some routes turn first, some fly straight
    np.testing.assert_array_equal(GrownObstacles(np.zeros((0, 2)), 3.4).next_corners(starts, goals), goals)
