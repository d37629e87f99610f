"""Reset layouts, target trajectories and observations: pure task logic, no physics."""

import numpy as np
import pytest

from swarm_mj.config import LAYOUTS, EnvConfig
from swarm_mj.task import layouts, target_motion
from swarm_mj.task.observations import LOCAL_SCALE, OBS_LIMIT, state_observation
from swarm_mj.task.success import RoundUpTracker

CFG = EnvConfig()


def _between(layout) -> bool:
    """Some obstacle lies in the corridor from the swarm centre to the target."""
    a, b = layout.drones.mean(axis=0), layout.target
    ab = b - a
    t = np.clip(((layout.obstacles - a) @ ab) / (ab @ ab), 0, 1)
    off = np.linalg.norm(layout.obstacles - (a + t[:, None] * ab), axis=1)
    return bool((off < 4.0).any())


@pytest.mark.parametrize("name", LAYOUTS)
def test_fixed_layouts_put_target_on_their_side_with_obstacles_between(name):
    lay = layouts.fixed_layout(name, CFG)
    d = lay.target - lay.drones.mean(axis=0)
    direction = {"up": (0, 1), "down": (0, -1), "left": (-1, 0), "right": (1, 0)}[name]
    assert np.dot(d / np.linalg.norm(d), direction) > 0.99
    assert _between(lay)


def test_random_layouts_are_valid_and_seeded():
    for seed in range(30):
        lay = layouts.random_layout(np.random.default_rng(seed), CFG)
        layouts.validate_layout(lay, CFG)
        assert lay.obstacles.shape == (4, 2) and _between(lay)
        clear = np.linalg.norm(lay.obstacles - lay.target, axis=1) - CFG.obstacle_radius
        assert clear.min() >= CFG.d_goal + layouts.TARGET_KEEPOUT - 1e-9
    a = layouts.random_layout(np.random.default_rng(5), CFG)
    b = layouts.random_layout(np.random.default_rng(5), CFG)
    np.testing.assert_array_equal(a.obstacles, b.obstacles)


@pytest.mark.parametrize("count", [0, 2, 6, 8, 12])
def test_random_layouts_hold_any_allowed_number_of_obstacles(count):
    """The corridor takes four; more scatter over the region under the same clearances. Up to four, the
    layouts are those of four with the first `count` drawn (the same random draws)."""
    cfg = EnvConfig(num_obstacles=count)
    for seed in range(10):
        lay = layouts.random_layout(np.random.default_rng(seed), cfg)
        layouts.validate_layout(lay, cfg)
        assert lay.obstacles.shape == (count, 2)
        if count:
            centres = np.linalg.norm(lay.obstacles[:, None] - lay.obstacles[None], axis=-1) + 1e3 * np.eye(count)
            assert centres.min() >= 2 * cfg.obstacle_radius + layouts.OBSTACLE_GAP - 1e-9
        if count >= 4:
            four = layouts.random_layout(np.random.default_rng(seed), CFG)
            np.testing.assert_array_equal(lay.obstacles[:4], four.obstacles)


def test_a_wider_approach_range_keeps_layouts_valid_and_spans_it():
    cfg = EnvConfig(approach_range=(4.0, 21.0))
    dist = []
    for seed in range(60):
        lay = layouts.random_layout(np.random.default_rng(seed), cfg)
        layouts.validate_layout(lay, cfg)
        assert lay.obstacles.shape == (4, 2)
        clear = np.linalg.norm(lay.obstacles - lay.target, axis=1) - cfg.obstacle_radius
        assert clear.min() >= cfg.d_goal + layouts.TARGET_KEEPOUT - 1e-9
        dist.append(np.linalg.norm(lay.target - lay.drones.mean(axis=0)))
    dist = np.array(dist)
    assert dist.min() >= 4.0 - 1e-9 and dist.max() <= 21.0 + 1e-9
    assert (dist < 10).mean() > 0.2 and (dist > 16).mean() > 0.2  # near starts are not rejected away
    for bad in ((1.0, 5.0), (9.0, 8.0), (5.0, 40.0), "far"):
        with pytest.raises(ValueError, match="approach_range"):
            EnvConfig(approach_range=bad)


def test_options_place_everything_exactly():
    opts = {"drones": [[-10, -10], [-8, -10], [-6, -10], [-4, -10], [-2, -10]],
            "obstacles": [[-5, -5], [0, 0], [5, 5], [-15, 5]], "target": [-5, 3]}
    lay = layouts.layout_from_options(opts, np.random.default_rng(0), CFG)
    np.testing.assert_array_equal(lay.drones, opts["drones"])
    np.testing.assert_array_equal(lay.obstacles, opts["obstacles"])
    np.testing.assert_array_equal(lay.target, opts["target"])


@pytest.mark.parametrize("opts, message", [
    ({"layout": "diagonal"}, "layout='diagonal'"),
    ({"drones": [[0, 0]] * 5}, "overlap"),
    ({"target": [50, 0]}, "outside the region"),
    ({"obstacles": [[0, 0], [0.5, 0], [5, 5], [-15, 5]],
      "drones": [[-18, -18], [-15, -18], [-12, -18], [-9, -18], [-6, -18]]}, "obstacles 0 and 1 overlap"),
    ({"drones": [[0, 0], [1, 1]]}, "shape (5, 2)"),
    ({"target": [0, np.nan]}, "finite"),
])
def test_bad_reset_options_raise(opts, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        layouts.layout_from_options(opts, np.random.default_rng(0), CFG)


def test_drone_inside_obstacle_is_refused():
    opts = {"drones": [[0, 0], [3, 0], [6, 0], [9, 0], [-3, 0]], "obstacles": [[0, 1.1], [-10, -10], [-15, 5], [5, -15]]}
    with pytest.raises(ValueError, match="drone 0 overlaps obstacle 0"):
        layouts.layout_from_options(opts, np.random.default_rng(0), CFG)


@pytest.mark.parametrize("kind", ["line", "circle", "figure8"])
def test_known_trajectories_start_at_zero_and_move_slower_than_drones(kind):
    t = np.arange(0, 30, 0.05)
    p = target_motion.trajectory_offset(kind, t, CFG.target_speed)
    np.testing.assert_allclose(p[0], [0, 0], atol=1e-12)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / 0.05
    assert speed.max() <= CFG.target_speed * 1.01 < CFG.v_max
    assert speed.mean() > 0.3 * CFG.target_speed


def test_evasive_target_flees_nearest_drone_and_stops_when_surrounded():
    target = np.array([0.0, 0.0])
    v = target_motion.evasive_velocity(target, np.array([[-1.0, 0.0]]), np.array([True]), np.zeros((0, 2)), CFG)
    assert v[0] > 0 and abs(v[1]) < 1e-9 and np.linalg.norm(v) <= CFG.evasive_speed + 1e-9
    ring = 1.5 * np.stack([np.cos(np.arange(5) * 2 * np.pi / 5), np.sin(np.arange(5) * 2 * np.pi / 5)], axis=1)
    v = target_motion.evasive_velocity(target, ring, np.ones(5, bool), np.zeros((0, 2)), CFG)
    assert np.linalg.norm(v) < 1e-6


def test_state_observation_layout_and_scales():
    drones = np.array([[-5.0, -5.0], [-2.0, -5.0]])
    vel = np.array([[1.0, 0.0], [0.0, -2.0]])
    obs = state_observation(EnvConfig(num_drones=2, num_obstacles=1), drones, vel, np.array([10.0, -5.0]), np.array([0.5, 0.0]),
                            np.array([[-5.0, -3.0]]))
    assert obs.shape == (2, 18) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[0, :8], [0.5, 0, 0, 0, 15 / LOCAL_SCALE, 0, 0.25, 0])
    np.testing.assert_allclose(obs[0, 8:10], [0, 2 / LOCAL_SCALE])
    np.testing.assert_allclose(obs[0, 10:12], [OBS_LIMIT, OBS_LIMIT])  # no second obstacle: far corner
    np.testing.assert_allclose(obs[0, 12:14], [3 / LOCAL_SCALE, 0])
    np.testing.assert_allclose(obs[1, 12:14], [-3 / LOCAL_SCALE, 0])
    np.testing.assert_allclose(obs[0, 14:18], OBS_LIMIT)


def test_neighbour_velocities_append_the_nearest_drones_relative_velocities():
    drones = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0]])
    vel = np.array([[1.0, 0.0], [0.0, -2.0], [-1.0, 1.0]])
    args = (drones, vel, np.array([5.0, 0.0]), np.zeros(2), np.zeros((0, 2)))
    plain = state_observation(EnvConfig(num_drones=3, num_obstacles=0), *args)
    obs = state_observation(EnvConfig(num_drones=3, num_obstacles=0, neighbour_velocities=True), *args)
    assert plain.shape == (3, 18) and obs.shape == (3, 24)
    np.testing.assert_array_equal(obs[:, :18], plain)  # the paper's 18 entries are unchanged
    v_max = EnvConfig().v_max
    # Drone 0: nearest is drone 1 (1 m), then drone 2 (3 m); no third neighbour reads as standing still.
    np.testing.assert_allclose(obs[0, 18:], np.array([-1.0, -2.0, -2.0, 1.0, 0.0, 0.0]) / v_max)
    # Drone 2: nearest is drone 0 (3 m), then drone 1 (3.16 m), then padding (drone 0 is not the padding).
    np.testing.assert_allclose(obs[2, 18:], np.array([2.0, -1.0, 1.0, -3.0, 0.0, 0.0]) / v_max)


def test_neighbour_scale_sets_the_units_of_the_neighbour_offsets_only():
    drones = np.array([[0.0, 0.0], [3.0, 0.0]])
    args = (drones, np.zeros((2, 2)), np.array([5.0, 0.0]), np.zeros(2), np.array([[0.0, 4.0]]))
    five = state_observation(EnvConfig(num_drones=2, num_obstacles=1), *args)
    two = state_observation(EnvConfig(num_drones=2, num_obstacles=1, neighbour_scale=2.0), *args)
    np.testing.assert_allclose(two[0, 12:14], [1.5, 0.0])  # 3 m on the 2 m scale
    np.testing.assert_array_equal(two[:, :12], five[:, :12])  # target and obstacles stay on 5 m
    np.testing.assert_array_equal(two[:, 14:], OBS_LIMIT)  # missing neighbours: still the far corner


@pytest.mark.parametrize("fovy, cameras", [(90.0, 1), (150.0, 1), (120.0, 3)])
def test_visible_neighbours_lists_only_drones_the_depth_camera_sees(fovy, cameras):
    """Drone 0 at the origin heading 30 degrees: its neighbours 44 and 46 degrees off the heading, abreast
    (90), behind, and ahead beyond depth_max (10 m); every drone heads the same way."""
    heading = np.radians(30.0)
    def at(distance, off_deg):
        angle = heading + np.radians(off_deg)
        return distance * np.array([np.cos(angle), np.sin(angle)])
    drones = np.array([[0.0, 0.0], at(3.0, 44), at(2.0, -46), at(1.5, 90), at(1.0, 180), at(11.0, 0)])
    yaw = np.full(6, heading)
    args = (drones, np.zeros((6, 2)), np.array([5.0, 0.0]), np.zeros(2), np.zeros((0, 2)))
    cfg = EnvConfig(num_drones=6, num_obstacles=0, camera_fovy_deg=fovy, num_cameras=cameras)
    everyone = state_observation(cfg, *args, yaw)
    seen = state_observation(cfg.replace(visible_neighbours=True), *args, yaw)
    # Without the flag: the 3 nearest, the one behind first.
    np.testing.assert_allclose(everyone[0, 12:18].reshape(3, 2),
                               np.array([at(1.0, 180), at(1.5, 90), at(2.0, -46)]) / LOCAL_SCALE, atol=1e-6)
    if cameras == 3:  # all around: only range hides, so the 3 nearest as without the flag
        expected = [at(1.0, 180) / LOCAL_SCALE, at(1.5, 90) / LOCAL_SCALE, at(2.0, -46) / LOCAL_SCALE]
    elif fovy == 90.0:  # half-width 45: only the 44 degree one, then padding
        expected = [at(3.0, 44) / LOCAL_SCALE, [OBS_LIMIT] * 2, [OBS_LIMIT] * 2]
    else:  # half-width 75: both 44 and 46, nearest first; abreast, behind and beyond 10 m stay hidden
        expected = [at(2.0, -46) / LOCAL_SCALE, at(3.0, 44) / LOCAL_SCALE, [OBS_LIMIT] * 2]
    np.testing.assert_allclose(seen[0, 12:18].reshape(3, 2), np.array(expected), atol=1e-6)
    np.testing.assert_array_equal(seen[:, :12], everyone[:, :12])  # nothing else changes


def test_round_up_needs_hold_steps_and_no_crash():
    tr = RoundUpTracker(d_goal=2.0, hold_steps=3)
    inside, none = np.full(5, 1.5), np.zeros(5, bool)
    assert [tr.update(inside, none) for _ in range(3)] == [False, False, True]
    tr.reset()
    tr.update(inside, none)
    tr.update(np.array([1.5, 1.5, 1.5, 1.5, 2.1]), none)  # one drone out: the hold restarts
    assert [tr.update(inside, none) for _ in range(3)] == [False, False, True]
    tr.reset()
    crashed = none.copy()
    crashed[0] = True
    tr.update(inside, crashed)
    assert not any(tr.update(inside, none) for _ in range(5))


def test_unknown_reset_option_warns_and_is_ignored():
    with pytest.warns(UserWarning, match="'speed'"):
        lay = layouts.layout_from_options({"speed": 3}, np.random.default_rng(0), CFG)
    layouts.validate_layout(lay, CFG)
