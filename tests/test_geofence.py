"""The braking geofence (swarm_mj.geofence): it brakes exactly the drones that could not stop inside the region,
keeps a policy that flies out in, is the same rule in numpy, torch and the exported ONNX graph, and refuses a
margin that is not a positive number of metres, by name."""

import numpy as np
import pytest
import torch

from swarm_mj.config import EnvConfig
from swarm_mj.eval_cli import main as evaluate_main
from swarm_mj.evaluate import EpisodeSpec, make_env, run_episode
from swarm_mj.export import export, onnx_session
from swarm_mj.geofence import Fence, Geofenced, fenced
from swarm_mj.metrics import collision_counts
from test_export import STATE_ENV, observations, onnx_actions, saved_agent

FENCE = Fence(half=15.0, v_max=2.0, a_max=2.0, margin=0.5)


def own(velocity_xy, position_xy) -> np.ndarray:
    """A drone's first four state entries: velocity / v_max, position from the centre / half."""
    return np.concatenate([np.asarray(velocity_xy) / FENCE.v_max, np.asarray(position_xy) / FENCE.half])[None]


@pytest.mark.parametrize(("velocity", "position", "expected"), [
    ((2.0, 0.0), (13.8, 0.0), (-1.0, 0.3)),  # 1.2 m to the +x edge; stopping from 2 m/s takes 1.0 + 0.5 m
    ((-2.0, 0.0), (-13.8, 0.0), (1.0, 0.3)),  # the same at the -x edge
    ((0.0, 1.5), (0.0, 14.0), (0.7, -1.0)),  # 1.0 m to the +y edge, 0.56 + 0.5 m needed: y brakes, x is kept
    ((2.0, 0.0), (13.4, 0.0), (0.7, 0.3)),  # 1.6 m left: room to stop, untouched
    ((-1.0, 0.0), (14.8, 0.0), (-1.0, 0.3)),  # inside the margin: pushed in, even flying in already
    ((0.0, 0.0), (0.0, 0.0), (0.7, 0.3)),  # the middle of the region
])
def test_it_brakes_exactly_the_drones_that_could_not_stop_inside(velocity, position, expected):
    action = np.array([[0.7, 0.3]], np.float32)
    np.testing.assert_allclose(fenced(FENCE, action, own(velocity, position)), [expected])


def test_numpy_and_torch_fence_alike():
    rng = np.random.default_rng(0)
    state = np.concatenate([rng.uniform(-1.1, 1.1, (500, 2)), rng.uniform(-1, 1, (500, 2))], axis=1).astype(np.float32)
    action = rng.uniform(-1, 1, (500, 2)).astype(np.float32)
    from_numpy = fenced(FENCE, action, state)
    from_torch = fenced(FENCE, torch.as_tensor(action), torch.as_tensor(state), xp=torch).numpy()
    assert (from_numpy != action).any(axis=1).sum() > 20  # the sample has drones near every edge
    np.testing.assert_allclose(from_torch, from_numpy)


class FlyEast:
    """Full acceleration along +x, whatever it sees: out of the region within the episode."""

    def act(self, obs, eval_mode=True):
        return np.tile(np.array([1.0, 0.0], np.float32), (len(obs["state"]), 1))


def test_a_policy_that_flies_out_stays_in_behind_the_fence():
    env = make_env({"observation": "state", "dynamics": "quadrotor", "num_drones": 3, "num_obstacles": 0,
                    "max_steps": 400})
    try:
        episode = EpisodeSpec(3, None, "east")
        bare = run_episode(env, FlyEast(), episode)
        behind = run_episode(env, Geofenced(FlyEast(), Fence.for_env(env.unwrapped.config, 0.5)), episode)
    finally:
        env.close()
    assert collision_counts(bare["crash_kind"])["region"] == 3  # every drone leaves the region
    assert collision_counts(behind["crash_kind"]) == {"obstacle": 0, "drone": 0, "floor": 0, "region": 0}
    half = EnvConfig().region_half
    assert np.abs(behind["positions"][..., 0] - EnvConfig().region_center).max() < half - 0.1


def test_the_exported_graph_fences_as_evaluation_does(tmp_path):
    agent = saved_agent(tmp_path / "policy.pt", STATE_ENV)
    report = export(tmp_path / "policy.pt", tmp_path / "fenced.onnx", geofence=0.5)
    assert report.endswith("geofence 0.5 m (checked at the edge too)")
    fence = Fence.for_env(EnvConfig(**STATE_ENV), 0.5)
    obs = observations(STATE_ENV, steps=0)[0]
    edge = obs["state"].copy()
    edge[:, 0], edge[:, 2] = 1.0, 0.99  # on the +x edge, flying out
    for state in (obs["state"], edge):
        expected = fenced(fence, agent.act({"state": state}, eval_mode=True), state)
        np.testing.assert_allclose(onnx_actions(tmp_path / "fenced.onnx", {"state": state}), expected, atol=1e-5)
    assert (onnx_actions(tmp_path / "fenced.onnx", {"state": edge})[:, 0] == -1.0).all()
    assert [i.name for i in onnx_session(tmp_path / "fenced.onnx").get_inputs()] == ["state"]


@pytest.mark.parametrize("margin", ["0", "-1", "nan", "inf"])
def test_a_margin_that_is_not_a_positive_distance_is_refused_by_name(margin, tmp_path, capsys):
    from swarm_mj.export import main as export_main

    assert evaluate_main(["apf", "--geofence", margin, "--episodes", "1", "--out", str(tmp_path / "e")]) == 2
    assert f"--geofence {float(margin)} is not valid; it must be a positive number of metres" in capsys.readouterr().err
    assert export_main([str(tmp_path / "missing.pt"), str(tmp_path / "a.onnx"), "--geofence", margin]) == 2
    assert "geofence margin=" in capsys.readouterr().err and list(tmp_path.iterdir()) == []


def test_evaluate_names_the_fenced_policy_and_records_the_margin(tmp_path):
    import json

    out = tmp_path / "eval"
    assert evaluate_main(["apf", "--geofence", "0.5", "--episodes", "1", "--max-steps", "5", "--out", str(out),
                          "--no-progress"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["meta"]["geofence"] == 0.5 and [r["policy"] for r in report["results"]] == ["apf+geofence"]
