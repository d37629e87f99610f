"""The batched vector env (B worlds of one model in one process): it is the env id's vector entry point,
and it flies exactly what SyncVectorEnv over B single envs flies for the same seeds, autoresets and
infos included, in both autoreset modes and with cameras; train.py --num-worlds feeds the learner's pool
the rows that --num-envs does."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from configs import flat_config  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

import swarm_mj  # noqa: E402
from swarm_mj.envs.vector import RoundUpVectorEnv  # noqa: E402
from swarm_mj.training.learners import build_one  # noqa: E402
from swarm_mj.sim.worlds import available_cores  # noqa: E402
from swarm_mj.train import make_envs  # noqa: E402


def pair(worlds: int, mode: AutoresetMode, physics_threads: int | None = None, **kw):
    threads = {} if physics_threads is None else {"physics_threads": physics_threads}
    batched = gym.make_vec(swarm_mj.ENV_ID, num_envs=worlds, vectorization_mode="vector_entry_point",
                           autoreset_mode=mode, **threads, **kw)
    single = gym.make_vec(swarm_mj.ENV_ID, num_envs=worlds, vectorization_mode="sync",
                          vector_kwargs={"autoreset_mode": mode}, **kw)
    return batched, single


def assert_same(a, b, where: str) -> None:
    """Equal nested obs/info structures: same keys (masks included), same arrays."""
    if isinstance(b, tuple):
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{k}]")
    elif isinstance(b, dict):
        assert set(a) == set(b), f"{where}: keys differ by {set(a) ^ set(b)}"
        for key in b:
            assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(b, np.ndarray) and b.dtype == object:
        assert len(a) == len(b)
        for k, (x, y) in enumerate(zip(a, b)):
            assert (x is None) == (y is None), f"{where}[{k}]"
            if y is not None:
                assert_same(x, y, f"{where}[{k}]")
    else:
        np.testing.assert_array_equal(a, b, err_msg=where)


def test_make_vec_vector_entry_point_gives_the_batched_env():
    envs = gym.make_vec(swarm_mj.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", observation="state")
    assert isinstance(envs, RoundUpVectorEnv) and envs.num_envs == 3
    obs, info = envs.reset(seed=0)
    assert obs["state"].shape == (3, *envs.single_observation_space["state"].shape)
    assert envs.action_space.shape == (3, 5, 2) and info["positions"].shape == (3, 5, 3) and info["_positions"].all()
    envs.close()


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
@pytest.mark.parametrize("scenario", ["static", "evasive", "dynamic"])
def test_every_world_flies_the_single_envs_episodes_step_for_step(mode, scenario):
    # the dynamic target's episodes carry the mission order's slots too: they move with it, world by world
    batched, single = pair(3, mode, scenario=scenario, max_steps=40, observation="state",
                           mission_slots=scenario == "dynamic")
    assert_same(batched.reset(seed=11), single.reset(seed=11), "reset")
    rng = np.random.default_rng(0)
    ended = 0
    for t in range(130):  # three episodes a world at least, some of them ended by crashes
        actions = rng.uniform(-1, 1, batched.action_space.shape).astype(np.float32)
        got, want = batched.step(actions), single.step(actions)
        for name, a, b in zip(("obs", "reward", "terminated", "truncated", "info"), got, want):
            assert_same(a, b, f"step {t} {name}")
        ended += int((want[2] | want[3]).sum())
    assert ended >= 9
    batched.close()
    single.close()


@pytest.mark.parametrize("observation", ["state", "pixels"])
def test_without_autoreset_a_masked_reset_restarts_only_the_marked_worlds(observation):
    """AutoresetMode.DISABLED: the caller restarts ended worlds with reset(options={"reset_mask": ...}),
    each from its own seed, and every world flies what SyncVectorEnv over single envs flies."""
    kw = dict(observation=observation, max_steps=12, **({"camera_size": (16, 16)} if observation == "pixels" else {}))
    batched, single = pair(3, AutoresetMode.DISABLED, **kw)
    assert_same(batched.reset(seed=[4, 5, 6]), single.reset(seed=[4, 5, 6]), "reset")
    rng, restarts = np.random.default_rng(3), 0
    for t in range(40):
        actions = rng.uniform(-1, 1, batched.action_space.shape).astype(np.float32)
        got, want = batched.step(actions), single.step(actions)
        for name, a, b in zip(("obs", "reward", "terminated", "truncated", "info"), got, want):
            assert_same(a, b, f"step {t} {name}")
        ended = want[2] | want[3]
        if ended.any():
            seeds = [int(s) if e else None for s, e in zip(rng.integers(1000, size=3), ended)]
            got = batched.reset(seed=seeds, options={"reset_mask": ended.copy()})
            assert_same(got, single.reset(seed=seeds, options={"reset_mask": ended.copy()}), f"reset at {t}")
            for w in np.flatnonzero(ended):  # a restarted world's episode is the single env's for its seed
                alone = gym.make(swarm_mj.ENV_ID, **kw)
                np.testing.assert_array_equal(got[0]["state"][w], alone.reset(seed=seeds[w])[0]["state"])
                alone.close()
            restarts += int(ended.sum())
    assert restarts >= 6
    batched.close()
    single.close()


def test_a_bad_reset_mask_is_one_clear_error():
    envs = RoundUpVectorEnv(num_envs=2, observation="state", autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="reset every world first"):
        envs.reset(options={"reset_mask": np.array([True, False])})
    envs.reset(seed=0)
    for mask in (np.array([1, 0]), np.array([False, False]), np.array([True])):
        with pytest.raises(ValueError, match=r"reset_mask=.* is not allowed; expected a bool numpy array"):
            envs.reset(options={"reset_mask": mask})
    envs.close()


@pytest.mark.parametrize("threads", [1, 3, 0])
def test_threaded_quadrotor_physics_flies_the_single_envs_episodes(threads):
    """Each physics thread steps its own block of worlds: the batch still flies, bit for bit, what one
    single env per world flies (crashes included), whether one thread or three step the physics."""
    batched, single = pair(3, AutoresetMode.SAME_STEP, threads, dynamics="quadrotor", max_steps=30,
                           observation="state")
    assert batched.unwrapped.batch.sim.worlds.threads == (min(3, available_cores()) if threads == 0 else threads)
    assert_same(batched.reset(seed=5), single.reset(seed=5), "reset")
    rng = np.random.default_rng(2)
    for t in range(70):
        actions = rng.uniform(-1, 1, batched.action_space.shape).astype(np.float32)
        got, want = batched.step(actions), single.step(actions)
        for name, a, b in zip(("obs", "reward", "terminated", "truncated", "info"), got, want):
            assert_same(a, b, f"step {t} {name}")
    batched.close()
    single.close()


def test_cameras_render_each_world_from_its_own_state():
    batched, single = pair(2, AutoresetMode.SAME_STEP, observation="pixels", camera_size=(24, 24), max_steps=15)
    assert_same(batched.reset(seed=3), single.reset(seed=3), "reset")
    rng = np.random.default_rng(1)
    for t in range(20):
        actions = rng.uniform(-1, 1, batched.action_space.shape).astype(np.float32)
        got, want = batched.step(actions), single.step(actions)
        assert_same(got[0], want[0], f"step {t} obs")
    assert not np.array_equal(got[0]["gray"][0], got[0]["gray"][1])  # two different fields
    batched.close()
    single.close()


@pytest.mark.parametrize("kw, match", [(dict(num_envs=0), "num_envs=0"),
                                       (dict(num_envs=2, autoreset_mode="sometimes"), "autoreset_mode='sometimes'"),
                                       (dict(num_envs=2, physics_threads=-1), "physics_threads=-1")])
def test_bad_vector_arguments_are_one_clear_error(kw, match):
    with pytest.raises(ValueError, match=match):
        RoundUpVectorEnv(observation="state", **kw)


def test_a_wrong_action_shape_names_the_batch_shape():
    envs = RoundUpVectorEnv(num_envs=2, observation="state")
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(2, 5, 2\) \(worlds, num_drones, 2\)"):
        envs.step(np.zeros((5, 2)))
    envs.close()


def test_num_worlds_feeds_the_pool_what_num_envs_does():
    def pool_after(**kw):
        cfg = flat_config(obs="state", max_steps=30, batch_size=32, learning_starts=10**9, total_steps=100,
                          n_step=3, action_repeat=2, **kw)
        envs = make_envs(cfg)
        learner = build_one(cfg, envs.single_observation_space, envs.single_action_space, torch.device("cpu"))
        learner.reseed(5)
        obs, _ = envs.reset(seed=[21, 22, 23])
        for _ in range(70):  # past the first episode ends: autoreset rows are cut the same way
            actions = learner.explore(obs)
            next_obs, _, terminated, truncated, infos = envs.step(actions)
            learner.observe(obs, actions, next_obs, terminated, truncated, infos)
            obs = next_obs
        envs.close()
        state = learner.pool.state_dict()
        return {k: v[: len(learner.pool)] for k, v in state.items() if k != "_meta"}

    batched, processes = pool_after(num_worlds=3), pool_after(num_envs=3)
    assert batched.keys() == processes.keys() and len(batched["reward"]) > 0
    for key in processes:
        np.testing.assert_array_equal(batched[key], processes[key], err_msg=key)


def test_num_worlds_and_num_envs_together_are_refused():
    with pytest.raises(ValueError, match="num_envs=2 with num_worlds=4"):
        flat_config(obs="state", num_envs=2, num_worlds=4)
