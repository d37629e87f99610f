"""Mirror augmentation: a mirrored transition of the task is a transition of the task."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import swarm_mj
from swarm_mj.rl.buffer import Batch
from swarm_mj.rl.symmetry import mirror_batch, mirror_pairs, random_symmetries
from swarm_mj.rl.train_config import TrainConfig
from swarm_mj.task.observations import OBS_LIMIT

# The eight symmetries of the square about the region centre, as (sign_x, sign_y, swap).
ALL = torch.tensor([[sx, sy, sw] for sx in (1.0, -1.0) for sy in (1.0, -1.0) for sw in (0.0, 1.0)])


def mirror_points(xy, g: torch.Tensor, centre: float = 0.0) -> np.ndarray:
    xy = np.asarray(xy, float).reshape(-1, 2) - centre
    if g[2]:
        xy = xy[:, ::-1]
    return xy * g[:2].numpy() + centre


def rollout(layout: dict, actions: np.ndarray, **kw):
    env = gym.make(swarm_mj.ENV_ID, **kw).unwrapped
    obs, _ = env.reset(seed=0, options=layout)
    states, rewards = [obs["state"]], []
    for a in actions:
        obs, _, _, _, info = env.step(a)
        states.append(obs["state"])
        rewards.append(info["agent_rewards"])
    return np.array(states), np.array(rewards)


@pytest.mark.parametrize("dynamics", ["point_mass", "quadrotor"])
@pytest.mark.parametrize("k", range(8))
def test_the_mirrored_world_observes_the_mirrored_state_and_earns_the_same_reward(k, dynamics):
    g = ALL[k]
    # Three drones: each has two neighbours, so the third neighbour slot (state[16:18]) is padding.
    layout = {"drones": [[-6.0, -10.0], [-3.0, -11.0], [0.5, -9.0]], "obstacles": [[-4.0, -2.0], [3.0, 1.0]],
              "target": [1.0, 8.0]}
    actions = np.random.default_rng(1).uniform(-1, 1, (25, 3, 2))
    kw = dict(num_drones=3, num_obstacles=2, neighbour_velocities=True, dynamics=dynamics)
    states, rewards = rollout(layout, actions, **kw)
    centre = swarm_mj.EnvConfig().region_center
    mirrored_layout = {name: mirror_points(v, g, centre).tolist() for name, v in layout.items()}
    mirrored_layout["target"] = mirrored_layout["target"][0]
    mirrored_actions = np.array([mirror_points(a, g) for a in actions])
    m_states, m_rewards = rollout(mirrored_layout, mirrored_actions, **kw)

    flat = torch.as_tensor(states.reshape(-1, states.shape[-1]))
    expected = mirror_pairs(flat, g.expand(len(flat), 3), keep_far=True).numpy().reshape(states.shape)
    np.testing.assert_allclose(m_states, expected, atol=1e-5)
    np.testing.assert_allclose(m_rewards, rewards, atol=1e-9)
    assert np.abs(states[-1, :, :2]).max() > 0.05  # the drones are moving, so velocities are compared
    assert np.all(m_states[:, :, 16:18] == OBS_LIMIT)  # padding stays at the far corner when mirrored


def test_random_symmetries_draw_all_eight_elements_and_nothing_else():
    g = random_symmetries(4000, torch.device("cpu"), torch.Generator().manual_seed(0))
    rows = {tuple(r) for r in g.tolist()}
    assert rows == {tuple(r) for r in ALL.tolist()}


def test_mirror_batch_mirrors_state_next_state_and_action_of_a_row_alike_and_leaves_reward():
    n = 64
    state = torch.tensor([[0.3, -0.7, OBS_LIMIT, OBS_LIMIT]]).repeat(n, 1)
    next_state = torch.tensor([[0.1, 0.2, -0.4, 0.6]]).repeat(n, 1)
    batch = Batch({"state": state}, torch.tensor([[0.5, 0.1]]).repeat(n, 1), torch.full((n, 1), 2.0),
                  {"state": next_state}, torch.full((n, 1), 0.9))
    out = mirror_batch(batch, torch.Generator().manual_seed(3))
    g = random_symmetries(n, torch.device("cpu"), torch.Generator().manual_seed(3))
    for row in range(n):
        sx, sy, swap = g[row].tolist()
        def image(x, y):
            return (sx * y, sy * x) if swap else (sx * x, sy * y)
        expect = [*image(0.3, -0.7), OBS_LIMIT, OBS_LIMIT], [*image(0.1, 0.2), *image(-0.4, 0.6)], image(0.5, 0.1)
        torch.testing.assert_close(out.obs["state"][row], torch.tensor(expect[0]))
        torch.testing.assert_close(out.next_obs["state"][row], torch.tensor(expect[1]))
        torch.testing.assert_close(out.action[row], torch.tensor(expect[2]))
    assert len({tuple(r) for r in out.action.tolist()}) == 8  # rows draw different symmetries
    assert out.reward is batch.reward and out.discount is batch.discount


@pytest.mark.parametrize("kw, match", [({"mirror": True, "obs": "pixels"}, "obs='pixels'"),
                                       ({"mirror": True, "algo": "ppo"}, "algo='ppo'"),
                                       ({"mirror": "yes"}, "mirror='yes'")])
def test_mirror_is_refused_where_it_cannot_apply(kw, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**kw)
