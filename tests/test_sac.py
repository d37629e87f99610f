"""The off-policy core: squashed-Gaussian log-prob, Polyak update, the DDPG setting, update sanity."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch.distributions import Normal, TransformedDistribution
from torch.distributions.transforms import TanhTransform

from swarm_mj.rl.buffer import make_pool
from swarm_mj.rl.networks import Critic, random_shift, squashed_sample, tanh_log_abs_det
from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig, polyak

N = 3
torch.set_num_threads(1)  # spinning OpenMP workers on a shared 2-core box make tiny updates 100x slower


def spaces(pixels: bool, hw=(36, 36)):
    d = {"state": gym.spaces.Box(-5, 5, (N, 18), np.float32)}
    if pixels:
        d.update(proprio=gym.spaces.Box(-5, 5, (N, 8), np.float32), gray=gym.spaces.Box(0, 255, (N, *hw), np.uint8),
                 depth=gym.spaces.Box(0, 255, (N, *hw), np.uint8))
    return gym.spaces.Dict(d), gym.spaces.Box(-1, 1, (N, 2), np.float32)


def filled_pool(obs_space, act_space, steps: int = 40):
    obs_space.seed(0)
    act_space.seed(0)
    pool = make_pool(obs_space, act_space, capacity=1000, seed=0)
    for t in range(steps):
        pool.add(obs_space.sample(), act_space.sample(), np.random.randn(N).astype(np.float32), obs_space.sample(),
                 np.where(np.random.rand(N) < 0.1, 0.0, 0.98).astype(np.float32), np.full(N, t % 10 == 9), np.arange(N))
    return pool


def test_log_prob_matches_torch_tanh_transformed_normal():
    torch.manual_seed(0)
    mean, log_std = torch.randn(64, 2) * 1.5, torch.randn(64, 2).clamp(-2, 1)
    torch.manual_seed(1)
    action, logp = squashed_sample(mean, log_std)
    torch.manual_seed(1)
    u = mean + log_std.exp() * torch.randn_like(mean)
    dist = TransformedDistribution(Normal(mean, log_std.exp()), [TanhTransform(cache_size=1)])
    x = dist.transforms[0](u)  # caches u, so log_prob needs no atanh
    torch.testing.assert_close(action, x)
    torch.testing.assert_close(logp, dist.log_prob(x).sum(-1), rtol=1e-4, atol=1e-4)


def test_tanh_correction_is_stable_far_out():
    u = torch.tensor([-30.0, -5.0, 0.0, 5.0, 30.0])
    out = tanh_log_abs_det(u)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out[1:4], torch.log(1 - torch.tanh(u[1:4]) ** 2), rtol=1e-4, atol=1e-4)


def test_polyak_update_is_exact():
    net, target = Critic(18, 2), Critic(18, 2)
    before = [p.clone() for p in target.parameters()]
    polyak(net, target, 0.1)
    for p, t, b in zip(net.parameters(), target.parameters(), before):
        torch.testing.assert_close(t, 0.9 * b + 0.1 * p, rtol=0, atol=1e-7)


def test_twin_critic_is_one_batched_module_of_independent_q_functions():
    critic = Critic(18, 2, n_q=2)
    q = critic(torch.randn(5, 18), torch.randn(5, 2))
    assert q.shape == (2, 5) and not torch.allclose(q[0], q[1])


def test_layer_norm_critic_ignores_the_scale_of_a_hidden_layer_and_the_plain_one_does_not():
    torch.manual_seed(0)
    s, a = torch.randn(6, 18), torch.randn(6, 2)
    for layer_norm in (True, False):
        critic = Critic(18, 2, n_q=2, layer_norm=layer_norm)
        q = critic(s, a)
        with torch.no_grad():  # LeakyReLU is positively homogeneous, so only a normalisation undoes this
            critic.layers[1].weight.mul_(7.0)
            critic.layers[1].bias.mul_(7.0)
        if layer_norm:
            torch.testing.assert_close(critic(s, a), q, rtol=1e-4, atol=1e-5)
        else:
            assert not torch.allclose(critic(s, a), q, rtol=1e-2)
    assert len(Critic(18, 2, layer_norm=True).norms) == 4 and Critic(18, 2).norms is None


def test_ddpg_setting_has_one_critic_no_alpha_and_a_target_actor():
    agent = OffPolicyAgent(*spaces(False), OffPolicyConfig(algo="ddpg"))
    assert agent.critic.n_q == 1 and agent.log_alpha is None and agent.alpha == 0.0
    assert agent.actor.log_std is None and agent.actor_target is not None
    sac = OffPolicyAgent(*spaces(False), OffPolicyConfig(algo="sac"))
    assert sac.critic.n_q == 2 and sac.alpha == pytest.approx(1.0) and sac.actor_target is None
    assert sac.target_entropy == -2.0


@pytest.mark.parametrize("algo, pixels, hw", [("sac", False, None), ("ddpg", False, None), ("sac", True, (36, 36)),
                                               ("ddpg", True, (36, 36)), ("sac", True, (36, 108))])  # 108: a ring of 3
def test_update_returns_finite_metrics_and_moves_parameters(algo, pixels, hw):
    obs_space, act_space = spaces(pixels, hw)
    agent = OffPolicyAgent(obs_space, act_space, OffPolicyConfig(algo=algo))
    pool = filled_pool(obs_space, act_space)
    actor0 = [p.clone() for p in agent.actor.parameters()]
    critic0 = [p.clone() for p in agent.critic.parameters()]
    target0 = [p.clone() for p in agent.critic_target.parameters()]
    for _ in range(3):
        metrics = agent.update(pool.sample(32))
    assert metrics and all(np.isfinite(v) for v in metrics.values())
    for before, net in ((actor0, agent.actor), (critic0, agent.critic), (target0, agent.critic_target)):
        assert any(not torch.equal(b, p) for b, p in zip(before, net.parameters()))
    if pixels:  # the encoder learns from the actor loss
        assert agent.actor.encoder is not None
    actions = agent.act(obs_space.sample())
    assert actions.shape == (N, 2) and np.abs(actions).max() <= 1.0
    np.testing.assert_array_equal(agent.act(obs_space.sample() | {}, eval_mode=True).shape, (N, 2))


def test_eval_mode_is_deterministic_and_sampling_is_not():
    obs_space, act_space = spaces(False)
    agent = OffPolicyAgent(obs_space, act_space, OffPolicyConfig())
    obs = obs_space.sample()
    np.testing.assert_array_equal(agent.act(obs, eval_mode=True), agent.act(obs, eval_mode=True))
    assert not np.array_equal(agent.act(obs), agent.act(obs))


@pytest.mark.parametrize("channels, dtype", [(2, torch.uint8), (3, torch.uint8), (2, torch.float32)])
def test_random_shift_is_an_integer_crop_of_the_replicate_padded_image(channels, dtype):
    """Every image is one crop of its padded self, whichever way its channels pack (2 bytes as one
    int16, 3 bytes gathered as a trailing axis, 2 floats as one int64), from either memory layout."""
    x = (torch.rand(8, 20, 24, channels) * 255).to(dtype).permute(0, 3, 1, 2)  # channels-last, as the encoder's
    for images in (x, x.contiguous()):
        y = random_shift(images, pad=4)
        assert y.shape == images.shape and y.dtype == dtype
        padded = torch.nn.functional.pad(images.float(), (4, 4, 4, 4), mode="replicate")
        crops = [[padded[i, :, a:a + 20, b:b + 24] for a in range(9) for b in range(9)] for i in range(8)]
        shifts = [next(k for k, crop in enumerate(crops[i]) if torch.equal(y[i].float(), crop)) for i in range(8)]
        assert len(set(shifts)) > 1  # a shift of its own per image, not one for the batch


def test_action_space_other_than_unit_box_is_refused():
    obs_space, _ = spaces(False)
    with pytest.raises(ValueError, match="Box"):
        OffPolicyAgent(obs_space, gym.spaces.Box(-2, 2, (N, 2), np.float32), OffPolicyConfig())
