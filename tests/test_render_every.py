"""`render_every`: pixel frames rendered every k steps (and on the last), repeated in between, and
identical to the every-step frames wherever they are rendered."""

import gymnasium as gym
import numpy as np
import pytest
from configs import flat_config

import swarm_mj
from swarm_mj.config import EnvConfig, fresh_frame_every


def rollout(render_every: int, steps: int, max_steps: int = 600) -> list[dict]:
    env = gym.make(swarm_mj.ENV_ID, observation="pixels", dynamics="point_mass", camera_size=(32, 32),
                   max_steps=max_steps, render_every=render_every)
    obs, _ = env.reset(seed=3)
    frames = [obs]
    for _ in range(steps):
        obs, *_ = env.step(np.tile([1.0, 0.0], (5, 1)).astype(np.float32))
        frames.append(obs)
    env.close()
    return frames


def test_frames_are_rendered_every_k_steps_and_repeated_in_between():
    every, sparse = rollout(1, 8), rollout(4, 8)
    assert not np.array_equal(every[3]["depth"], every[0]["depth"])  # the drones did move in 3 steps
    for t in range(9):
        fresh = t - t % 4
        for key in ("gray", "depth"):
            np.testing.assert_array_equal(sparse[t][key], every[fresh][key], err_msg=f"{key} at step {t}")
        np.testing.assert_array_equal(sparse[t]["state"], every[t]["state"])  # state is always current


def test_the_last_step_of_an_episode_is_always_rendered():
    every, sparse = rollout(1, 6, max_steps=6), rollout(4, 6, max_steps=6)
    np.testing.assert_array_equal(sparse[6]["depth"], every[6]["depth"])  # truncated at 6, not a multiple of 4
    np.testing.assert_array_equal(sparse[5]["depth"], every[4]["depth"])


@pytest.mark.parametrize("value", [0, -4, 1.5, True])
def test_bad_render_every_is_refused(value):
    with pytest.raises(ValueError, match=f"render_every={value!r}"):
        EnvConfig(render_every=value)


def test_render_every_must_divide_the_action_repeat():
    with pytest.raises(ValueError, match="render_every=3 is not allowed with action_repeat=4"):
        flat_config(render_every=3)
    assert flat_config(render_every=2).env.render_every == 2


@pytest.mark.parametrize("action_repeat, render_every, fresh", [(2, 4, 2), (4, 4, 4), (8, 4, 4), (3, 4, 1), (1, 2, 1)])
def test_a_policy_deciding_every_k_steps_renders_a_frame_for_each_decision(action_repeat, render_every, fresh):
    """The cameras render at least as often as asked, and on every step a decision is made, so TrainConfig's
    rule (render_every divides the action repeat) holds for what fresh_frame_every gives."""
    got = fresh_frame_every(action_repeat, render_every)
    assert got == fresh and action_repeat % got == 0 and render_every % got == 0
