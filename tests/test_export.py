"""ONNX export of a trained actor: state and camera actors (SAC, DDPG) run under onnxruntime on real env
observations and act as the torch agent does in evaluation, on any number of drones; what is not
exportable is refused with exit code 2, one stderr line naming the file, and no file written."""

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import swarm_mj  # noqa: F401  (registers swarm_mj/RoundUp-v0)
from swarm_mj.export import EXPORTABLE, export, main, onnx_session
from swarm_mj.training.checkpoint import save_checkpoint
from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig
from swarm_mj.rl.ppo import PPOAgent, PPOConfig

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "results" / "sac_pixels_ring_aux_336k.pt"
STATE_ENV = {"observation": "state", "dynamics": "point_mass", "num_drones": 3, "num_obstacles": 2, "max_steps": 50}
# 40 x 40: the smallest image the encoder's strided convs accept.
PIXEL_ENV = STATE_ENV | {"observation": "pixels", "num_drones": 2, "num_obstacles": 1, "camera_size": (40, 40)}


def observations(env_kwargs: dict, steps: int = 4, seed: int = 1) -> list[dict[str, np.ndarray]]:
    """The reset observation and `steps` more under random actions: frames a drone really sees in flight."""
    env = gym.make("swarm_mj/RoundUp-v0", **env_kwargs)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    seen = [obs]
    for _ in range(steps):
        obs, *_ = env.step(env.action_space.sample())
        seen.append(obs)
    env.close()
    return seen


def saved_agent(path: Path, env_kwargs: dict, algo: str = "sac", agent_cls=OffPolicyAgent, cfg=None):
    """A fresh learner on the env's real spaces, saved as train.py saves one."""
    torch.manual_seed(0)
    env = gym.make("swarm_mj/RoundUp-v0", **env_kwargs)
    obs_space, act_space = env.observation_space, env.action_space
    env.close()
    agent = agent_cls(obs_space, act_space, cfg or OffPolicyConfig(algo=algo))
    save_checkpoint(path, algo=algo, env_kwargs=env_kwargs, obs_space=obs_space, act_space=act_space,
                    train_config={}, agent=agent.state_dict(), counters={"env_steps": 0})
    return agent


def onnx_actions(path: Path, obs: dict[str, np.ndarray]) -> np.ndarray:
    session = onnx_session(path)
    return session.run(["action"], {i.name: obs[i.name] for i in session.get_inputs()})[0]


def assert_acts_like_torch(path: Path, agent, seen: list[dict[str, np.ndarray]]) -> None:
    for obs in seen:
        action = onnx_actions(path, obs)
        assert action.shape == (len(next(iter(obs.values()))), 2) and action.dtype == np.float32
        np.testing.assert_allclose(action, agent.act(obs, eval_mode=True), rtol=0, atol=1e-5)


@pytest.fixture(scope="module")
def state_sac(tmp_path_factory):
    folder = tmp_path_factory.mktemp("state")
    agent = saved_agent(folder / "policy.pt", STATE_ENV)
    report = export(folder, folder / "actor.onnx")  # a run directory: its policy.pt
    return agent, folder / "actor.onnx", report


def test_state_sac_exports_and_acts_like_torch_in_flight(state_sac):
    agent, path, report = state_sac
    assert [(i.name, i.type, i.shape) for i in onnx_session(path).get_inputs()] == [("state", "tensor(float)",
                                                                                      ["drones", 18])]
    assert [o.name for o in onnx_session(path).get_outputs()] == ["action"]
    assert report.startswith(f"wrote {path}: inputs state float[drones, 18]; max |onnx - torch| = ")
    assert_acts_like_torch(path, agent, observations(STATE_ENV))


def test_one_file_runs_one_drone_and_five(state_sac):
    agent, path, _ = state_sac
    rows = np.concatenate([obs["state"] for obs in observations(STATE_ENV, steps=1)])  # 6 drone rows
    for n in (1, 5):
        assert_acts_like_torch(path, agent, [{"state": rows[:n]}])


def test_pixel_sac_takes_raw_uint8_images_and_acts_like_torch_in_flight(tmp_path):
    agent = saved_agent(tmp_path / "pixels.pt", PIXEL_ENV, cfg=OffPolicyConfig(aux_state_weight=1.0))
    export(tmp_path / "pixels.pt", tmp_path / "pixels.onnx")
    inputs = [(i.name, i.type, i.shape) for i in onnx_session(tmp_path / "pixels.onnx").get_inputs()]
    assert inputs == [("gray", "tensor(uint8)", ["drones", 40, 40]), ("depth", "tensor(uint8)", ["drones", 40, 40]),
                      ("proprio", "tensor(float)", ["drones", 8])]  # no privileged `state`
    seen = observations(PIXEL_ENV)
    assert not np.array_equal(seen[0]["depth"], seen[-1]["depth"])  # the drones moved: new frames
    assert_acts_like_torch(tmp_path / "pixels.onnx", agent, seen)


def test_ddpg_actor_exports(tmp_path):
    agent = saved_agent(tmp_path / "ddpg.pt", STATE_ENV, algo="ddpg")
    export(tmp_path / "ddpg.pt", tmp_path / "ddpg.onnx")
    assert_acts_like_torch(tmp_path / "ddpg.onnx", agent, observations(STATE_ENV, steps=2))


def refusal(tmp_path, capsys, source: Path, why: str) -> None:
    out = tmp_path / "out" / "actor.onnx"
    assert main([str(source), str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(source) in err and why in err and EXPORTABLE in err
    assert not out.parent.exists()


def test_a_ppo_checkpoint_is_refused(tmp_path, capsys):
    saved_agent(tmp_path / "ppo.pt", STATE_ENV, algo="ppo", agent_cls=PPOAgent, cfg=PPOConfig())
    refusal(tmp_path, capsys, tmp_path / "ppo.pt", "'ppo' policy")


def test_a_per_drone_pool_checkpoint_is_refused(tmp_path, capsys):
    agent = saved_agent(tmp_path / "one.pt", STATE_ENV)
    ckpt = torch.load(tmp_path / "one.pt", weights_only=True)
    torch.save(ckpt | {"agent": {"drones": [agent.state_dict()] * 3}}, tmp_path / "pool.pt")
    refusal(tmp_path, capsys, tmp_path / "pool.pt", "one learner per drone")


def test_a_file_that_is_not_a_checkpoint_is_refused(tmp_path, capsys):
    (tmp_path / "notes.pt").write_text("not a checkpoint\n")
    refusal(tmp_path, capsys, tmp_path / "notes.pt", "not a torch file")


def test_the_cli_refuses_a_missing_file(tmp_path):
    missing, out = tmp_path / "nope.pt", tmp_path / "actor.onnx"
    done = subprocess.run([sys.executable, "-m", "swarm_mj.export", str(missing), str(out)], capture_output=True,
                          text=True, timeout=120, check=False, cwd=ROOT, env=os.environ | {"MUJOCO_GL": "egl"})
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "not found" in done.stderr and str(missing) in done.stderr
    assert done.stdout == "" and not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not SHIPPED.is_file(), reason="results/ ships no camera policy")
def test_the_shipped_camera_policy_exports_and_acts_like_torch(tmp_path):
    from swarm_mj.export import load_agent

    report = export(SHIPPED, tmp_path / "ring.onnx")
    assert "gray uint8[drones, 40, 120], depth uint8[drones, 40, 120], proprio float[drones, 8]" in report
    ckpt, agent = load_agent(SHIPPED)
    assert_acts_like_torch(tmp_path / "ring.onnx", agent, observations(ckpt["env_kwargs"], steps=1))


def test_a_graph_that_disagrees_with_torch_is_not_left_behind(state_sac, tmp_path, capsys, monkeypatch):
    _, path, _ = state_sac
    monkeypatch.setattr("swarm_mj.export.TOLERANCE", -1.0)  # no graph agrees this well: the check must fail
    assert main([str(path.parent), str(tmp_path / "actor.onnx")]) == 1
    assert "exceeds" in capsys.readouterr().err and list(tmp_path.iterdir()) == []  # no file, no temp file
