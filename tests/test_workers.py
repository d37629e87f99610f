"""Ray rollout workers (train.py --workers K): a worker's chunk is exactly what the in-process loop writes
to its pool, it flies the learner's weights (the version counter), a restarted worker's streams are cut;
through Ray, a 2-worker run trains, a run whose worker is killed finishes, SIGTERM checkpoints a run
that resumes with another number of workers, and a worker that cannot start is one error line."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
import torch
from configs import flat_config
from procs import kill_tree

from swarm_mj.rl.buffer import make_pool
from swarm_mj.training.checkpoint import load_checkpoint
from swarm_mj.training.learners import build_one
from swarm_mj.training.workers import RolloutWorker
from swarm_mj.train import make_envs

ROOT = Path(__file__).resolve().parents[1]


def small(**kw):
    base = dict(obs="state", max_steps=40, batch_size=32, learning_starts=100, torch_threads=1, total_steps=400,
                checkpoint_every=100, log_every=50, n_step=3, action_repeat=4)
    return flat_config(**base | kw)


def pool_rows(pool) -> dict[str, np.ndarray]:
    return {k: v[: len(pool)] for k, v in pool.state_dict().items() if k != "_meta"}


@pytest.mark.parametrize("width", [dict(num_envs=2), dict(num_worlds=2)])
def test_a_workers_chunk_is_what_the_in_process_loop_writes_to_its_pool(width):
    cfg = small(**width)
    worker = RolloutWorker(cfg.to_dict(), index=0)
    worker.start(123)
    chunk = worker.collect(60)

    # The in-process loop's acting and writing, from the same seeds (RolloutWorker.start's order).
    envs = make_envs(cfg)
    learner = build_one(cfg, envs.single_observation_space, envs.single_action_space, torch.device("cpu"))
    learner.learning_starts = 10**9  # only the writing is compared
    rng = np.random.default_rng(123)
    learner.reseed(int(rng.integers(2**31)))
    obs, _ = envs.reset(seed=[int(s) for s in rng.integers(0, 2**31, 2)])
    for _ in range(60):
        actions = learner.explore(obs)
        next_obs, _, terminated, truncated, infos = envs.step(actions)
        learner.observe(obs, actions, next_obs, terminated, truncated, infos)
        obs = next_obs

    replayed = make_pool(envs.single_observation_space, envs.single_action_space, 10_000, n_step=3)
    for call in chunk.transitions:
        replayed.add(*call)
    assert chunk.env_steps == 120 and chunk.version == 0 and len(replayed) > 0
    expected, got = pool_rows(learner.pool), pool_rows(replayed)
    assert expected.keys() == got.keys()
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key], err_msg=key)
    worker.close()
    envs.close()


def test_worker_streams_are_offset_by_its_index_and_cover_its_drones():
    cfg = small(num_envs=2, num_drones=3)
    worker = RolloutWorker(cfg.to_dict(), index=1)
    chunk = worker.collect(40)
    streams = np.concatenate([call[-1] for call in chunk.transitions])
    assert list(chunk.streams) == list(range(6, 12))  # worker 1 of 2 worlds x 3 drones
    assert set(streams.tolist()) == set(range(6, 12))
    worker.close()


@pytest.mark.parametrize("algo", ["sac", "ddpg"])
def test_the_worker_flies_the_weights_of_the_version_it_reports(algo):
    cfg = small(algo=algo)
    worker = RolloutWorker(cfg.to_dict(), index=0)
    envs = make_envs(cfg)
    learner = build_one(cfg, envs.single_observation_space, envs.single_action_space, torch.device("cpu"))
    batch = {k: torch.as_tensor(np.stack([s.sample() for _ in range(32)])).flatten(0, 1)
             for k, s in envs.single_observation_space.spaces.items()}
    with torch.no_grad():  # a learner whose actor differs from the worker's fresh one
        for p in learner.agent.actor.parameters():
            p.add_(0.1 * torch.randn_like(p))
    weights = {k: v.clone() for k, v in learner.agent.actor.state_dict().items()}
    assert worker.collect(4).version == 0  # no update yet: uniform random actions, as in-process
    chunk = worker.collect(4, weights, version=7)
    assert chunk.version == 7
    obs = {k: v.numpy() for k, v in batch.items()}
    np.testing.assert_array_equal(worker.learner.agent.act(obs, eval_mode=True), learner.agent.act(obs, eval_mode=True))
    worker.close()
    envs.close()


@pytest.mark.parametrize("kind", ["state", "frames"])
def test_cut_streams_starts_a_new_episode_instead_of_linking_to_a_lost_one(kind):
    import gymnasium as gym

    box = gym.spaces.Box(-1, 1, (2, 3), np.float32)
    spaces = {"state": box} | ({"gray": gym.spaces.Box(0, 255, (2, 4, 4), np.uint8)} if kind == "frames" else {})
    obs_space, act_space = gym.spaces.Dict(spaces), gym.spaces.Box(-1, 1, (2, 2), np.float32)
    pool = make_pool(obs_space, act_space, 100, n_step=2)

    def add(value: float, stream: int) -> None:
        o = {k: np.full((1, *s.shape[1:]), value, s.dtype) for k, s in obs_space.spaces.items()}
        n = {k: np.full((1, *s.shape[1:]), value + 1, s.dtype) for k, s in obs_space.spaces.items()}
        pool.add(o, np.zeros((1, 2), np.float32), np.ones(1, np.float32), n, np.full(1, 0.5, np.float32),
                 np.zeros(1, bool), np.array([stream]))

    add(1.0, stream=4)  # the old process's last transition: its episode never ended
    pool.cut_streams([4])
    add(10.0, stream=4)  # the restarted worker's first
    batch = pool.sample(64)
    assert set(batch.obs["state"][:, 0].tolist()) == {1.0, 10.0}  # the new episode's own first observation
    first = batch.obs["state"][:, 0] == 1.0
    assert torch.all(batch.discount[first] == 0.5)  # no second step borrowed from the new episode
    assert torch.all(batch.next_obs["state"][first, 0] == 2.0)


# ---- through Ray: each run starts its own local Ray (a few seconds) in a subprocess -------------------
@pytest.fixture
def launch():
    """Starts train.py; whatever a test leaves running (a failed assert, a timeout) is killed with its Ray
    processes at teardown, so one failure does not leave a training run starving the tests after it."""
    started: list[subprocess.Popen] = []

    def start(*args: str) -> subprocess.Popen:
        env = os.environ | {"TQDM_DISABLE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *args], cwd=ROOT, env=env, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        kill_tree(proc)


@pytest.fixture
def train_cli(launch):
    def start(out: Path, *flags: str) -> subprocess.Popen:
        return launch("state", "--total-steps", "2000", "--agent.learning-starts", "500", "--agent.batch-size", "64",
                      "--env.max-steps", "100", "--checkpoint-every", "200", "--worker-steps", "20", "--out", str(out),
                      *flags)

    return start


def wait_for(predicate, proc: subprocess.Popen, timeout: float = 180.0) -> None:
    deadline = time.time() + timeout
    while not predicate():
        assert proc.poll() is None, "".join(proc.communicate())[-3000:]
        assert time.time() < deadline, "timed out"
        time.sleep(0.2)


def workers_of(proc: subprocess.Popen) -> list[psutil.Process]:
    return [p for p in psutil.Process(proc.pid).children(recursive=True) if "RolloutWorker" in " ".join(p.cmdline())]


@pytest.mark.xdist_group("ray")
def test_two_workers_train_into_one_pool_with_the_learners_weights(tmp_path, train_cli):
    out = tmp_path / "run"
    proc = train_cli(out, "--workers", "2", "--push-every", "5")
    log = "".join(proc.communicate(timeout=300))
    assert proc.returncode == 0, log[-3000:]
    policy = load_checkpoint(out / "policy.pt")
    fleet = json.loads((out / "workers.json").read_text())
    assert policy["counters"]["env_steps"] >= 2000 and policy["agent"]["num_updates"] > 0
    assert fleet["restarts"] == 0 and all(steps > 0 for steps in fleet["env_steps_by_worker"])
    assert sum(fleet["env_steps_by_worker"]) == policy["counters"]["env_steps"]
    # A chunk is flown with weights about three chunks of updates (two queued on each of two workers) plus
    # push_every behind; weights never pushed would lag by all ~475 updates.
    per_chunk = 0.25 * 20
    assert fleet["mean_policy_lag"] <= 3 * per_chunk + 5 + per_chunk
    assert fleet["max_policy_lag"] < policy["agent"]["num_updates"] / 2
    assert len((out / "metrics.csv").read_text().splitlines()) > 10  # episodes from both workers, renumbered


@pytest.mark.xdist_group("ray")
def test_a_killed_worker_is_restarted_and_the_run_finishes(tmp_path, train_cli):
    out = tmp_path / "run"
    proc = train_cli(out, "--workers", "1", "--total-steps", "2000")  # one worker: only its restart can finish the run
    wait_for(lambda: (out / "checkpoints" / "latest.pt").is_file() and workers_of(proc), proc)
    workers_of(proc)[0].kill()  # as the OOM killer or a crashed GL driver would
    log = "".join(proc.communicate(timeout=300))
    assert proc.returncode == 0, log[-3000:]
    fleet = json.loads((out / "workers.json").read_text())
    assert fleet["restarts"] == 1
    assert load_checkpoint(out / "policy.pt")["counters"]["env_steps"] >= 2000


@pytest.mark.xdist_group("ray")
def test_sigterm_checkpoints_a_run_with_workers_and_resume_finishes_it_with_fewer(tmp_path, train_cli, launch):
    out = tmp_path / "run"
    proc = train_cli(out, "--workers", "2", "--total-steps", "100000")
    wait_for(lambda: (out / "checkpoints" / "latest.pt").is_file() and len(workers_of(proc)) == 2, proc)
    fleet = workers_of(proc)
    proc.send_signal(signal.SIGTERM)
    log = "".join(proc.communicate(timeout=120))
    assert proc.returncode == 0, log[-3000:]
    assert "interrupted: saving a checkpoint" in log and not (out / "policy.pt").exists()
    stopped = load_checkpoint(out / "checkpoints" / "latest.pt")["counters"]["env_steps"]
    assert 0 < stopped < 100_000
    gone, alive = psutil.wait_procs(fleet, timeout=30)
    assert not alive  # the workers stop with the driver

    total = stopped + 400
    resumed = launch("--resume", str(out), "--workers", "1", "--total-steps", str(total))
    log = "".join(resumed.communicate(timeout=300))
    assert resumed.returncode == 0, log[-3000:]
    assert load_checkpoint(out / "policy.pt")["counters"]["env_steps"] >= total


@pytest.mark.xdist_group("ray")
def test_a_worker_that_cannot_start_ends_the_run_with_one_error_line(tmp_path, launch):
    proc = launch("state", "--workers", "1", "--env-id", "nosuch/Env-v0", "--out", str(tmp_path / "run"))
    stderr = proc.communicate(timeout=180)[1]
    assert proc.returncode == 2
    last = stderr.strip().splitlines()[-1]  # above it, Ray relays the worker's own traceback
    assert last.startswith("train.py: error: a rollout worker could not start:") and "nosuch" in last, stderr[-2000:]
