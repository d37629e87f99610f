"""The shared experience pool: next-frame alignment, discounts, n-step returns, memory bound, refusal;
and the decision writer that fills it (held actions, crashed drones, the learner's term weights)."""

import gymnasium as gym
import numpy as np
import pytest

from swarm_mj.rl.buffer import FramePool, StatePool, make_pool
from swarm_mj.training.decisions import DecisionWriter, bearing_crowding, ring_depth
from swarm_mj.rl.offpolicy import OffPolicyConfig

HW = (8, 8)
GAMMA = 0.9


def pixel_shapes():
    shapes = {"state": (18,), "proprio": (8,), "gray": HW, "depth": HW}
    dtypes = {"state": np.float32, "proprio": np.float32, "gray": np.uint8, "depth": np.uint8}
    return shapes, dtypes


def frame(stream: int, episode: int, t: int, rows: int = 1) -> dict[str, np.ndarray]:
    """An observation that names itself: state[0:3] = (stream, episode, t)."""
    state = np.zeros((rows, 18), np.float32)
    state[:, :3] = (stream, episode, t)
    code = np.full((rows, *HW), (7 * t + 31 * stream + episode) % 256, np.uint8)
    return {"state": state, "proprio": state[:, :8].copy(), "gray": code, "depth": 255 - code}


def feed(pool, n_streams: int, episodes: int, length: int, seed: int = 0) -> None:
    """Interleave streams whose episodes have random lengths up to `length`; alternate truncation
    (last, discount GAMMA) and termination (last, discount 0). Reward = t, action = t."""
    rng = np.random.default_rng(seed)
    for ep in range(episodes):
        lengths = rng.integers(1, length + 1, n_streams)
        for t in range(length):
            for s in range(n_streams):
                if t >= lengths[s]:
                    continue
                last = t == lengths[s] - 1
                terminal = last and ep % 2 == 0
                pool.add(frame(s, ep, t), np.full((1, 2), t, np.float32), np.array([float(t)], np.float32),
                         frame(s, ep, t + 1), np.array([0.0 if terminal else GAMMA], np.float32),
                         np.array([last]), np.array([s]))


def assert_aligned(batch) -> None:
    obs, nxt = batch.obs["state"].numpy(), batch.next_obs["state"].numpy()
    np.testing.assert_array_equal(nxt[:, 0], obs[:, 0])  # same stream
    np.testing.assert_array_equal(nxt[:, 1], obs[:, 1])  # same episode
    np.testing.assert_array_equal(nxt[:, 2], obs[:, 2] + 1)  # the very next frame
    np.testing.assert_array_equal(batch.action.numpy()[:, 0], obs[:, 2])
    g, ng = batch.obs["gray"].numpy().astype(int), batch.next_obs["gray"].numpy().astype(int)
    np.testing.assert_array_equal((ng - g) % 256, 7)  # the images move with their states


def test_frame_pool_aligns_next_frames_across_episode_ends():
    shapes, dtypes = pixel_shapes()
    pool = FramePool(shapes, dtypes, 2, capacity=10_000, seed=0)
    feed(pool, n_streams=3, episodes=6, length=12)
    assert_aligned(pool.sample(2000))


def test_frame_pool_wraparound_never_samples_an_overwritten_next_frame():
    shapes, dtypes = pixel_shapes()
    pool = FramePool(shapes, dtypes, 2, capacity=37, seed=1)  # wraps many times, odd size
    feed(pool, n_streams=4, episodes=30, length=9, seed=2)
    assert pool.full
    assert_aligned(pool.sample(3000))
    # Slot-level check: every sampleable slot points at a frame that is still its successor.
    idx = np.arange(pool.capacity)
    ok = pool.sampleable(idx)
    assert 0 < ok.sum() < pool.capacity  # episode-final frames and stale links are excluded
    s, n = pool.frames["state"][idx[ok]], pool.frames["state"][pool.next_idx[idx[ok]]]
    np.testing.assert_array_equal(n[:, 2], s[:, 2] + 1)


def test_frame_pool_stores_each_frame_once():
    shapes, dtypes = pixel_shapes()
    pool = FramePool(shapes, dtypes, 2, capacity=1000)
    for t in range(10):  # 10 transitions of one episode: 11 frames
        pool.add(frame(0, 0, t), np.zeros((1, 2), np.float32), np.zeros(1, np.float32), frame(0, 0, t + 1),
                 np.zeros(1, np.float32), np.array([t == 9]), np.array([0]))
    assert len(pool) == 11 and pool.num_transitions() == 10


def both_pools(capacity: int, n_step: int, seed: int = 0):
    shapes, dtypes = pixel_shapes()
    return (FramePool(shapes, dtypes, 2, capacity=capacity, seed=seed, n_step=n_step),
            StatePool({"state": (18,)}, {"state": np.float32}, 2, capacity=capacity, seed=seed, n_step=n_step))


@pytest.mark.parametrize("capacity", [10_000, 41])  # 41: wraps many times, links get overwritten
def test_n_step_returns_match_a_hand_sum_and_stop_at_episode_ends(capacity):
    for pool in both_pools(capacity, n_step=3, seed=capacity):
        feed(pool, n_streams=3, episodes=40, length=7, seed=5)
        b = pool.sample(3000)
        obs, nxt = b.obs["state"].numpy(), b.next_obs["state"].numpy()
        np.testing.assert_array_equal(nxt[:, :2], obs[:, :2])  # same stream, same episode
        t, steps = obs[:, 2], nxt[:, 2] - obs[:, 2]
        assert set(np.unique(steps)) <= {1, 2, 3} and (steps == 3).any() and (steps < 3).any()
        # reward t at step t: r_t + g r_(t+1) + g^2 r_(t+2) over the steps actually covered
        expect = sum(np.where(j < steps, GAMMA ** j * (t + j), 0.0) for j in range(3))
        np.testing.assert_allclose(b.reward.numpy(), expect, rtol=1e-5)
        disc = b.discount.numpy()
        bootstrap = disc > 0
        np.testing.assert_allclose(disc[bootstrap], GAMMA ** steps[bootstrap], rtol=1e-5)
        assert (~bootstrap).any() and (steps[~bootstrap] <= 3).all()  # a terminal inside the window: 0


def test_one_step_pools_bootstrap_with_the_stored_discount():
    for pool in both_pools(1000, n_step=1):
        feed(pool, n_streams=2, episodes=10, length=6)
        b = pool.sample(500)
        np.testing.assert_array_equal(b.next_obs["state"][:, 2].numpy(), b.obs["state"][:, 2].numpy() + 1)
        np.testing.assert_allclose(np.unique(b.discount.numpy()), [0.0, GAMMA], rtol=1e-6)


def writer_step(writer, t: int, n: int, crashed: list[bool], terminated=False, truncated=False, reward=-1.0):
    obs = {"state": frame(0, 0, t, rows=n)["state"][None]}
    nxt = {"state": frame(0, 0, t + 1, rows=n)["state"][None]}
    info = {"agent_rewards": np.full((1, n), reward), "crashed": np.array([crashed])}
    infos = info | ({"final_info": info, "final_obs": np.array([{"state": nxt["state"][0]}], dtype=object)}
                    if terminated or truncated else {})
    executed = writer.hold(np.full((1, n, 2), t, np.float32), obs)
    writer.write(nxt, np.array([terminated]), np.array([truncated]), infos)
    return executed


def state_pool(n: int, capacity: int = 100) -> StatePool:
    space = gym.spaces.Dict({"state": gym.spaces.Box(-5, 5, (n, 18), np.float32)})
    return make_pool(space, gym.spaces.Box(-1, 1, (n, 2), np.float32), capacity=capacity)


def test_crashed_drone_is_terminal_once_and_silent_after_and_truncation_bootstraps():
    n = 3
    pool = state_pool(n)
    writer = DecisionWriter(pool, 1, n, gamma=GAMMA, reward_scale=0.5, crash_penalty=-10.0)
    writer_step(writer, 0, n, [False, False, False])  # 3 rows
    writer_step(writer, 1, n, [False, True, False])  # drone 1 crashes: its row is terminal
    writer_step(writer, 2, n, [False, True, False])  # drone 1 writes nothing
    writer_step(writer, 3, n, [False, True, False], truncated=True)  # truncation: bootstraps
    assert len(pool) == 3 + 3 + 2 + 2
    np.testing.assert_allclose(pool.discount[:10], [GAMMA] * 4 + [0.0] + [GAMMA] * 5)
    # (agent reward + crash penalty on the crash step) * reward scale
    np.testing.assert_allclose(pool.reward[:10], [-0.5] * 4 + [-5.5] + [-0.5] * 5)
    assert writer.alive.all()  # reset for the next episode
    writer_step(writer, 4, n, [False, False, False], terminated=True)  # the round-up bootstraps
    np.testing.assert_allclose(pool.discount[10:13], [GAMMA] * 3)


def test_a_drone_absent_from_the_episode_writes_nothing():
    n = 3
    pool = state_pool(n)
    writer = DecisionWriter(pool, 1, n, gamma=GAMMA)
    obs = frame(0, 0, 0, rows=n)["state"][None]
    info = {"agent_rewards": np.array([[-1.0, -2.0, 0.0]]), "crashed": np.zeros((1, n), bool),
            "present": np.array([[True, True, False]])}
    for _ in range(2):
        writer.hold(np.zeros((1, n, 2), np.float32), {"state": obs})
        writer.write({"state": obs}, np.array([False]), np.array([False]), info)
    assert len(pool) == 2 * 2  # drones 0 and 1, twice
    np.testing.assert_allclose(pool.reward[:4], [-1.0, -2.0, -1.0, -2.0])


def test_held_actions_make_one_transition_per_decision_with_the_discounted_sum():
    n, repeat = 2, 3
    pool = state_pool(n)
    writer = DecisionWriter(pool, 1, n, gamma=GAMMA, action_repeat=repeat)
    executed = [writer_step(writer, t, n, [False, False], reward=float(t + 1))[0, 0, 0] for t in range(6)]
    np.testing.assert_array_equal(executed, [0, 0, 0, 3, 3, 3])  # chosen at t = 0 and 3, held between
    assert len(pool) == 2 * n
    np.testing.assert_array_equal(pool.obs["state"][:4, 2], [0, 0, 3, 3])  # the decision's own obs
    np.testing.assert_array_equal(pool.next_obs["state"][:4, 2], [3, 3, 6, 6])
    np.testing.assert_array_equal(pool.action[:4, 0], [0, 0, 3, 3])
    np.testing.assert_allclose(pool.reward[:2], 1 + 2 * GAMMA + 3 * GAMMA ** 2)
    np.testing.assert_allclose(pool.discount[:4], GAMMA ** 3)
    # A crash two steps into a decision ends that drone's decision there, terminal; an episode end
    # one step into the next closes the other drone's with gamma^1.
    writer_step(writer, 6, n, [False, False], reward=1.0)
    writer_step(writer, 7, n, [True, False], reward=1.0)
    assert len(pool) == 2 * n + 1
    np.testing.assert_allclose(pool.reward[4], 1 + GAMMA) and np.testing.assert_allclose(pool.discount[4], 0.0)
    writer_step(writer, 8, n, [True, False], reward=1.0, truncated=True)
    assert len(pool) == 2 * n + 2
    np.testing.assert_allclose(pool.reward[5], 1 + GAMMA + GAMMA ** 2)
    np.testing.assert_allclose(pool.discount[5], GAMMA ** 3)
    assert writer.deciding().all()  # the next episode starts with a fresh decision


def test_frame_pool_memory_within_ten_percent_of_capacity_times_observation_bytes():
    shapes = {"state": (18,), "proprio": (8,), "gray": (64, 64), "depth": (64, 64)}
    dtypes = {"state": np.float32, "proprio": np.float32, "gray": np.uint8, "depth": np.uint8}
    capacity = 2000
    pool = FramePool(shapes, dtypes, 2, capacity=capacity)
    one_obs = sum(np.zeros(shapes[k], dtypes[k]).nbytes for k in shapes)
    assert one_obs == 64 * 64 * 2 + 4 * 26
    assert capacity * one_obs <= pool.nbytes <= 1.10 * capacity * one_obs


def test_impossible_capacity_is_refused_with_the_numbers():
    shapes, dtypes = pixel_shapes()
    shapes = dict(shapes, gray=(512, 512), depth=(512, 512))
    with pytest.raises(ValueError, match=r"capacity=100,000,000 needs .* bytes .* available"):
        FramePool(shapes, dtypes, 2, capacity=100_000_000)
    with pytest.raises(ValueError, match="capacity"):
        StatePool({"state": (18,)}, {"state": np.float32}, 2, capacity=0)


def test_a_saved_pool_round_trips_and_an_older_one_is_refused_by_name():
    for pool in both_pools(200, n_step=2, seed=3):
        feed(pool, n_streams=2, episodes=8, length=6)
        state = pool.state_dict()
        clone = type(pool)(pool.obs_shapes, pool.obs_dtypes, 2, capacity=200, seed=3, n_step=2)
        clone.load_state_dict(state)
        np.testing.assert_array_equal(clone.sample(64).reward.numpy(), pool.sample(64).reward.numpy())
        older = {k: v for k, v in state.items() if k != "discount"} | {"done": np.zeros(len(pool))}
        with pytest.raises(ValueError, match=r"lacks arrays \['discount'\].*without --save-pool"):
            clone.load_state_dict(older)


def test_ring_depth_is_zero_on_and_beyond_the_ring_and_one_on_the_target():
    positions = np.array([[0.0, 0.0, 2.0], [0.85, 0.0, 2.0], [0.0, 1.7, 2.0], [3.0, 0.0, 2.0], [0.5, 0.0, 2.0]])
    flying = np.array([True, True, True, True, False])
    np.testing.assert_allclose(ring_depth(positions, np.zeros(3), flying), [1.0, 0.5, 0.0, 0.0, 0.0])


def test_bearing_crowding_is_zero_on_an_even_ring_and_one_on_a_shared_bearing():
    angles = np.linspace(0, 2 * np.pi, 5, endpoint=False)
    ring = np.stack([2 * np.cos(angles), 2 * np.sin(angles), np.full(5, 2.0)], axis=1)
    flying = np.ones(5, bool)
    np.testing.assert_allclose(bearing_crowding(ring, np.zeros(3), flying), 0.0, atol=1e-12)
    clump = ring.copy()
    clump[1] = 1.5 * ring[0] / 2.0  # on drone 0's bearing, nearer the target
    clump[4] = [30.0, 0.0, 2.0]  # beyond the 4 m radius: neither crowded nor crowding
    got = bearing_crowding(clump, np.zeros(3), flying)
    np.testing.assert_allclose(got, [1.0, 1.0, 0.0, 0.0, 0.0], atol=1e-12)  # drones 2 and 3 still 72 degrees apart
    flying[1] = False  # a crashed drone no longer counts
    np.testing.assert_allclose(bearing_crowding(clump, np.zeros(3), flying)[0], 0.0, atol=1e-12)
    clump[2] = 2.0 * np.array([np.cos(0.6), np.sin(0.6), 1.0])  # 0.6 rad from drone 0: 1 - 0.6 / 1.257 short
    np.testing.assert_allclose(bearing_crowding(clump, np.zeros(3), flying)[2], 1 - 0.6 / (2 * np.pi / 5))
    # Three of eight drones in the episode (swarm_size_mix): an even ring of three is 120 degrees apart.
    three = np.stack([2 * np.cos([0.0, 1.5, 3.0]), 2 * np.sin([0.0, 1.5, 3.0]), np.full(3, 2.0)], axis=1)
    parked = np.column_stack([1e3 + 3.0 * np.arange(5), np.full(5, 1e3), np.full(5, 2.0)])
    present = np.arange(8) < 3
    got = bearing_crowding(np.vstack([three, parked]), np.zeros(3), present, swarm=3)
    np.testing.assert_allclose(got[:3], 1 - 1.5 / (2 * np.pi / 3)) and np.testing.assert_allclose(got[3:], 0.0)


def test_the_learners_term_weights_change_what_it_stores_and_nothing_else():
    n, w_avoid, w_form, w_encircle, w_ring = 2, 3.0, 2.0, 50.0, 30.0
    pool = state_pool(n)
    writer = DecisionWriter(pool, 1, n, gamma=GAMMA, reward_scale=0.1,
                            term_weights=(w_avoid, w_form, w_encircle, w_ring))
    obs = frame(0, 0, 0, rows=n)["state"][None]
    same_bearing = np.array([[[1.0, 0.0, 2.0], [3.0, 0.0, 2.0]]])  # both on the +x side of the target at 0
    info = {"agent_rewards": np.array([[100.0, -4.0]]), "crashed": np.zeros((1, n), bool),
            "reward_terms": {"avoid": np.array([[0.0, -20.0]]), "formation": np.array([[-4.0, -4.0]])},
            "positions": same_bearing, "target_position": np.zeros((1, 3))}
    writer.hold(np.zeros((1, n, 2), np.float32), {"state": obs})
    writer.write({"state": obs}, np.array([False]), np.array([False]), info)
    extra = (w_avoid - 1) * np.array([0.0, -20.0]) + (w_form - 1) * np.array([-4.0, -4.0]) - w_encircle * np.ones(n)
    extra -= w_ring * np.array([1 - 1.0 / 1.7, 0.0])  # drone 0 is 1 m from the target, 0.7 m inside the ring
    np.testing.assert_allclose(pool.reward[:n], 0.1 * (info["agent_rewards"][0] + extra))


def test_the_encircle_radius_sets_which_drones_count_bearings():
    n = 2
    info = {"agent_rewards": np.zeros((1, n)), "crashed": np.zeros((1, n), bool),
            "reward_terms": {"avoid": np.zeros((1, n)), "formation": np.zeros((1, n))},
            "positions": np.array([[[1.0, 0.0, 2.0], [3.0, 0.0, 2.0]]]), "target_position": np.zeros((1, 3))}
    stored = []
    for radius in (4.0, 2.0):  # both on one bearing; at 2 m the drone 3 m out is not counted, nor crowds
        pool = state_pool(n)
        writer = DecisionWriter(pool, 1, n, gamma=GAMMA, term_weights=(1.0, 1.0, 10.0, 0.0), encircle_radius=radius)
        obs = {"state": frame(0, 0, 0, rows=n)["state"][None]}
        writer.hold(np.zeros((1, n, 2), np.float32), obs)
        writer.write(obs, np.array([False]), np.array([False]), info)
        stored.append(pool.reward[:n].tolist())
    assert stored == [[-10.0, -10.0], [0.0, 0.0]]
    with pytest.raises(ValueError, match="encircle_radius=0.0 is not allowed"):
        OffPolicyConfig(encircle_radius=0.0)


@pytest.mark.parametrize("kw", [dict(algo="ppo"), dict(pool="independent")])
def test_a_swarm_size_mix_is_refused_where_no_shared_off_policy_pool_trains_it(kw):
    from swarm_mj.config import EnvConfig
    from swarm_mj.training.train_config import TrainConfig

    with pytest.raises(ValueError, match=r"env.swarm_size_mix=\[3, 5\] is not allowed"):
        TrainConfig(env=EnvConfig(swarm_size_mix=(3, 5)), **kw)


@pytest.mark.parametrize("kw", [dict(algo="ppo"), dict(pool="independent")])
def test_term_weights_are_refused_where_no_shared_off_policy_pool_stores_them(kw):
    from swarm_mj.training.train_config import TrainConfig

    with pytest.raises(ValueError, match="agent.encircle_weight=5.0 is not allowed"):
        TrainConfig(agent=OffPolicyConfig(encircle_weight=5.0), **kw)
