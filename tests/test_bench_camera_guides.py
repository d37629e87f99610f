"""bench/camera_guides.py: the guides put round a trained policy (a route from the depth cameras' map, a push round
the ring) change what they say they change and nothing else."""

import os
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from camera_guides import TARGET, RingSpread, RouteGuided, main  # noqa: E402

from swarm_mj.baselines.planner import camera_env  # noqa: E402
from swarm_mj.config import EnvConfig  # noqa: E402
from swarm_mj.task.observations import LOCAL_SCALE  # noqa: E402
from swarm_mj.task.paths import GrownObstacles  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


class Recorder:
    """A policy that flies nothing and keeps the observation it was given."""

    def act(self, obs, eval_mode=True):
        self.seen = obs
        return np.full((len(obs["proprio"]), 2), 0.25, np.float32)


def route_guided(fly=False):
    cfg = EnvConfig(**camera_env("static"))
    guide = RouteGuided(Recorder(), cfg, 0.01, clearance=2.4, fly=fly)
    guide.map.sums, guide.map.weights = np.array([[-10.0, 0.0]]), np.ones(1)  # one obstacle mapped, at (-10, 0)
    return guide, cfg


def observation(cfg, position, target):
    """proprio of drones at rest at `position` (N, 2) facing a target at `target` (2,), and a blank depth strip."""
    proprio = np.zeros((len(position), 8), np.float32)
    proprio[:, 2:4] = (position - cfg.region_center) / cfg.region_half
    proprio[:, TARGET] = (target - position) / LOCAL_SCALE
    strip = (len(position), cfg.depth_hw[0], cfg.num_cameras * cfg.depth_hw[1])  # the cameras side by side
    return {"proprio": proprio, "depth": np.full(strip, 255, np.uint8)}


def test_a_drone_behind_a_mapped_obstacle_is_told_its_route_and_one_in_plain_sight_the_target():
    guide, cfg = route_guided()
    position, target = np.array([[-18.0, 0.0], [-18.0, 9.0]]), np.array([0.0, 0.0])
    obs = observation(cfg, position, target)
    guide.act(obs)
    told = guide.controller.seen["proprio"][:, TARGET] * LOCAL_SCALE
    path = GrownObstacles(np.array([[-10.0, 0.0]]), cfg.obstacle_radius + 2.4).path_length(position[:1], target[None])
    assert np.linalg.norm(told[0]) == pytest.approx(path[0, 0], rel=1e-3)  # as far along the route as the target
    assert abs(told[0, 1]) > 1.0  # round the obstacle, not through it
    np.testing.assert_allclose(told[1], target - position[1], atol=1e-4)  # in plain sight: the target's own offset
    np.testing.assert_array_equal(obs["proprio"], observation(cfg, position, target)["proprio"])  # not changed in place


def test_flying_the_route_replaces_only_the_blocked_drones_action():
    guide, cfg = route_guided(fly=True)
    position, target = np.array([[-18.0, 0.0], [-18.0, 9.0]]), np.array([0.0, 0.0])
    action = guide.act(observation(cfg, position, target))
    np.testing.assert_allclose(action[1], 0.25)  # the policy's own
    assert abs(action[0, 1]) > 0.5 and action[0, 0] > 0  # off round the obstacle, toward the target


def test_the_ring_push_spreads_near_drones_round_the_target_only():
    env = SimpleNamespace(sim=SimpleNamespace(positions=np.array([[1.8, 0.0, 2], [1.8, 0.4, 2], [9.0, 0.0, 2]])),
                          target_xy=np.zeros(2))
    push = RingSpread(Recorder(), env, near=2.6, spread=2.3, push=0.1).act({"proprio": np.zeros((3, 8))}) - 0.25
    radial = env.sim.positions[:, :2]
    np.testing.assert_allclose((push * radial).sum(1), 0.0, atol=1e-6)  # round the target, never in or out
    assert push[0, 1] < 0 < push[1, 1]  # the two near drones pushed apart
    np.testing.assert_allclose(push[2], 0.0)  # a drone far out untouched


def test_the_bench_flies_the_camera_policy_guided(one_torch_thread):
    out = main([str(ROOT / "results/pixels_targets.pt"), "--guide", "goal", "--episodes", "1", "--seed", "907790"])
    assert out["success_rate"] == 1.0 and out["min_obstacle_clearance"]["mean"] > 1.5


def test_the_true_heading_shield_brakes_by_the_drones_yaw_not_its_tracked_heading():
    from camera_guides import TrueHeadingShield

    from swarm_mj.depth_shield import DepthShield, DepthShielded, column_angles

    cfg = EnvConfig(**camera_env("static"))
    shield = DepthShield.for_env(cfg, 0.3)
    position = np.array([[-18.0, 0.0]])
    obs = observation(cfg, position, np.array([-30.0, 0.0]))  # the target behind: the tracker starts facing -x
    obs["proprio"][:, 0:2] = [1.0, 0.0]  # flying +x at v_max
    axis, local = column_angles(cfg)
    ahead = np.abs(axis + local) < np.radians(20)  # the columns looking along the heading
    obs["depth"][:, :, ahead] = 20  # a surface 0.8 m out along them
    env = SimpleNamespace(sim=SimpleNamespace(yaw=np.zeros(1)))  # the drone's true yaw: +x, toward that surface
    braked = TrueHeadingShield(Recorder(), shield, env).act(obs)
    tracked = DepthShielded(Recorder(), shield).act(obs)
    assert braked[0, 0] < 0  # full braking against its flight into the surface ahead
    np.testing.assert_allclose(tracked, 0.25)  # read as facing -x, the surface lies behind: no braking


def test_a_torque_limited_tracker_turns_to_a_flipped_reference_no_faster_than_its_cap():
    from heading_tracker import TorqueLimitedTracker

    from swarm_mj.depth_shield import HeadingTracker

    dt, substep, cap = 0.05, 0.0125, 27.8
    at_rest = np.zeros((1, 8))
    at_rest[0, 4] = 1.0  # the target ahead, along +x: each tracker starts facing it
    flying_back = at_rest.copy()
    flying_back[0, 0] = -0.5  # now flying -x: the yaw reference flips by 180 degrees
    turned = {}
    for tracker in (HeadingTracker(2.0, dt, substep), TorqueLimitedTracker(2.0, dt, substep, cap)):
        tracker.update(at_rest)
        tracker.update(flying_back)  # the reference flips
        turned[type(tracker).__name__] = abs(tracker.update(flying_back)[1][0])  # one step of turning toward it
    n = round(dt / substep)
    assert turned["TorqueLimitedTracker"] <= cap * substep**2 * n * (n + 1) / 2 + 1e-9  # the cap, step by step
    assert turned["HeadingTracker"] > 2 * turned["TorqueLimitedTracker"]  # the linear loop's 113 rad/s² at 180 degrees
