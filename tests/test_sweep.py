"""Sweeps as Ray tasks (bench/sweep.py, bench/compare.py --jobs): every seed trains in its own directory,
a finished run is skipped, an unfinished one resumes from its checkpoint."""

import sys
from pathlib import Path

import pytest
from configs import flat_config

from swarm_mj.rl.checkpoint import load_checkpoint
from swarm_mj.rl.sweep import pending
from swarm_mj.train import train

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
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
