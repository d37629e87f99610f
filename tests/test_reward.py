"""Each reward band against the paper's eq. (13)-(17), at and just past every band edge."""

import numpy as np
import pytest

from swarm_mj.task import geometry
from swarm_mj.task.reward import (TERM_NAMES, angle_reward, avoid_reward, formation_reward, goal_reward,
                                  reward_terms, speed_reward, total_reward)

EPS = 1e-6


@pytest.mark.parametrize("d, expected", [(14.0, 0.0), (28.0, -1.0), (2.0 + EPS, -(2.0 + EPS) / 14 + 1), (2.0, 100.0),
                                         (0.3, 100.0)])
def test_goal_reward_eq13(d, expected):
    assert goal_reward(np.array([d]))[0] == pytest.approx(expected)


@pytest.mark.parametrize("angle, expected", [(0.0, 0.0), (40.0, 0.0), (40.0 + EPS, -1.5), (70.0, -1.5), (70.0 + EPS, -3.0),
                                             (180.0, -3.0)])
def test_angle_reward_eq14_outside_capture(angle, expected):
    assert angle_reward(np.array([angle]), np.array([5.0]))[0] == expected


def test_angle_reward_off_inside_capture_radius():
    assert angle_reward(np.array([120.0]), np.array([1.9]))[0] == 0.0


@pytest.mark.parametrize("d, expected", [(0.0, -100.0), (1.2, -100.0), (1.2 + EPS, -30.0), (1.5, -30.0), (1.5 + EPS, -20.0),
                                         (2.2, -20.0), (2.2 + EPS, 0.0), (np.inf, 0.0)])
def test_avoid_reward_eq15(d, expected):
    assert avoid_reward(np.array([d]))[0] == expected


@pytest.mark.parametrize("d, expected", [(0.5, -50.0), (0.5 + EPS, -8.0), (1.3, -8.0), (1.3 + EPS, -4.0), (2.2, -4.0),
                                         (2.2 + EPS, 0.0), (np.inf, 0.0)])
def test_formation_reward_eq16(d, expected):
    assert formation_reward(np.array([d]))[0] == expected


@pytest.mark.parametrize("v, expected", [(0.0, 0.0), (1.8, 0.0), (1.8 + EPS, -2.0), (2.2, -2.0), (2.2 + EPS, -6.5), (5.0, -6.5)])
def test_speed_reward_eq17(v, expected):
    assert speed_reward(np.array([v]))[0] == expected


def test_total_is_sum_of_named_terms_eq11():
    rng = np.random.default_rng(0)
    n = 64
    terms = reward_terms(rng.uniform(0, 30, n), rng.uniform(0, 180, n), rng.uniform(0, 4, n), rng.uniform(0, 4, n),
                         rng.uniform(0, 3, n))
    assert tuple(terms) == TERM_NAMES
    manual = terms["goal"] + terms["angle"] + terms["avoid"] + terms["formation"] + terms["speed"]
    np.testing.assert_allclose(total_reward(terms), manual)


def test_geometry_clearance_is_to_cylinder_surface_and_neighbour_is_centre_to_centre():
    drones = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
    obstacles = np.array([[0.0, -2.5], [10.0, 10.0]])
    g = geometry.drone_geometry(drones, np.zeros((3, 2)), np.array([0.0, 1.0]), obstacles, 1.0)
    np.testing.assert_allclose(g["obstacle_clearance"], [1.5, np.hypot(3, 2.5) - 1, 5.5])
    np.testing.assert_allclose(g["neighbor_distance"], [3.0, 3.0, 4.0])
    np.testing.assert_allclose(g["distance_to_target"], [1.0, np.hypot(3, 1), 3.0])
    lone = geometry.drone_geometry(drones[:1], np.zeros((1, 2)), np.zeros(2), np.zeros((0, 2)), 1.0)
    assert lone["obstacle_clearance"][0] == np.inf and lone["neighbor_distance"][0] == np.inf


def test_geometry_of_a_batch_is_each_world_s_own():
    rng = np.random.default_rng(3)
    xy, vel, target, obstacles = (rng.normal(size=s) for s in ((4, 5, 2), (4, 5, 2), (4, 2), (4, 3, 2)))
    batch = geometry.drone_geometry(xy, vel, target, obstacles, 0.5)
    for w in range(4):
        one = geometry.drone_geometry(xy[w], vel[w], target[w], obstacles[w], 0.5)
        for name in geometry.GEOMETRY_TERMS:
            np.testing.assert_array_equal(batch[name][w], one[name])
    np.testing.assert_allclose(batch["speed"], np.linalg.norm(vel, axis=-1))


def test_heading_angle_toward_away_and_hovering():
    drones = np.zeros((3, 2))
    target = np.array([10.0, 0.0])
    vel = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    heading = geometry.drone_geometry(drones, vel, target, np.zeros((0, 2)), 1.0)["heading_deg"]
    np.testing.assert_allclose(heading, [0.0, 90.0, 180.0])
