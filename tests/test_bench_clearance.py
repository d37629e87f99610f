"""bench/clearance_bound.py: the shortest path that keeps clear of the grown obstacles is the geometry's, and the
ring bound along such paths is the evaluation's bound when nothing stands in the way."""

import json
import math
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from clearance_bound import GrownObstacles, main  # noqa: E402

from swarm_mj.metrics import kinematic_ring_bound  # noqa: E402


def test_the_path_round_a_disc_is_two_tangents_and_the_arc_between():
    d, r = 6.0, 3.2
    discs = GrownObstacles(np.array([[0.0, 0.0]]), r)
    around = discs.path_length(np.array([[-d, 0.0]]), np.array([[d, 0.0], [-d, 4.0]]))
    exact = 2 * math.sqrt(d * d - r * r) + r * (math.pi - 2 * math.acos(r / d))
    assert exact < around[0, 0] < exact * 1.001  # the enclosing polygon is a hair longer than the disc
    assert around[0, 1] == 4.0  # in plain sight: the straight line


def test_with_no_obstacle_in_the_way_the_bound_is_the_evaluations():
    start = np.array([[-20.0, y] for y in (-5.0, -2.5, 0.0, 2.5, 5.0)])
    target = np.array([0.0, 0.0])
    kin = dict(v_max=2.0, a_max=2.0, dt=0.05, hold_steps=10)
    aside = GrownObstacles(np.array([[-10.0, 30.0]]), 3.2)  # far off every path
    assert kinematic_ring_bound(start, target, **kin, path_length=aside.path_length) == kinematic_ring_bound(
        start, target, **kin)
    across = GrownObstacles(np.array([[-10.0, 0.0]]), 3.2)  # across the middle drone's way
    assert kinematic_ring_bound(start, target, **kin, path_length=across.path_length) > kinematic_ring_bound(
        start, target, **kin)


def test_the_bench_writes_its_table(tmp_path, capsys):
    assert main(["--episodes", "2", "--seed", "7", "--clearance", "2.2", "--out", str(tmp_path / "b.json")]) == 0
    result = json.loads((tmp_path / "b.json").read_text())
    assert [r["seed"] for r in result["layouts"]] == [7, 8]
    assert all(r["2.2"] >= r["0"] for r in result["layouts"]) and "| 2.2 m |" in capsys.readouterr().out


def test_the_planner_flies_its_drones_clear_of_the_obstacles_into_a_ring():
    """bench/planner_bars.py on two layouts: every drone keeps more than 2 m from every obstacle surface, and the
    swarm rounds up in a ring (largest gap well under the 110-degree bar)."""
    from planner_bars import main as planner_main

    result = planner_main(["--episodes", "2", "--seed", "900600"])
    assert result["success_rate"] == 1.0 and result["min_obstacle_clearance"]["mean"] > 2.0
    assert result["max_bearing_gap_deg"]["mean"] < 100
