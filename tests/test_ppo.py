"""PPO: GAE and the clipped objective against hand-computed numbers, per-drone streams, one update."""

import io

import numpy as np
import pytest
import torch
from gymnasium import spaces

from swarm_mj.rl.ppo import PPOAgent, PPOConfig, PPOLearner, clipped_surrogate, squashed_log_prob
from swarm_mj.rl.rollout import Rollout, gae

torch.set_num_threads(1)  # tiny batches: thread hand-offs cost more than they save


def col(*xs, dtype=np.float64):
    return np.asarray(xs, dtype=dtype)[:, None]


# One stream, 5 rows: t0 -> t1 terminal (crash) | new episode t2 -> t3 truncated (bootstrap 10) | t4 last
# row of the rollout (bootstrap 6).
REWARD = col(1, 2, 3, 4, 5)
VALUE = col(0.5, 1, 2, 3, 4)
BOOT = col(0, 0, 0, 10, 6)
TERM = col(0, 1, 0, 0, 0, dtype=bool)
TRUNC = col(0, 0, 0, 1, 0, dtype=bool)
VALID = col(1, 1, 1, 1, 1, dtype=bool)


def test_gae_lambda_one_is_the_bootstrapped_discounted_return():
    _, ret = gae(REWARD, VALUE, BOOT, TERM, TRUNC, VALID, gamma=0.5, lam=1.0)
    # t4: 5 + .5*6; t3: 4 + .5*10 (truncation bootstraps, never reads t4); t2: 3 + .5*9;
    # t1: terminal, 2; t0: 1 + .5*2.
    np.testing.assert_allclose(ret[:, 0], [2.0, 2.0, 7.5, 9.0, 8.0])


def test_gae_hand_computed_with_lambda():
    adv, ret = gae(REWARD, VALUE, BOOT, TERM, TRUNC, VALID, gamma=0.5, lam=0.5)
    # deltas: t4 5+3-4=4, t3 4+5-3=6, t2 3+.5*3-2=2.5, t1 2-1=1, t0 1+.5*1-.5=1; gamma*lam = .25
    np.testing.assert_allclose(adv[:, 0], [1 + 0.25 * 1, 1, 2.5 + 0.25 * 6, 6, 4])
    np.testing.assert_allclose(ret, adv + VALUE)


def test_gae_rows_without_a_transition_give_nothing_and_cut_nothing():
    # Drone crashes at t1 and sits out t2, t3 (invalid rows hold garbage values that must not leak).
    reward, value = col(1, 2, 99, 99), col(0, 0, 50, 50)
    term, trunc = col(0, 1, 0, 0, dtype=bool), col(0, 0, 0, 0, dtype=bool)
    valid = col(1, 1, 0, 0, dtype=bool)
    adv, ret = gae(reward, value, col(0, 0, 0, 7), term, trunc, valid, gamma=0.9, lam=0.95)
    np.testing.assert_allclose(ret[:, 0], [1 + 0.9 * 0.95 * 2, 2, 0, 0])  # values 0: A = delta0 + g*l*delta1
    np.testing.assert_allclose(adv[2:], 0.0)


def test_gae_keeps_interleaved_drone_streams_apart():
    T, gamma, lam = 6, 0.9, 0.8
    reward = np.stack([np.ones(T), 10 * np.ones(T)], axis=1)
    value = np.stack([np.linspace(0, 1, T), np.linspace(5, -5, T)], axis=1)
    boot = np.zeros((T, 2))
    boot[-1] = [2.0, -3.0]
    term, trunc = np.zeros((T, 2), bool), np.zeros((T, 2), bool)
    term[2, 1] = True  # drone 1 crashes at t2 and writes nothing after
    valid = np.ones((T, 2), bool)
    valid[3:, 1] = False
    adv, ret = gae(reward, value, boot, term, trunc, valid, gamma, lam)
    for s in range(2):  # the joint result equals each drone's own sequence computed alone
        a_s, r_s = gae(reward[:, s:s + 1], value[:, s:s + 1], boot[:, s:s + 1], term[:, s:s + 1], trunc[:, s:s + 1],
                       valid[:, s:s + 1], gamma, lam)
        np.testing.assert_allclose(adv[:, s:s + 1], a_s)
        np.testing.assert_allclose(ret[:, s:s + 1], r_s)
    # Drone 0 never sees drone 1's reward of 10: lambda = 1 would give 1 + .9 + ... + .9^5 + .9^6 * 2.
    _, ret1 = gae(reward[:, :1], value[:, :1], boot[:, :1], term[:, :1], trunc[:, :1], valid[:, :1], gamma, 1.0)
    assert ret1[0, 0] == pytest.approx(sum(gamma ** k for k in range(T)) + gamma ** T * 2.0)
    assert ret[2, 1] == pytest.approx(10.0)  # terminal: just its reward


@pytest.mark.parametrize("ratio, adv, loss, grad", [
    (1.5, 1.0, -1.2, 0.0),   # above 1 + eps, A > 0: clipped, no gradient (no incentive to push further)
    (0.5, 1.0, -0.5, -1.0),  # below 1 - eps, A > 0: the unclipped term is smaller and keeps its gradient
    (0.5, -1.0, 0.8, 0.0),   # below 1 - eps, A < 0: clipped
    (1.5, -1.0, 1.5, 1.0),   # above 1 + eps, A < 0: unclipped (pessimistic bound), gradient pulls it back
    (1.1, 2.0, -2.2, -2.0),  # inside the trust region: plain ratio * A
])
def test_clipped_surrogate_hand_computed(ratio, adv, loss, grad):
    r = torch.tensor([ratio], requires_grad=True)
    out = clipped_surrogate(r, torch.tensor([adv]), clip=0.2)
    out.backward()
    assert out.item() == pytest.approx(loss)
    assert r.grad.item() == pytest.approx(grad)


def test_squashed_log_prob_is_the_density_of_the_executed_action():
    mean, log_std = torch.tensor([[0.3, -1.0]]), torch.tensor([[-0.5, 0.2]])
    u = torch.tensor([[1.2, -0.4]])
    dist = torch.distributions.TransformedDistribution(torch.distributions.Normal(mean, log_std.exp()),
                                                       [torch.distributions.TanhTransform()])
    expected = dist.log_prob(torch.tanh(u)).sum(-1)
    torch.testing.assert_close(squashed_log_prob(u, mean, log_std), expected, rtol=1e-4, atol=1e-4)


def spaces_for(n=2, pixels=False, hw=(40, 40)):
    obs = {"state": spaces.Box(-5, 5, (n, 18), np.float32)}
    if pixels:
        obs.update(proprio=spaces.Box(-5, 5, (n, 8), np.float32), gray=spaces.Box(0, 255, (n, *hw), np.uint8),
                   depth=spaces.Box(0, 255, (n, *hw), np.uint8))
    return spaces.Dict(obs), spaces.Box(-1, 1, (n, 2), np.float32)


def test_act_shapes_bounds_and_logp_consistency():
    obs_space, act_space = spaces_for(n=5)
    agent = PPOAgent(obs_space, act_space, PPOConfig())
    obs = obs_space.sample()
    a = agent.act(obs)
    assert a.shape == (5, 2) and np.all(np.abs(a) <= 1)
    np.testing.assert_array_equal(agent.act(obs, eval_mode=True), agent.act(obs, eval_mode=True))
    action, u, logp, value = agent.explore(obs)
    np.testing.assert_allclose(action, np.tanh(u), rtol=1e-6)
    assert logp.shape == (5,) and value.shape == (5,)
    mean, log_std = agent._dist(agent._tensors(obs))
    np.testing.assert_allclose(squashed_log_prob(torch.as_tensor(u), mean, log_std).detach().numpy(), logp, rtol=1e-5)


def fill(agent, rollout, rng, crash_at=None):
    """Random transitions; stream 1 crashes at `crash_at` and writes nothing after."""
    S = rollout.streams
    alive = np.ones(S, bool)
    for t in range(rollout.steps):
        obs = {k: rng.integers(0, 256, (S, *s)).astype(agent.obs_dtypes[k]) if agent.obs_dtypes[k] == np.uint8
               else rng.normal(size=(S, *s)).astype(np.float32) for k, s in agent.obs_shapes.items()}
        _, u, logp, value = agent.explore(obs)
        term = np.zeros(S, bool)
        if t == crash_at:
            term[1] = True
        rollout.add(obs, u, logp, value, rng.normal(size=S) * 50, term, np.zeros(S, bool), alive.copy())
        alive &= ~term
    rollout.bootstrap[-1] = rng.normal(size=S)


@pytest.mark.parametrize("pixels", [False, True])
def test_one_update_gives_finite_losses_and_moves_parameters(pixels):
    torch.manual_seed(0)
    obs_space, act_space = spaces_for(n=2, pixels=pixels)
    cfg = PPOConfig(rollout_steps=16, minibatch_size=8, epochs=2)
    agent = PPOAgent(obs_space, act_space, cfg)
    assert (agent.actor.encoder is not None) == pixels
    assert agent.critic[0][0].in_features == 18  # asymmetric: the value reads the privileged state
    rollout = Rollout(16, 2, agent.obs_shapes, agent.obs_dtypes, 2)
    fill(agent, rollout, np.random.default_rng(0), crash_at=5)
    assert rollout.num_transitions() == 16 + 6
    before = [p.detach().clone() for p in [*agent.actor_params, *agent.critic.parameters()]]
    metrics = agent.update(rollout)
    assert all(np.isfinite(v) for k, v in metrics.items() if k != "explained_variance"), metrics
    assert metrics["transitions"] == 22 and metrics["epochs"] == 2
    after = [*agent.actor_params, *agent.critic.parameters()]
    assert any(not torch.equal(b, a) for b, a in zip(before[: len(agent.actor_params)], after))
    assert any(not torch.equal(b, a) for b, a in zip(before[len(agent.actor_params):], after[len(agent.actor_params):]))


def test_state_dict_round_trip_with_weights_only():
    obs_space, act_space = spaces_for()
    a, b = PPOAgent(obs_space, act_space), PPOAgent(obs_space, act_space)
    rollout = Rollout(8, 2, a.obs_shapes, a.obs_dtypes, 2)
    fill(a, rollout, np.random.default_rng(1))
    a.update(rollout)
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    buf.seek(0)
    b.load_state_dict(torch.load(buf, weights_only=True))
    obs = obs_space.sample()
    np.testing.assert_array_equal(a.act(obs, eval_mode=True), b.act(obs, eval_mode=True))
    np.testing.assert_array_equal(a.value(obs), b.value(obs))
    assert b.num_updates == 1


def joint_info(rewards, crashed):
    return {"agent_rewards": np.asarray(rewards, float), "crashed": np.asarray(crashed, bool)}


def test_learner_flags_crash_truncation_and_bootstrap():
    obs_space, act_space = spaces_for(n=2)
    agent = PPOAgent(obs_space, act_space, PPOConfig(rollout_steps=4, minibatch_size=4, epochs=1))
    learner = PPOLearner(agent)
    obs = lambda v: {"state": np.full((2, 18), v, np.float32)}  # noqa: E731
    # step 0: both fly; step 1: drone 1 crashes; step 2: truncation (drone 0 bootstraps); step 3: new episode.
    steps = [(joint_info([1, 10], [0, 0]), False, False), (joint_info([1, -100], [0, 1]), False, False),
             (joint_info([1, 0], [0, 1]), False, True), (joint_info([2, 20], [0, 0]), False, False)]
    for i, (info, term, trunc) in enumerate(steps[:3]):
        learner.act(obs(i))
        assert learner.observe(obs(i + 1), info, term, trunc) is None
    r = learner.rollout
    np.testing.assert_array_equal(r.valid[:3], [[1, 1], [1, 1], [1, 0]])
    np.testing.assert_array_equal(r.terminated[:3], [[0, 0], [0, 1], [0, 0]])
    np.testing.assert_array_equal(r.truncated[:3], [[0, 0], [0, 0], [1, 0]])
    assert r.bootstrap[2, 0] == pytest.approx(agent.value(obs(3))[0])  # V(final obs)
    assert learner.active.all()  # the episode ended: after the loop's reset both drones fly again
    learner.act(obs(0))
    metrics = learner.observe(obs(1), *steps[3])  # the rollout fills: update, bootstrap and clear
    assert metrics is not None and metrics["transitions"] == 7 and learner.rollout.pos == 0


def test_learner_on_a_same_step_vector_env_uses_final_obs_and_info():
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    import swarm_mj

    envs = gym.vector.SyncVectorEnv([lambda: gym.make(swarm_mj.ENV_ID, dynamics="point_mass", max_steps=3)] * 2,
                                    autoreset_mode=AutoresetMode.SAME_STEP)
    agent = PPOAgent(envs.single_observation_space, envs.single_action_space, PPOConfig(rollout_steps=7, minibatch_size=10))
    learner = PPOLearner(agent, num_envs=2)
    obs, _ = envs.reset(seed=[0, 1])
    for _ in range(3):
        action = learner.act(obs)
        assert action.shape == (2, 5, 2)
        obs, _, terminated, truncated, info = envs.step(action)
        assert learner.observe(obs, info, terminated, truncated) is None
    r = learner.rollout
    assert truncated.all() and r.truncated[2].all() and r.valid[:3].all()  # nobody crashes in 3 steps
    final_state = np.concatenate([info["final_obs"][e]["state"] for e in range(2)])
    np.testing.assert_allclose(r.bootstrap[2], agent.value({"state": final_state}), rtol=1e-6)
    np.testing.assert_allclose(r.reward[2], info["final_info"]["agent_rewards"].reshape(-1), rtol=1e-6)
    learner.act(obs)  # the reset obs: the next episode's first row
    np.testing.assert_array_equal(learner._pending[0]["state"], obs["state"].reshape(10, 18))
    envs.close()
    one = PPOLearner(agent, num_envs=1)  # a 1-env vector env keeps its leading env axis
    assert one.act({"state": np.zeros((1, 5, 18), np.float32)}).shape == (1, 5, 2)
    assert one.act({"state": np.zeros((5, 18), np.float32)}).shape == (5, 2)


def test_learner_round_up_bootstraps_and_only_a_crash_is_terminal():
    obs_space, act_space = spaces_for(n=2)
    agent = PPOAgent(obs_space, act_space, PPOConfig(rollout_steps=4, minibatch_size=4, epochs=1))
    learner = PPOLearner(agent)
    obs = lambda v: {"state": np.full((2, 18), v, np.float32)}  # noqa: E731
    learner.act(obs(0))
    learner.observe(obs(1), joint_info([100, 100], [0, 0]), True, False)  # rounded up: terminated, no crash
    r = learner.rollout
    np.testing.assert_array_equal(r.terminated[0], [0, 0])
    np.testing.assert_array_equal(r.truncated[0], [1, 1])
    np.testing.assert_allclose(r.bootstrap[0], agent.value(obs(1)), rtol=1e-6)
