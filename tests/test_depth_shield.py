"""The depth cameras' braking shield (swarm_mj.depth_shield): each strip column looks where the shield thinks it
does, it brakes exactly the drones that could not stop short of what their depth images show, it tracks the
heading the flight controller sets, drones flown at the obstacles stop short behind it, and evaluate.py refuses
a bad margin or a policy without depth cameras, by name."""

import json
from pathlib import Path

import numpy as np
import pytest

from swarm_mj.baselines.apf import APFController
from swarm_mj.config import EnvConfig
from swarm_mj.depth_shield import DepthShield, DepthShielded, HeadingTracker, brake_rays, shielded
from swarm_mj.eval_cli import main as evaluate_main
from swarm_mj.evaluate import EpisodeSpec, make_env, run_episode
from swarm_mj.metrics import collision_counts
from swarm_mj.training.presets import RING

RING_ENV = {"observation": "pixels", "dynamics": "quadrotor", "visible_hulls": True, **RING}
SHIELD = DepthShield.for_env(EnvConfig(**RING_ENV), 0.3)
POLICY = str(Path(__file__).resolve().parents[1] / "results" / "pixels_preset_seed0.pt")  # camera-only
AHEAD = 60  # the strip column whose ray points 2.5 degrees right of the heading (the centre camera's middle)


def wrapped(angle):
    return np.abs(np.angle(np.exp(1j * np.asarray(angle))))


def test_each_strip_column_looks_along_its_bearing():
    """The nearest column of every drone's horizon band points at a neighbour 2.5 m away and reads its hull's
    distance (at the start every drone has one or two neighbours 2.5 m away, and nothing else near)."""
    env = make_env({**RING_ENV, "num_obstacles": 0})
    try:
        obs, info = env.reset(seed=3)
        yaw = env.unwrapped.sim.yaw
    finally:
        env.close()
    xy = np.asarray(info["positions"])[:, :2]
    along_axis = obs["depth"][:, SHIELD.rows].min(axis=1) * 10.0 / 255.0
    distance = along_axis / SHIELD.cos + 0.26 * SHIELD.cos  # as the shield reads it, from the drone's centre
    for i in range(len(xy)):
        others = np.delete(xy, i, axis=0) - xy[i]
        near = others[np.hypot(*others.T) < 2.6]
        column = distance[i].argmin()
        off = wrapped(SHIELD.bearing[column] - (np.arctan2(near[:, 1], near[:, 0]) - yaw[i]))
        assert off.min() < np.radians(8), (i, column)
        assert abs(distance[i, column] - (2.5 - 0.25)) < 0.1
    assert SHIELD.rows == slice(18, 22)  # 40 rows over 120 degrees at 2 m: the rows that see no floor within 10 m


def depth_with(byte: int, column: int = AHEAD, row: int = 20) -> np.ndarray:
    depth = np.full((1, 40, 120), 255, np.uint8)
    depth[0, row, column] = byte
    return depth


def metres(byte: int) -> float:
    return byte * 10.0 / 255.0


@pytest.mark.parametrize(("velocity", "heading", "byte", "row", "brakes"), [
    ((2.0, 0.0), 0.0, 31, 20, True),  # 1.2 m ahead at 2 m/s: 1.0 m to stop + 0.4 m late + 0.3 m, 1.23 m left
    ((2.0, 0.0), 0.0, 64, 20, False),  # 2.5 m ahead: room to stop
    ((-2.0, 0.0), 0.0, 31, 20, False),  # flying away from it
    ((2.0, 0.0), np.pi, 31, 20, False),  # turned round, the surface is behind while it flies on
    ((-2.0, 0.0), np.pi, 31, 20, True),  # ... and ahead once it flies the other way
    ((0.0, 0.5), 0.0, 3, 20, False),  # 0.15 m ahead but sliding past it, not closing: the shield leaves it be
    ((2.0, 0.0), 0.0, 31, 30, False),  # seen below the horizon band: the floor's rows are not read
    ((2.0, 0.0), 0.0, 0, 20, False),  # 0: the cameras are off (a crashed drone)
])
def test_it_brakes_exactly_the_drones_that_could_not_stop_short(velocity, heading, byte, row, brakes):
    action = np.array([[0.7, 0.3]], np.float32)
    out = shielded(SHIELD, action, np.array([velocity]), np.array([heading]), depth_with(byte, row=row))
    if not brakes:
        np.testing.assert_array_equal(out, action)
        return
    ray = heading + SHIELD.bearing[AHEAD]
    u = np.array([np.cos(ray), np.sin(ray)])
    across = action[0] - (action[0] @ u) * u
    np.testing.assert_allclose(out[0], np.clip(across - u, -1, 1), atol=1e-6)
    assert out[0] @ u < 0  # it brakes away from the surface


def test_the_stopping_rule_is_the_one_documented():
    """Brakes at 2 m/s once the gap to the hull is under 1.0 + 0.4 + 0.3 m, and not a byte before."""
    gap = [metres(b) / SHIELD.cos[AHEAD] + 0.26 * SHIELD.cos[AHEAD] - 0.25 for b in range(256)]
    need = lambda v: v * v / 4.0 + v * 0.2 + 0.3  # noqa: E731  a_max 2 m/s^2, 4 steps of 0.05 s
    speed = 2.0 / np.cos(SHIELD.bearing[AHEAD])  # so that it closes at exactly 2 m/s along the ray
    for byte in range(1, 255):
        out = shielded(SHIELD, np.zeros((1, 2), np.float32), np.array([[speed, 0.0]]), np.zeros(1), depth_with(byte))
        assert (out != 0).any() == (gap[byte] < need(2.0)), byte


@pytest.mark.parametrize(("dynamics", "p95", "worst"), [("quadrotor", 1.0, 3.0), ("point_mass", 0.01, 0.01)])
def test_the_heading_tracker_follows_the_yaw_the_dynamics_set(dynamics, p95, worst):
    env = make_env({**RING_ENV, "dynamics": dynamics, "max_steps": 200})
    try:
        obs, _ = env.reset(seed=11)
        apf, tracker, errors = APFController(env.unwrapped), HeadingTracker(2.0, 0.05, 0.0125, dynamics), []
        for _ in range(200):
            _, heading = tracker.update(obs["proprio"])
            errors.append(wrapped(heading - env.unwrapped.sim.yaw))
            obs, _, terminated, truncated, _ = env.step(apf.act(obs))
            if terminated or truncated:
                break
    finally:
        env.close()
    errors = np.concatenate(errors)
    assert np.percentile(errors, 95) < np.radians(p95) and errors.max() < np.radians(worst)


class FlyAtTheNearestObstacle:
    """Full acceleration toward the nearest obstacle (from the privileged state), whatever the cameras see."""

    def act(self, obs, eval_mode=True):
        toward = obs["state"][:, 8:10]
        return (toward / np.linalg.norm(toward, axis=1, keepdims=True)).astype(np.float32)


def test_drones_flown_at_the_obstacles_stop_short_behind_the_shield():
    """Bare, every drone of three layouts crashes (into its obstacle or a neighbour on the way); behind the shield
    at most one of the fifteen does. A braking rule on 4-step-old images is not a guarantee."""
    env = make_env({**RING_ENV, "max_steps": 150})
    bare, behind = {}, {}
    try:
        for seed in (5, 6, 7):
            episode = EpisodeSpec(seed, None, "ram")
            bare[seed] = collision_counts(run_episode(env, FlyAtTheNearestObstacle(), episode)["crash_kind"])
            shielded_run = run_episode(env, DepthShielded(FlyAtTheNearestObstacle(), SHIELD), episode)
            behind[seed] = collision_counts(shielded_run["crash_kind"])
            assert len(shielded_run["crashed"]) == 150  # it flew the whole episode
    finally:
        env.close()
    assert sum(sum(c.values()) for c in bare.values()) == 15
    assert sum(sum(c.values()) for c in behind.values()) <= 1


@pytest.mark.parametrize("margin", ["0", "-1", "nan", "inf"])
def test_a_margin_that_is_not_a_positive_distance_is_refused_by_name(margin, tmp_path, capsys):
    args = [POLICY, "--depth-shield", margin, "--episodes", "1", "--out", str(tmp_path / "e")]
    assert evaluate_main(args) == 2
    assert f"--depth-shield {float(margin)} is not valid; it must be a positive number of metres" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


def test_a_policy_without_depth_cameras_or_hulls_in_them_is_refused_by_name(tmp_path, capsys):
    assert evaluate_main(["apf", "--depth-shield", "0.3", "--episodes", "1", "--out", str(tmp_path / "e")]) == 2
    assert "--depth-shield cannot fly apf: it reads 'state', not the depth cameras" in capsys.readouterr().err
    airframes = str(Path(POLICY).with_name("sac_pixels_ring_aux_336k.pt"))  # cameras that draw the airframe only
    assert evaluate_main([airframes, "--depth-shield", "0.3", "--episodes", "1", "--out", str(tmp_path / "e")]) == 2
    assert "draw the drones as airframes, not as their hulls (visible_hulls)" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


def test_evaluate_names_the_shielded_policy_and_records_the_margin(tmp_path):
    out = tmp_path / "eval"
    assert evaluate_main([POLICY, "--depth-shield", "0.3", "--geofence", "0.5",
                          "--episodes", "1", "--max-steps", "5", "--out", str(out), "--no-progress"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["meta"]["depth_shield"] == 0.3
    assert [r["policy"] for r in report["results"]] == ["sac:pixels_preset_seed0+depth-shield+geofence"]


def test_numpy_and_torch_shield_alike():
    import torch

    rng = np.random.default_rng(0)
    action = rng.uniform(-1, 1, (400, 2)).astype(np.float32)
    velocity, heading = rng.uniform(-2, 2, (400, 2)), rng.uniform(-4, 4, 400)
    depth = np.full((400, 40, 120), 255, np.uint8)
    near = rng.random(depth.shape) < 0.002
    depth[near] = rng.integers(1, 120, near.sum())
    from_numpy = shielded(SHIELD, action, velocity, heading, depth)
    from_torch = shielded(SHIELD, torch.as_tensor(action), torch.as_tensor(velocity, dtype=torch.float32),
                          torch.as_tensor(heading, dtype=torch.float32), torch.as_tensor(depth), xp=torch).numpy()
    assert 20 < (from_numpy != action).any(axis=1).sum() < 380  # a sample with drones braking and not
    np.testing.assert_allclose(from_torch, from_numpy, atol=1e-5)
    braking, u = brake_rays(SHIELD, velocity, heading, depth)  # what bench/shield_brakes.py records
    np.testing.assert_array_equal(braking, (from_numpy != action).any(axis=1))
    assert (np.einsum("ij,ij->i", from_numpy, u)[braking] < 0).all()  # each braked drone brakes along its own ray


def test_the_exported_graph_shields_as_evaluation_does(tmp_path):
    from swarm_mj.export import export, load_agent, real_observation, reference_action, surface_ahead, with_heading
    from test_export import onnx_actions

    report = export(POLICY, tmp_path / "shielded.onnx", depth_shield_margin=0.3)
    assert "heading float[drones]" in report and "depth shield 0.3 m (checked at a surface ahead too)" in report
    ckpt, agent = load_agent(POLICY)
    obs = with_heading(real_observation(ckpt))
    ahead = surface_ahead(obs, SHIELD)
    for o in (obs, ahead):
        np.testing.assert_allclose(onnx_actions(tmp_path / "shielded.onnx", o), reference_action(agent, o, None, SHIELD),
                                   atol=1e-4)
    braking = onnx_actions(tmp_path / "shielded.onnx", ahead)
    along = braking[:, 0] * np.cos(obs["heading"]) + braking[:, 1] * np.sin(obs["heading"])
    assert (along < -0.9).all()  # every drone brakes away from the surface ahead of it


def test_export_refuses_a_shield_for_a_policy_without_depth_cameras_or_a_bad_margin(tmp_path, capsys):
    from swarm_mj.export import main as export_main
    from test_export import STATE_ENV, saved_agent

    saved_agent(tmp_path / "state.pt", STATE_ENV)
    assert export_main([str(tmp_path / "state.pt"), str(tmp_path / "a.onnx"), "--depth-shield", "0.3"]) == 2
    assert "--depth-shield cannot fly" in capsys.readouterr().err
    assert export_main([POLICY, str(tmp_path / "b.onnx"), "--depth-shield", "-1"]) == 2
    assert "depth shield margin=-1.0 is not allowed" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.pt"]
