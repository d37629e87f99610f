"""bench/env_throughput.py's batched case runs and reports each rate beside its bare limits."""

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import pytest  # noqa: E402
from env_throughput import world_steps_per_second  # noqa: E402


def test_batched_case_reports_world_steps_and_their_cost_against_bare_physics():
    out = world_steps_per_second("state", "point_mass", None, worlds=3, steps=60, physics_threads=2)
    assert out["worlds"] == 3 and out["physics_threads"] == 2
    assert out["world_steps_per_s"] > 0 and out["bare_physics_steps_per_s"] > 0
    # The JSON's figures are rounded: their quotient matches the reported cost to rounding.
    assert out["cost_vs_bare_physics"] == pytest.approx(out["bare_physics_steps_per_s"] / out["world_steps_per_s"],
                                                        rel=0.01, abs=0.01)


@pytest.mark.parametrize("floor", ["checker", "plain"])
def test_batched_camera_case_reports_the_render_loops_too(floor):
    out = world_steps_per_second("pixels", "point_mass", {"camera_size": (16, 16), "camera_floor": floor}, worlds=2, steps=40)
    assert out["camera_floor"] == floor
    for name in ("bare_render", "plain_render"):
        ratio = out["world_steps_per_s"] / out[f"{name}_steps_per_s"]
        assert out[f"{name}_ratio"] > 0 and out[f"{name}_ratio"] == pytest.approx(ratio, rel=0.01, abs=0.002)


SHIPPED_STATE = Path(__file__).resolve().parents[1] / "results" / "state_quadrotor.pt"


def test_a_policys_recorded_actions_replay_its_own_flight():
    import gymnasium as gym
    import numpy as np
    import torch
    from env_throughput import policy_actions, policy_case

    import swarm_mj
    from swarm_mj.training.checkpoint import build_policy, load_checkpoint
    from swarm_mj.training.train_config import saved_action_repeat

    observation, dynamics, extra = policy_case(str(SHIPPED_STATE))
    assert (observation, dynamics) == ("state", "quadrotor") and extra["neighbour_velocities"]
    envs = gym.make_vec(swarm_mj.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                        observation=observation, dynamics=dynamics, **extra)
    actions = policy_actions(envs, str(SHIPPED_STATE), 12)
    ckpt = load_checkpoint(SHIPPED_STATE, map_location="cpu")
    act, repeat = build_policy(ckpt, torch.device("cpu")).act, saved_action_repeat(ckpt["train_config"])
    obs, _ = envs.reset(seed=0)
    for i, action in enumerate(actions):  # replayed from the same reset, each decision is the policy's own
        if i % repeat == 0:
            rows = {k: v.reshape(-1, *v.shape[2:]) for k, v in obs.items()}
            np.testing.assert_array_equal(np.asarray(act(rows, eval_mode=True), dtype=np.float32).reshape(action.shape),
                                          action)
        obs = envs.step(action)[0]
    envs.close()
    out = world_steps_per_second(observation, dynamics, extra, worlds=2, steps=40, policy=str(SHIPPED_STATE))
    assert out["actions"] == str(SHIPPED_STATE) and out["cost_vs_bare_physics"] > 0


def test_dagger_flights_bench_flies_the_shipped_camera_policy_on_each_world_count():
    from dagger_flights import Args, main

    student = Path(__file__).resolve().parents[1] / "results" / "pixels_quadrotor.pt"
    out = main(Args(student=str(student), worlds=(1, 2), steps=30, rounds=1, torch_threads=1))
    one, two = out["results"]
    assert (one["worlds"], two["worlds"], one["ratio_to_first"]) == (1, 2, 1.0)
    for r in (one, two):  # every world's episode runs to its end, so a round flies at least its steps
        assert r["env_steps_per_s"][0] > 0 and r["rounds"][0]["env_steps"] >= 30 and r["rounds"][0]["episodes"] >= r["worlds"]
    assert two["ratio_to_first"] == round(two["env_steps_per_s"][0] / one["env_steps_per_s"][0], 2)
