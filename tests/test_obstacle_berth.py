"""The depth shield's obstacle berth (`evaluate.py --depth-shield M --obstacle-berth B`): a column that shows a
pillar is told from a neighbour's hull or the target, only pillars get the wider berth, drones flown at the
obstacles stop that far off, and a berth without the shield or not a positive distance is refused by name."""

import numpy as np
import pytest

from swarm_mj.config import EnvConfig
from swarm_mj.depth_shield import CAMERA_AHEAD, DepthShield, DepthShielded, pillars, shielded
from swarm_mj.eval_cli import main as evaluate_main
from swarm_mj.evaluate import EpisodeSpec, make_env, run_episode
from swarm_mj.metrics import collision_counts
from test_depth_shield import AHEAD, POLICY, RING_ENV, SHIELD, FlyAtTheNearestObstacle

BERTH = DepthShield.for_env(EnvConfig(**RING_ENV), 0.3, obstacle_margin=1.5)


def strip(byte: int, rows: slice, column: int = AHEAD) -> np.ndarray:
    depth = np.full((1, 40, 120), 255, np.uint8)
    depth[0, rows, column] = byte
    return depth


def test_a_column_is_a_pillar_when_the_same_surface_stands_high_above_the_cameras():
    """At 2.5 m a pillar from the top row down to the horizon band is one; a hull seen only in the band, or a
    surface high up at another range than the band's, is not."""
    def pillar(depth):
        band = depth[:, BERTH.rows].min(axis=1) * (BERTH.depth_max / 255.0)
        return bool(pillars(BERTH, depth, band)[0, AHEAD])

    assert pillar(strip(64, slice(0, 22)))
    assert not pillar(strip(64, slice(17, 23)))  # a hull: about 0.25 m above and below the cameras
    far_above = strip(64, slice(17, 23))
    far_above[0, :10, AHEAD] = 128  # something else, 5 m out, high up
    assert not pillar(far_above)


def test_in_flight_the_pillars_are_the_obstacles_and_not_the_neighbours():
    """Drones flown at the obstacles: every column read as a pillar within 4 m shows an obstacle (it is no nearer
    than the nearest obstacle's surface, allowing for the bytes and the ray's angle), and with no obstacles in
    the field no column is one, though the neighbours are 2.5 m off."""
    seen = 0
    for obstacles, seed in ((4, 5), (0, 3)):
        env = make_env({**RING_ENV, "max_steps": 60, "num_obstacles": obstacles})
        try:
            obs, info = env.reset(seed=seed)
            for _ in range(60):
                depth = np.asarray(obs["depth"])
                band = depth[:, BERTH.rows].min(axis=1)
                along_axis = band * (BERTH.depth_max / 255.0)
                distance = along_axis / BERTH.cos + CAMERA_AHEAD * BERTH.cos
                near = pillars(BERTH, depth, along_axis) & (band < 255) & (distance < 4.0)
                if obstacles == 0:
                    assert not near.any()
                else:
                    xy = np.asarray(info["positions"])[:, :2]
                    gaps = np.linalg.norm(xy[:, None] - env.unwrapped.obstacle_xy[None], axis=-1)
                    clearance = gaps.min(axis=1) - env.unwrapped.config.obstacle_radius
                    for i in np.nonzero(near.any(axis=1))[0]:
                        assert distance[i][near[i]].min() > clearance[i] - 0.6
                    seen += int(near.sum())
                obs, _, terminated, truncated, info = env.step(FlyAtTheNearestObstacle().act(obs))
                if terminated or truncated:
                    break
        finally:
            env.close()
    assert seen > 100  # the drones did see the obstacles they flew at


@pytest.mark.parametrize(("byte", "rows", "brakes"), [
    (45, slice(0, 22), True),  # a pillar 1.78 m from the hull, closing at 1 m/s: 0.25 + 0.2 + 1.5 m are needed
    (60, slice(0, 22), False),  # a pillar 2.37 m off: room to stop the berth's way short of it
    (45, slice(17, 23), False),  # a hull 1.78 m off: the shield's own 0.3 m is kept
])
def test_only_a_pillar_gets_the_wider_berth(byte, rows, brakes):
    action = np.array([[0.7, 0.3]], np.float32)
    velocity = np.array([[1.0 / np.cos(BERTH.bearing[AHEAD]), 0.0]])  # closing at 1 m/s along the ray
    out = shielded(BERTH, action, velocity, np.zeros(1), strip(byte, rows))
    assert (out != action).any() == brakes
    # The shield without a berth leaves all three alone: its 0.3 m is far less than is left.
    np.testing.assert_array_equal(shielded(SHIELD, action, velocity, np.zeros(1), strip(byte, rows)), action)


def test_drones_flown_at_the_obstacles_stop_about_the_berth_away():
    """Rammed at the nearest obstacle for 7.5 s, the drones behind a 1.5 m berth keep over 1.2 m between hull and
    every obstacle surface and none crashes, where behind the shield's 0.3 m alone they come within half a metre."""
    env = make_env({**RING_ENV, "max_steps": 150})
    nearest = {}
    try:
        for name, shield in (("shield", SHIELD), ("berth", BERTH)):
            runs = [run_episode(env, DepthShielded(FlyAtTheNearestObstacle(), shield), EpisodeSpec(seed, None, "ram"))
                    for seed in (5, 6)]
            crashes = sum(sum(collision_counts(r["crash_kind"]).values()) for r in runs)
            nearest[name] = crashes, min(float(np.min(r["obstacle_clearance"])) for r in runs)
    finally:
        env.close()
    assert nearest["shield"][1] < 0.25 + 0.5  # (and here one drone of ten hit its obstacle)
    crashes, clearance = nearest["berth"]
    assert crashes == 0 and clearance > 0.25 + 1.2


def test_a_berth_without_the_shield_or_not_a_positive_distance_is_refused_by_name(tmp_path, capsys):
    out = str(tmp_path / "e")
    assert evaluate_main([POLICY, "--obstacle-berth", "1.5", "--episodes", "1", "--out", out]) == 2
    assert "--obstacle-berth 1.5 needs --depth-shield" in capsys.readouterr().err
    assert evaluate_main([POLICY, "--depth-shield", "0.3", "--obstacle-berth", "-2", "--episodes", "1", "--out", out]) == 2
    assert "--obstacle-berth -2.0 is not valid; it must be a positive number of metres" in capsys.readouterr().err
    with pytest.raises(ValueError, match="depth shield obstacle margin=0 is not allowed"):
        DepthShield.for_env(EnvConfig(**RING_ENV), 0.3, obstacle_margin=0)
    assert not (tmp_path / "e").exists()


def test_the_exported_graph_keeps_the_berth_as_evaluation_does(tmp_path, capsys):
    """Numpy and torch agree on pillars; the graph with a 1.5 m berth matches evaluation's action at a pillar
    between the two margins' stopping points, where it brakes and the shield alone does not."""
    import torch

    from swarm_mj.export import export, load_agent, pillar_ahead, real_observation, reference_action, with_heading
    from swarm_mj.export import main as export_main
    from test_export import onnx_actions

    report = export(POLICY, tmp_path / "berth.onnx", depth_shield_margin=0.3, obstacle_berth=1.5)
    assert "obstacle berth 1.5 m (checked at a pillar ahead too)" in report
    ckpt, agent = load_agent(POLICY)
    obs = with_heading(real_observation(ckpt))
    pillar = pillar_ahead(obs, BERTH)
    np.testing.assert_allclose(onnx_actions(tmp_path / "berth.onnx", pillar), reference_action(agent, pillar, None, BERTH),
                               atol=1e-4)
    braking = onnx_actions(tmp_path / "berth.onnx", pillar)
    along = braking[:, 0] * np.cos(obs["heading"]) + braking[:, 1] * np.sin(obs["heading"])
    assert (along < -0.9).all()
    np.testing.assert_allclose(reference_action(agent, pillar, None, SHIELD), agent.act(pillar, eval_mode=True))
    band = pillar["depth"][:, BERTH.rows].min(axis=1) * (BERTH.depth_max / 255.0)
    as_tensor = pillars(BERTH, torch.as_tensor(pillar["depth"]), torch.as_tensor(band, dtype=torch.float32), xp=torch)
    np.testing.assert_array_equal(as_tensor.numpy(), pillars(BERTH, pillar["depth"], band))
    assert export_main([POLICY, str(tmp_path / "c.onnx"), "--obstacle-berth", "1.5"]) == 2
    assert "--obstacle-berth 1.5 needs --depth-shield" in capsys.readouterr().err
    assert not (tmp_path / "c.onnx").exists()
