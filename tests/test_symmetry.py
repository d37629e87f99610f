"""Mirror augmentation: a mirrored transition of the task is a transition of the task."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from configs import flat_config

import swarm_mj
from swarm_mj.rl.buffer import Batch
from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig
from swarm_mj.rl.symmetry import is_reflection, mirror_batch, mirror_obs, mirror_pairs, random_symmetries
from swarm_mj.task.observations import OBS_LIMIT

# The eight symmetries of the square about the region centre, as (sign_x, sign_y, swap).
ALL = torch.tensor([[sx, sy, sw] for sx in (1.0, -1.0) for sy in (1.0, -1.0) for sw in (0.0, 1.0)])


def mirror_points(xy, g: torch.Tensor, centre: float = 0.0) -> np.ndarray:
    xy = np.asarray(xy, float).reshape(-1, 2) - centre
    if g[2]:
        xy = xy[:, ::-1]
    return xy * g[:2].numpy() + centre


def mirror_layout(layout: dict, g: torch.Tensor) -> dict:
    centre = swarm_mj.EnvConfig().region_center
    mirrored = {name: mirror_points(v, g, centre).tolist() for name, v in layout.items()}
    mirrored["target"] = mirrored["target"][0]
    return mirrored


def rollout(layout: dict, actions: np.ndarray, **kw):
    env = gym.make(swarm_mj.ENV_ID, **kw).unwrapped
    obs, _ = env.reset(seed=0, options=layout)
    states, rewards = [obs["state"]], []
    for a in actions:
        obs, _, _, _, info = env.step(a)
        states.append(obs["state"])
        rewards.append(info["agent_rewards"])
    return np.array(states), np.array(rewards)


@pytest.mark.parametrize("dynamics, visible", [("point_mass", False), ("quadrotor", False), ("point_mass", True)])
@pytest.mark.parametrize("k", range(8))
def test_the_mirrored_world_observes_the_mirrored_state_and_earns_the_same_reward(k, dynamics, visible):
    g = ALL[k]
    # Three drones: each has two neighbours, so the third neighbour slot (state[16:18]) is padding.
    layout = {"drones": [[-6.0, -10.0], [-3.0, -11.0], [0.5, -9.0]], "obstacles": [[-4.0, -2.0], [3.0, 1.0]],
              "target": [1.0, 8.0]}
    actions = np.random.default_rng(1).uniform(-1, 1, (25, 3, 2))
    kw = dict(num_drones=3, num_obstacles=2, neighbour_velocities=True, dynamics=dynamics, visible_neighbours=visible)
    states, rewards = rollout(layout, actions, **kw)
    mirrored_actions = np.array([mirror_points(a, g) for a in actions])
    m_states, m_rewards = rollout(mirror_layout(layout, g), mirrored_actions, **kw)

    flat = torch.as_tensor(states.reshape(-1, states.shape[-1]))
    expected = mirror_pairs(flat, g.expand(len(flat), 3), keep_far=True).numpy().reshape(states.shape)
    np.testing.assert_allclose(m_states, expected, atol=1e-5)
    np.testing.assert_allclose(m_rewards, rewards, atol=1e-9)
    assert np.abs(states[-1, :, :2]).max() > 0.05  # the drones are moving, so velocities are compared
    assert np.all(m_states[:, :, 16:18] == OBS_LIMIT)  # padding stays at the far corner when mirrored
    # Behind the cameras' 90 degrees some neighbours are out of sight at some steps (and mirror alike).
    assert np.any(states[:, :, 12:14] == OBS_LIMIT) == visible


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
        def image(x, y, sx=sx, sy=sy, swap=swap):  # bind this row's symmetry
            return (sx * y, sy * x) if swap else (sx * x, sy * y)
        expect = [*image(0.3, -0.7), OBS_LIMIT, OBS_LIMIT], [*image(0.1, 0.2), *image(-0.4, 0.6)], image(0.5, 0.1)
        torch.testing.assert_close(out.obs["state"][row], torch.tensor(expect[0]))
        torch.testing.assert_close(out.next_obs["state"][row], torch.tensor(expect[1]))
        torch.testing.assert_close(out.action[row], torch.tensor(expect[2]))
    assert len({tuple(r) for r in out.action.tolist()}) == 8  # rows draw different symmetries
    assert out.reward is batch.reward and out.discount is batch.discount


@pytest.mark.parametrize("kw, match", [({"mirror": True, "algo": "ppo"}, "algo='ppo'"),
                                       ({"mirror": "yes"}, "mirror='yes'")])
def test_mirror_is_refused_where_it_cannot_apply(kw, match):
    with pytest.raises(ValueError, match=match):
        flat_config(**kw)


def pixel_obs(layout: dict, **kw) -> dict:
    env = gym.make(swarm_mj.ENV_ID, observation="pixels", dynamics="point_mass", num_drones=3, num_obstacles=2,
                   camera_size=(32, 32), **kw).unwrapped
    obs, _ = env.reset(seed=0, options=layout)
    return obs


@pytest.mark.parametrize("ring", [{}, {"num_cameras": 3, "camera_fovy_deg": 120.0}])
def test_the_mirrored_world_seen_through_the_cameras_is_the_flipped_image_for_reflections_only(ring):
    # Obstacles and the target in front of the drones, so every camera sees something off-centre. With a
    # ring of 3 the whole strip flips: the cameras at +120 and -120 trade places, each image flipped.
    layout = {"drones": [[-6.0, -10.0], [-3.0, -11.0], [0.5, -9.0]], "obstacles": [[-4.0, -2.0], [-5.0, -6.0]],
              "target": [-6.0, -4.0]}
    obs = pixel_obs(layout, **ring)
    for g in ALL:
        seen = pixel_obs(mirror_layout(layout, g), **ring)
        images = mirror_obs({k: torch.as_tensor(obs[k]) for k in ("gray", "depth", "proprio")}, g.expand(3, 3))
        reflection = bool(is_reflection(g[None])[0])
        # A reflection is what reverses orientation: the determinant of g's action on the unit vectors.
        assert reflection == (np.linalg.det(mirror_points(np.eye(2), g)) < 0)
        np.testing.assert_array_equal(seen["depth"], images["depth"].numpy())  # geometry: exact
        assert not np.array_equal(seen["depth"], obs["depth"]) or not reflection  # the flip mattered
        # Gray only nearly: the sun and the floor's checker are not symmetric about the region centre.
        assert np.abs(seen["gray"].astype(int) - images["gray"].numpy().astype(int)).mean() < 15
        np.testing.assert_allclose(seen["proprio"], images["proprio"].numpy(), atol=1e-5)


@pytest.mark.parametrize("mirror", [True, False])
def test_a_mirror_trained_critic_values_every_image_of_a_transition_alike(mirror):
    torch.manual_seed(0)
    n, dim = 3, 18
    obs_space = gym.spaces.Dict({"state": gym.spaces.Box(-5, 5, (n, dim), np.float32)})
    agent = OffPolicyAgent(obs_space, gym.spaces.Box(-1, 1, (n, 2), np.float32), OffPolicyConfig(mirror=mirror, critic_lr=1e-3))
    state = torch.linspace(-2.0, 2.5, dim)[None].repeat(32, 1)
    action = torch.tensor([[0.6, -0.3]]).repeat(32, 1)
    # One transition, repeated, with no successor: its Q target is its reward, 5, in every image.
    batch = Batch({"state": state}, action, torch.full((32,), 5.0), {"state": state}, torch.zeros(32))
    for _ in range(150):
        agent.update(batch)
    images = [mirror_pairs(state[:1], g[None], keep_far=True) for g in ALL]
    actions = [mirror_pairs(action[:1], g[None], keep_far=False) for g in ALL]
    with torch.no_grad():
        q = torch.stack([agent.critic(s, a).min(dim=0).values for s, a in zip(images, actions)]).flatten()
    assert abs(q[0].item() - 5.0) < 0.3  # ALL[0] is the identity: the transition itself is learnt either way
    spread = (q - 5.0).abs().max().item()
    assert (spread < 0.3) if mirror else (spread > 1.0), q


def test_a_pixel_agent_updates_on_mirrored_batches():
    from test_sac import filled_pool, spaces
    obs_space, act_space = spaces(pixels=True)
    agent = OffPolicyAgent(obs_space, act_space, OffPolicyConfig(mirror=True))
    metrics = agent.update(filled_pool(obs_space, act_space).sample(16))
    assert all(np.isfinite(v) for v in metrics.values())
