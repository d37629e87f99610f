"""The suite runs on pytest-xdist workers (pyproject's addopts: `-n auto --dist loadgroup`).

The tests are single-threaded Python, MuJoCo and tiny torch updates, so a worker a core roughly divides
the suite's time by the cores; more than 4 buys little and costs a torch and MuJoCo import each. Tests
that start a local Ray carry `pytest.mark.xdist_group("ray")`: one worker runs them in turn, so two
Ray heads never compete for the same two cores and their timed waits hold. `-n 0` runs it all in one process.
"""

import os

import pytest

# Idle OpenMP threads sleep instead of spinning: each worker's torch shares the cores with the others.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def pytest_xdist_auto_num_workers(config) -> int:
    return max(1, min(4, len(os.sched_getaffinity(0))))


@pytest.fixture
def one_torch_thread():
    """Torch on one thread for the test, then as it was: a flown episode's float sums, and so a marginal episode,
    depend on the thread count, and the recorded episodes were flown on one (results/eval_*)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
