"""The auxiliary state loss (`aux_state_weight`): a head on the pixel actor's features regresses the
privileged state; it learns what the images show, it is saved and resumed, off it changes nothing."""

import fake_swarm  # noqa: F401  (registers FakeSwarm-v0)
import gymnasium as gym
import numpy as np
import pytest
import torch
from configs import flat_config

from swarm_mj.rl.buffer import make_pool
from swarm_mj.training.checkpoint import load_checkpoint
from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig
from swarm_mj.train import train

N, HW = 3, (36, 36)
torch.set_num_threads(1)


def pixel_spaces():
    return gym.spaces.Dict({
        "state": gym.spaces.Box(-5, 5, (N, 18), np.float32), "proprio": gym.spaces.Box(-5, 5, (N, 8), np.float32),
        "gray": gym.spaces.Box(0, 255, (N, *HW), np.uint8), "depth": gym.spaces.Box(0, 255, (N, *HW), np.uint8),
    }), gym.spaces.Box(-1, 1, (N, 2), np.float32)


def brightness_obs(rng) -> dict[str, np.ndarray]:
    """Each drone's image is one flat gray level v; the state's first entry is 2v - 1 (the rest 0), so
    the state is a function of the images and nothing else (proprio is zero)."""
    v = rng.uniform(0, 1, N).astype(np.float32)
    gray = np.broadcast_to((v * 255).astype(np.uint8)[:, None, None], (N, *HW)).copy()
    state = np.zeros((N, 18), np.float32)
    state[:, 0] = 2 * v - 1
    return {"state": state, "proprio": np.zeros((N, 8), np.float32), "gray": gray, "depth": 255 - gray}


def brightness_pool(act_space, transitions: int = 200):
    obs_space, _ = pixel_spaces()
    pool = make_pool(obs_space, act_space, capacity=1000, seed=0)
    rng = np.random.default_rng(0)
    for t in range(transitions // N):
        pool.add(brightness_obs(rng), act_space.sample(), np.zeros(N, np.float32), brightness_obs(rng),
                 np.full(N, 0.98, np.float32), np.full(N, t % 10 == 9), np.arange(N))
    return pool


def test_the_state_head_learns_the_state_the_images_show():
    torch.manual_seed(0)
    obs_space, act_space = pixel_spaces()
    agent = OffPolicyAgent(obs_space, act_space, OffPolicyConfig(aux_state_weight=1.0, actor_lr=1e-3))
    pool = brightness_pool(act_space)
    losses = [agent.update(pool.sample(64))["state_loss"] for _ in range(200)]
    # An untrained head is off by about its random outputs over 18 entries; trained, the first entry is read
    # from the image and the rest are learnt to be 0.
    assert np.mean(losses[-20:]) < 0.1 * np.mean(losses[:5]), (losses[:5], losses[-20:])
    batch = pool.sample(64)
    with torch.no_grad():
        predicted = agent.state_head(agent.actor.features(batch.obs))[:, 0]
    assert torch.corrcoef(torch.stack([predicted, batch.obs["state"][:, 0]]))[0, 1] > 0.9


def test_the_state_loss_reaches_the_encoder():
    obs_space, act_space = pixel_spaces()
    batch = brightness_pool(act_space).sample(32)
    encoders = []
    for weight in (0.0, 1.0):
        torch.manual_seed(0)
        agent = OffPolicyAgent(obs_space, act_space, OffPolicyConfig(aux_state_weight=weight))
        torch.manual_seed(1)  # the same sampling noise and image shifts in both updates
        agent.update(batch)
        encoders.append(torch.cat([p.flatten() for p in agent.actor.encoder.parameters()]))
    assert not torch.allclose(encoders[0], encoders[1])


def test_off_means_the_paper_actor_no_head_and_no_metric():
    obs_space, act_space = pixel_spaces()
    agent = OffPolicyAgent(obs_space, act_space, OffPolicyConfig())
    assert agent.state_head is None and "state_head" not in agent.state_dict()
    assert "state_loss" not in agent.update(brightness_pool(act_space).sample(16))


def test_the_head_is_checkpointed_and_resumed(tmp_path):
    base = dict(env_id="FakeSwarm-v0", obs="pixels", dynamics="point_mass", num_drones=N, num_obstacles=0,
                camera_size=(36, 36), max_steps=20, learning_starts=60, batch_size=16, checkpoint_every=100,
                updates_per_step=1.0, out=str(tmp_path / "run"), torch_threads=1, aux_state_weight=0.5)
    train(flat_config(**base, total_steps=100))
    saved = load_checkpoint(tmp_path / "run" / "checkpoints" / "latest.pt")["agent"]
    assert saved["config"]["aux_state_weight"] == 0.5 and "state_head" in saved
    train(flat_config(**base | {"total_steps": 200, "resume": str(tmp_path / "run")}))
    resumed = load_checkpoint(tmp_path / "run" / "policy.pt")
    assert resumed["counters"]["env_steps"] == 200
    assert not torch.equal(resumed["agent"]["state_head"]["weight"], saved["state_head"]["weight"])


@pytest.mark.parametrize("kw, match", [({"aux_state_weight": -1.0}, "aux_state_weight=-1.0"),
                                       ({"aux_state_weight": float("nan")}, "aux_state_weight=nan"),
                                       ({"aux_state_weight": True}, "aux_state_weight=True"),
                                       ({"aux_state_weight": 0.5, "obs": "state"}, "observation='state'"),
                                       ({"aux_state_weight": 0.5, "algo": "ppo"}, "algo='ppo'")])
def test_bad_aux_state_weight_is_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        flat_config(**{"obs": "pixels"} | kw)


def test_a_state_actor_refuses_the_head():
    obs_space = gym.spaces.Dict({"state": gym.spaces.Box(-5, 5, (N, 18), np.float32)})
    with pytest.raises(ValueError, match="state observations"):
        OffPolicyAgent(obs_space, gym.spaces.Box(-1, 1, (N, 2), np.float32), OffPolicyConfig(aux_state_weight=1.0))
