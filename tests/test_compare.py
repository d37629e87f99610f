"""bench/compare.py's bookkeeping: which runs it trains, resumes or skips, and its flag check."""

import dataclasses
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import compare  # noqa: E402

from swarm_mj.rl.sweep import trained_steps  # noqa: E402
from swarm_mj.train import train  # noqa: E402


def test_jobs_must_be_a_positive_integer():
    with pytest.raises(ValueError, match="jobs=0"):
        compare.CompareConfig(jobs=0)


def test_a_finished_run_is_skipped_and_a_larger_budget_continues_it(tmp_path):
    cfg = compare.CompareConfig(total_steps=200, seeds=(0,), out=str(tmp_path), max_steps=50, learning_starts=100,
                                batch_size=32, checkpoint_every=100)
    method = compare.Method("sac", "static")
    train(dataclasses.replace(compare.train_config(cfg, method, 0), torch_threads=1))
    assert compare.pending_runs(cfg, [method]) == []

    (more,) = compare.pending_runs(dataclasses.replace(cfg, total_steps=300), [method])
    assert more.resume == str(method.run_dir(tmp_path, 0)) and more.total_steps == 300


def test_with_jobs_the_runs_train_as_ray_tasks(tmp_path):
    cfg = compare.CompareConfig(total_steps=200, seeds=(0, 1), out=str(tmp_path), max_steps=50, learning_starts=100,
                                batch_size=32, checkpoint_every=100, jobs=2)
    methods = [compare.Method("ddpg", "static")]
    compare.train_all(cfg, methods)
    for seed in (0, 1):
        assert trained_steps(methods[0].run_dir(tmp_path, seed)) == 200
    assert compare.pending_runs(cfg, methods) == []
