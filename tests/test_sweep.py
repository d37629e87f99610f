"""Sweeps as Ray tasks (bench/sweep.py, bench/compare.py --jobs): every seed trains in its own directory,
a finished run is skipped, an unfinished one resumes from its checkpoint."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from configs import flat_config
from procs import kill_tree

from swarm_mj.training.checkpoint import load_checkpoint
from swarm_mj.training.sweep import pending
from swarm_mj.train import train

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import sweep  # noqa: E402


def tiny(tmp_path, name: str, total: int):
    return flat_config(env_id="FakeSwarm-v0", obs="state", num_drones=2, max_steps=20, total_steps=total,
                       learning_starts=40, batch_size=16, checkpoint_every=40, torch_threads=1,
                       out=str(tmp_path / name))


def test_pending_skips_finished_runs_and_resumes_the_rest(tmp_path):
    import fake_swarm  # noqa: F401  (registers FakeSwarm-v0)

    train(tiny(tmp_path, "done", 80))
    todo = pending([tiny(tmp_path, "done", 80), tiny(tmp_path, "done", 120), tiny(tmp_path, "new", 80)])
    assert [(Path(c.out).name, c.total_steps, c.resume) for c in todo] == [
        ("done", 120, str(tmp_path / "done")), ("new", 80, None)]


@pytest.mark.xdist_group("ray")  # one local Ray at a time (tests/conftest.py)
def test_a_seed_sweep_trains_each_seed_as_a_ray_task_then_skips_them(tmp_path):
    flags = ["--", "state", "--total-steps", "300", "--env.max-steps", "50", "--agent.learning-starts", "200",
             "--agent.batch-size", "32"]
    done = sweep.main(["--seeds", "0", "1", "--jobs", "2", "--out", str(tmp_path), *flags])
    assert sorted(Path(d).name for d in done) == ["seed0", "seed1"]
    for seed in (0, 1):
        policy = load_checkpoint(tmp_path / f"seed{seed}" / "policy.pt")
        assert policy["counters"]["env_steps"] == 300 and policy["train_config"]["seed"] == seed
    assert sweep.main(["--seeds", "0", "1", "--jobs", "2", "--out", str(tmp_path), *flags]) == []


@pytest.mark.xdist_group("ray")
def test_a_stopped_sweep_checkpoints_every_running_run_before_it_exits(tmp_path):
    """SIGTERM to the driver: each running task gets Ray's KeyboardInterrupt and checkpoints where it is
    (a checkpoint written after the signal; periodic ones come every 1,000 env steps) before Ray shuts
    down. The driver runs as a background job does (`nohup ... &`): SIGINT ignored, and so in Ray's
    workers. A stop landing in a periodic checkpoint's write is held until the write is done, so the
    stop's checkpoint may carry that one's step count: the test reads when it was written, not its step."""
    flags = ["state", "--total-steps", "100000", "--env.max-steps", "50", "--agent.learning-starts", "200",
             "--agent.batch-size", "32", "--checkpoint-every", "1000"]
    env = os.environ | {"TQDM_DISABLE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, str(ROOT / "bench" / "sweep.py"), "--seeds", "0", "1", "--jobs", "2",
                             "--out", str(tmp_path), "--", *flags], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    latest = [tmp_path / f"seed{s}" / "checkpoints" / "latest.pt" for s in (0, 1)]
    try:
        # About 35 s on a quiet 2-core machine; beside other jobs on the same cores it has taken over 240 s.
        deadline = time.time() + 600
        while not all(p.is_file() for p in latest):  # both runs are past their first periodic checkpoint
            ended = proc.poll() is not None
            if ended or time.time() > deadline:
                kill_tree(proc)
                out, err = proc.communicate(timeout=30)
                pytest.fail(f"the sweep {'ended' if ended else 'wrote no checkpoint in 600 s'}:\n{(out + err)[-3000:]}")
            time.sleep(0.2)
        time.sleep(2)  # flying on towards the next one, at 2,000 env steps
        signalled = time.time()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=300)  # Ray's stop has taken over 120 s beside a training on the same cores
    finally:
        kill_tree(proc)
    assert proc.returncode != 0 and "stopped; the same command resumes" in err, err[-3000:]
    for path in latest:
        steps = load_checkpoint(path)["counters"]["env_steps"]
        assert path.stat().st_mtime > signalled and 1000 <= steps < 100_000, (path, steps)
        assert not (path.parent.parent / "policy.pt").exists()
