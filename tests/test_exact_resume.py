"""A stopped run goes on exactly where it stopped: the envs' get_state / set_state, and a run stopped and
resumed with its pool (--save-pool) training the same networks as one never stopped, weight for weight."""

import os
import signal
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from configs import flat_config

import swarm_mj  # noqa: F401  (registers the env)
import swarm_mj.train as loop

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from exact_resume import episodes, largest_difference  # noqa: E402  (policy.pt against policy.pt)
from swarm_mj.training import loop_state
from swarm_mj.training.checkpoint import load_checkpoint
from swarm_mj.train import train

# Two drones 0.7 m apart, pushed into each other: a crash (a held drone) before the state is taken.
CLOSE = {"drones": [[-12.0, 0.0], [-11.3, 0.0], [-12.0, 4.0], [-12.0, -4.0], [-16.0, 0.0]],
         "obstacles": [[-8.0, 7.0], [-8.0, -7.0], [0.0, 7.0], [0.0, -7.0]], "target": [-2.0, 0.0]}


def actions(shape, steps: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    out = [rng.uniform(-1, 1, shape).astype(np.float32) for _ in range(steps)]
    for a in out[:10]:
        a[..., :2, :] = [[1.0, 0.0], [-1.0, 0.0]]  # the first two drones fly at each other
    return out


def fly(env, acts, vector: bool) -> list:
    """Each step's (obs, reward, terminated, truncated, positions); a single env is reset where it ends."""
    flown = []
    for a in acts:
        obs, reward, terminated, truncated, info = env.step(a)
        flown.append((obs, reward, terminated, truncated, info["positions"]))
        if not vector and (terminated or truncated):
            env.reset()
    return flown


@pytest.mark.parametrize("kw, vector", [
    (dict(scenario="dynamic", observation="state", dynamics="quadrotor"), False),
    (dict(scenario="evasive", observation="state", dynamics="point_mass"), False),
    (dict(scenario="dynamic", observation="state", dynamics="quadrotor"), True),
    (dict(scenario="static", observation="pixels", dynamics="quadrotor", num_cameras=3, camera_fovy_deg=120.0,
          camera_size=(40, 40), render_every=4, visible_hulls=True), True),
    (dict(scenario="static", observation="pixels", dynamics="quadrotor", num_cameras=3, camera_fovy_deg=120.0,
          camera_size=(40, 40), render_every=4, mission_slots=True, mission_route=True, route_map="depth"), False),
])
def test_an_env_given_another_envs_state_flies_on_exactly_as_it_would(kw, vector):
    kw = kw | {"max_steps": 30}  # episodes end, and the next ones are drawn, after the state is taken
    make = (lambda: gym.make_vec(swarm_mj.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", **kw)) \
        if vector else (lambda: gym.make(swarm_mj.ENV_ID, **kw))
    first = make()
    first.reset(seed=3, options=CLOSE)
    acts = actions(first.action_space.shape, 70)
    fly(first, acts[:17], vector)  # mid-episode, mid-render cycle
    holder = first if vector else first.unwrapped
    assert holder.get_state()["batch"]["crashed"].any(), "the state should hold a crashed drone"
    state = holder.get_state()
    expected = fly(first, acts[17:], vector)
    second = make()
    second.reset(seed=99)
    (second if vector else second.unwrapped).set_state(state)
    for step, (want, got) in enumerate(zip(expected, fly(second, acts[17:], vector))):
        for key in want[0]:
            assert np.array_equal(want[0][key], got[0][key]), (step, key)
        for a, b in zip(want[1:], got[1:]):
            assert np.array_equal(a, b), step
    first.close()
    second.close()


def test_a_state_from_another_number_of_worlds_is_refused():
    kw = dict(observation="state", dynamics="point_mass")
    two = gym.make_vec(swarm_mj.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", **kw)
    three = gym.make_vec(swarm_mj.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    two.reset(seed=0)
    three.reset(seed=0)
    with pytest.raises(ValueError, match="2 worlds is not allowed here; this env has 3"):
        three.set_state(two.get_state())


BASE = dict(obs="state", dynamics="quadrotor", scenario="dynamic", max_steps=60, total_steps=400, learning_starts=120,
            batch_size=32, checkpoint_every=100, updates_per_step=0.5, save_pool=True, torch_threads=1,
            eval_every=10**9)
CASES = {  # each stopped mid-episode and mid-decision (action_repeat 4), PPO mid-rollout
    "sac, mirror, n-step": dict(mirror=True),
    "sac, 2 batched worlds of cameras": dict(obs="pixels", num_cameras=3, camera_fovy_deg=120.0, camera_size=(40, 40),
                                             render_every=4, visible_hulls=True, num_worlds=2, total_steps=200,
                                             learning_starts=60),
    "ppo": dict(algo="ppo", rollout_steps=50, total_steps=300),
    "ddpg, a pool per drone": dict(algo="ddpg", pool="independent"),
    "sac, 2 env processes": dict(num_envs=2, total_steps=300),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_run_stopped_and_resumed_trains_the_same_networks_as_one_never_stopped(tmp_path, case, capsys):
    config = lambda name, **kw: flat_config(**(BASE | CASES[case] | {"out": str(tmp_path / name)} | kw))  # noqa: E731
    whole = train(config("whole"))
    envs = CASES[case].get("num_worlds", 1) * CASES[case].get("num_envs", 1)
    stopped = train(config("stopped", total_steps=170 if envs == 1 else 90))
    assert (stopped / "checkpoints" / loop_state.FILE).is_file()
    capsys.readouterr()
    train(config("stopped", resume=str(stopped)))
    said = capsys.readouterr().out
    assert "episodes in flight at env step" in said and ("with the saved pool" in said) == (case != "ppo")
    assert largest_difference(whole, stopped) == 0.0
    assert episodes(whole) == episodes(stopped)


def test_without_the_episodes_in_flight_a_resumed_run_goes_another_way(tmp_path):
    config = lambda name, **kw: flat_config(**(BASE | {"out": str(tmp_path / name)} | kw))  # noqa: E731
    whole = train(config("whole"))
    stopped = train(config("stopped", total_steps=170))
    (stopped / "checkpoints" / loop_state.FILE).unlink()  # as a run on Ray workers, or from before this file
    train(config("stopped", resume=str(stopped)))
    assert largest_difference(whole, stopped) > 0.0


def test_a_sigterm_inside_a_step_stops_after_it_and_the_resumed_run_is_exact(tmp_path, monkeypatch):
    config = lambda name, **kw: flat_config(**(BASE | {"out": str(tmp_path / name)} | kw))  # noqa: E731
    whole = train(config("whole"))
    real = loop.record_episodes

    def terminate_mid_step(stats, reward, terminated, truncated, infos, counters):
        if counters.env_steps == 213:  # mid-episode, mid-decision, between the pool's write and the logs
            os.kill(os.getpid(), signal.SIGTERM)  # as a scheduler's preemption would
        return real(stats, reward, terminated, truncated, infos, counters)

    monkeypatch.setattr(loop, "record_episodes", terminate_mid_step)
    stopped = train(config("stopped"))
    assert load_checkpoint(stopped / "checkpoints" / "latest.pt")["counters"]["env_steps"] == 213
    monkeypatch.setattr(loop, "record_episodes", real)
    train(config("stopped", resume=str(stopped)))
    assert largest_difference(whole, stopped) == 0.0
    assert episodes(whole) == episodes(stopped)


def test_the_cost_bench_sets_the_loop_state_beside_the_checkpoint_it_rides_with():
    import loop_state_cost

    cases = loop_state_cost.main(loop_state_cost.Args(repeats=1, steps=5))["cases"]
    assert set(cases) == set(loop_state_cost.CASES)
    for case in cases.values():
        assert case["loop_state_bytes"] > 0 and case["checkpoint_bytes"] > 0
        assert case["loop_state_over_checkpoint_time"] == pytest.approx(case["loop_state_ms"] / case["checkpoint_ms"])
    # 8 worlds of camera frames in flight weigh more than one world's state
    assert cases["pixels preset's cameras, 8 worlds"]["loop_state_bytes"] > cases["state preset, 1 world"]["loop_state_bytes"]


def test_a_run_resumed_on_another_number_of_worlds_starts_fresh_episodes(tmp_path, capsys):
    config = lambda **kw: flat_config(**(BASE | {"out": str(tmp_path / "run"), "num_worlds": 2} | kw))  # noqa: E731
    stopped = train(config(total_steps=100))
    train(config(num_worlds=3, total_steps=160, resume=str(stopped)))
    assert "holds 2 envs of RoundUpVectorEnv, this run has 3 of RoundUpVectorEnv" in capsys.readouterr().out
    assert load_checkpoint(stopped / "policy.pt")["counters"]["env_steps"] >= 160


def test_a_run_that_crashed_goes_on_from_its_last_checkpoint_and_tensorboard_shows_each_step_once(tmp_path, monkeypatch):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    real = loop.record_episodes

    def die_mid_episode(stats, reward, terminated, truncated, infos, counters):
        if counters.env_steps == 250:  # after the checkpoint at 200 and the episode that ended at 240
            raise RuntimeError("the machine went away")  # no final checkpoint, as with kill -9 or an OOM kill
        return real(stats, reward, terminated, truncated, infos, counters)

    config = lambda **kw: flat_config(**(BASE | {"out": str(tmp_path / "run"), "checkpoint_every": 200} | kw))  # noqa: E731
    monkeypatch.setattr(loop, "record_episodes", die_mid_episode)
    with pytest.raises(RuntimeError, match="went away"):
        train(config())
    monkeypatch.setattr(loop, "record_episodes", real)
    run = train(config(resume=str(tmp_path / "run")))
    events = EventAccumulator(str(run / "tb"))
    events.Reload()
    steps = [e.step for e in events.Scalars("episode/team_return")]
    assert steps == [60, 120, 180, 240, 300, 360]  # 240 once, though logged before the crash and again after
    whole = train(config(out=str(tmp_path / "whole")))  # and it went on from its last checkpoint exactly
    assert largest_difference(whole, run) == 0.0 and episodes(whole) == episodes(run)


def test_the_bench_stops_a_run_by_sigterm_resumes_it_and_finds_it_equal_to_one_never_stopped(tmp_path):
    import json

    import exact_resume

    small = BASE | {"total_steps": 600, "checkpoint_every": 200, "save_pool": False, "out": str(tmp_path / "x")}
    (tmp_path / "config.json").write_text(json.dumps(flat_config(**small).to_dict()))
    result = exact_resume.main(exact_resume.Args(str(tmp_path), stop_at=300, out=str(tmp_path / "out"), poll=0.1,
                                                 reference=None))
    assert 300 <= result["stopped_at_env_step"] < 600  # stopped where it was told, not at the end
    assert result["largest_weight_difference"] == 0.0 and result["same_episodes"]


def test_a_pettingzoo_env_given_another_ones_state_flies_on_exactly_as_it_would():
    kw = dict(scenario="dynamic", observation="state", dynamics="quadrotor", max_steps=40)
    first, second = swarm_mj.parallel_env(**kw), swarm_mj.parallel_env(**kw)
    first.reset(seed=3, options=CLOSE)
    second.reset(seed=99)
    acts = actions(first.unwrapped.action_space.shape, 30)
    by_agent = lambda env, a: {name: a[i] for i, name in enumerate(env.possible_agents) if name in env.agents}  # noqa: E731
    for a in acts[:12]:
        first.step(by_agent(first, a))
    assert len(first.agents) < len(first.possible_agents), "a crashed drone should have left the agents"
    second.set_state(first.get_state())
    for a in acts[12:]:
        if not first.agents:
            break
        want, got = first.step(by_agent(first, a)), second.step(by_agent(second, a))
        assert want[1] == got[1] and want[2] == got[2] and first.agents == second.agents
        for agent in want[0]:
            assert np.array_equal(want[0][agent]["state"], got[0][agent]["state"])
