"""The shared experience pool: next-frame alignment, terminal flags, memory bound, refusal."""

import gymnasium as gym
import numpy as np
import pytest

from swarm_mj.rl.buffer import FramePool, StatePool, make_pool
from swarm_mj.train import EpisodeStats, Counters, store_step

HW = (8, 8)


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
    (last, not done) and termination (last and done)."""
    rng = np.random.default_rng(seed)
    for ep in range(episodes):
        lengths = rng.integers(1, length + 1, n_streams)
        for t in range(length):
            for s in range(n_streams):
                if t >= lengths[s]:
                    continue
                last = t == lengths[s] - 1
                pool.add(frame(s, ep, t), np.full((1, 2), t, np.float32), np.array([float(t)], np.float32),
                         frame(s, ep, t + 1), np.array([float(last and ep % 2 == 0)], np.float32),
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


def test_state_pool_round_trip_and_flags():
    pool = StatePool({"state": (18,)}, {"state": np.float32}, 2, capacity=50, seed=0)
    feed(pool, n_streams=2, episodes=10, length=6)
    b = pool.sample(500)
    np.testing.assert_array_equal(b.next_obs["state"][:, 2].numpy(), b.obs["state"][:, 2].numpy() + 1)


def test_crashed_drone_is_terminal_once_and_silent_after_and_truncation_bootstraps():
    n = 3
    space = gym.spaces.Dict({"state": gym.spaces.Box(-5, 5, (n, 18), np.float32)})
    pool = make_pool(space, gym.spaces.Box(-1, 1, (n, 2), np.float32), capacity=100)
    stats = EpisodeStats(np.zeros(1), np.zeros(1, int), np.ones((1, n), bool))
    counters = Counters()

    def step(t: int, crashed: list[bool], terminated: bool, truncated: bool, rounded_up: bool = False):
        obs = {"state": frame(0, 0, t, rows=n)["state"][None]}
        nxt = {"state": frame(0, 0, t + 1, rows=n)["state"][None]}
        info = {"agent_rewards": np.full((1, n), -1.0), "crashed": np.array([crashed]), "rounded_up": np.array([rounded_up])}
        infos = info | ({"final_info": info, "final_obs": np.array([{"state": nxt["state"][0]}], dtype=object)}
                        if terminated or truncated else {})
        counters.env_steps += 1
        return store_step(pool, stats, obs, np.zeros((1, n, 2), np.float32), nxt, np.array([-3.0]),
                          np.array([terminated]), np.array([truncated]), infos, counters, n,
                          reward_scale=0.5, crash_penalty=-10.0)

    step(0, [False, False, False], False, False)  # 3 rows
    step(1, [False, True, False], False, False)  # drone 1 crashes: its row is terminal
    step(2, [False, True, False], False, False)  # drone 1 writes nothing
    rows = step(3, [False, True, False], False, True)  # truncation: not terminal
    assert len(pool) == 3 + 3 + 2 + 2
    np.testing.assert_array_equal(pool.done[:10], [0, 0, 0, 0, 1, 0, 0, 0, 0, 0])
    # (agent reward + crash penalty on the crash step) * reward scale
    np.testing.assert_allclose(pool.reward[:10], [-0.5] * 4 + [-5.5] + [-0.5] * 5)
    assert rows and rows[0]["crashes"] == 1 and rows[0]["steps"] == 4
    assert stats.alive.all()  # reset for the next episode
    rows = step(4, [False, False, False], True, False, rounded_up=True)  # the round-up bootstraps
    assert rows[0]["success"] == 1
    np.testing.assert_array_equal(pool.done[10:13], [0, 0, 0])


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
