"""The obstacle map from the depth cameras (swarm_mj.depth_map): a circle fit finds a cylinder's centre from its
visible arc, runs of pillar columns split at another surface and join across the strip's ends, a swarm flying in
maps every obstacle of its layout within a few centimetres and nothing else, and the planner flying round that
map (swarm_mj.baselines.planner.MappedPlanner) plans round what it has seen, not the layout, and evaluate.py
flies both planners by name."""

import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_mj.baselines.planner import MappedPlanner, PlannerGains, SeenPlanner, camera_env
from swarm_mj.config import EnvConfig
from swarm_mj.depth_map import BREAK, DepthMap, fit_circle, runs
from swarm_mj.evaluate import make_env
from swarm_mj.training.presets import RING

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))  # the benches' main()s

RING_ENV = {"observation": "pixels", "dynamics": "quadrotor", "visible_hulls": True, **RING}


@pytest.mark.parametrize("half_arc_deg", [10.0, 40.0])
def test_circle_fit_finds_the_centre_behind_the_visible_arc(half_arc_deg):
    """Points on the near arc of a 1 m circle, seen from 6 m along -x, fit back to its centre; the middle point
    pushed by the radius would miss by its depth error, which the fit removes."""
    centre = np.array([6.0, 0.5])
    angles = np.radians(180.0 + np.linspace(-half_arc_deg, half_arc_deg, 7))
    points = centre + np.stack([np.cos(angles), np.sin(angles)], 1)
    points[3] += [0.3, 0.0]  # the middle point read 0.3 m too deep
    fitted = fit_circle(points, np.array([1.0, 0.0]), 1.0)
    assert np.linalg.norm(fitted - centre) < (0.1 if half_arc_deg > 20 else 0.3)
    assert np.linalg.norm(fitted - centre) < np.linalg.norm(points[3] + [1.0, 0.0] - centre)


def test_runs_split_at_another_surface_and_join_across_the_strip_ends():
    width = 12
    tall = np.zeros(width, bool)
    tall[[0, 1, 4, 5, 6, 11]] = True
    points = np.zeros((width, 2))
    points[6] = [BREAK + 0.1, 0.0]  # column 6 is a surface behind columns 4-5
    assert runs(tall, points, per_camera=4) == [[11, 0, 1], [4, 5], [6]]
    assert runs(tall, points, per_camera=width) == [[0, 1], [4, 5], [6], [11]]  # one camera: no wrap


def test_a_swarm_flying_in_maps_each_obstacle_and_nothing_else():
    """Five drones flown straight at the target for 120 steps, every fresh frame mapped from the true pose: four
    obstacles mapped, each within 0.15 m of its centre."""
    env = make_env({**RING_ENV, "approach_range": (16.0, 21.0)})
    mapped = DepthMap(env.unwrapped.config)
    try:
        obs, _ = env.reset(seed=907700)
        sim = env.unwrapped.sim
        for t in range(120):
            if t % RING["render_every"] == 0:
                mapped.update(obs["depth"], sim.positions[:, :2], sim.yaw)
            to_target = env.unwrapped.target_xy[:2] - sim.positions[:, :2]
            action = 0.5 * to_target / np.linalg.norm(to_target, axis=1, keepdims=True)
            obs, *_ = env.step(action.astype(np.float32))
        layout = np.asarray(env.unwrapped.obstacle_xy).reshape(-1, 2)
    finally:
        env.close()
    assert len(mapped.centres) == len(layout) == 4
    errors = np.linalg.norm(mapped.centres[:, None] - layout[None], axis=-1).min(axis=1)
    assert errors.max() < 0.15, errors


def test_the_mapped_planner_plans_round_what_it_has_seen():
    """Before any frame nothing is mapped; after its first act the planner's obstacles are the map's, never the
    layout's arrays; and a reset forgets them."""
    env = make_env(camera_env("static"))
    planner = MappedPlanner(env.unwrapped, replan_every=4, rotations=12)
    try:
        obs, _ = env.reset(seed=907701)
        planner.reset()
        assert planner.obstacle_centres().shape == (0, 2)
        for _ in range(40):
            obs, *_ = env.step(planner.act(obs))
        seen = planner.obstacle_centres()
        layout = np.asarray(env.unwrapped.obstacle_xy).reshape(-1, 2)
        assert 0 < len(seen) <= len(layout)
        assert not np.array_equal(seen, layout[:len(seen)])  # estimates, not the layout's own numbers
        assert np.linalg.norm(seen[:, None] - layout[None], axis=-1).min(axis=1).max() < 0.3
        planner.reset()
        assert planner.obstacle_centres().shape == (0, 2)
    finally:
        env.close()


def test_the_seen_planner_knows_an_obstacle_once_it_came_within_range():
    """A sensor range past the field shows the whole layout at once; 0 m shows none at the start, and an obstacle
    once shown stays on the map."""
    env = make_env({"observation": "state", "dynamics": "quadrotor"})
    try:
        env.reset(seed=907702)
        layout = np.asarray(env.unwrapped.obstacle_xy).reshape(-1, 2)
        far, blind = (SeenPlanner(env.unwrapped, PlannerGains(), seen_within=r) for r in (100.0, 0.0))
        assert np.array_equal(far.obstacle_centres(), layout)
        assert blind.obstacle_centres().shape == (0, 2)
        blind.seen[:] = True  # as if each had been passed
        assert np.array_equal(blind.obstacle_centres(), layout)
    finally:
        env.close()


def test_a_depth_map_refuses_an_env_without_depth_cameras_or_a_run_of_no_columns():
    with pytest.raises(ValueError, match="observation='state'.*choose 'pixels'"):
        DepthMap(EnvConfig(observation="state"))
    with pytest.raises(ValueError, match="min_columns=0 is not allowed"):
        DepthMap(EnvConfig(**RING_ENV), min_columns=0)


def test_the_mapped_planner_rounds_up_clear_of_obstacles_it_never_read():
    """planner_bars.py --obstacle-map depth on one development layout: the swarm rounds up in a ring more than
    2 m from every obstacle surface, planning round nothing but its cameras' map."""
    from planner_bars import main as planner_main

    result = planner_main(["--episodes", "1", "--seed", "907660", "--replan-every", "4", "--rotations", "12",
                           "--obstacle-map", "depth"])
    assert result["obstacle_map"] == "depth" and result["min_columns"] == 4
    assert result["success_rate"] == 1.0 and result["min_obstacle_clearance"]["mean"] > 2.0
    assert result["max_bearing_gap_deg"]["mean"] < 100


def test_the_accuracy_bench_finds_every_obstacle_and_scores_narrow_runs_worse():
    from depth_map_accuracy import main as accuracy_main

    result = accuracy_main(["--episodes", "1", "--seed", "907661"])
    final = result["final_map"]
    assert final["found"] == final["obstacles"] == 4 and final["spurious"] == 0 and final["max_error_m"] < 0.1
    runs_by_columns = result["sightings_by_columns"]
    assert runs_by_columns["1"]["median_error_m"] > runs_by_columns["8+"]["median_error_m"]
    assert not runs_by_columns["3"]["mapped"] and runs_by_columns["4"]["mapped"]


def test_evaluate_flies_the_planners_by_name(tmp_path):
    """`evaluate.py planner planner-depth`: both round up one layout clear of the obstacles, the second on the camera
    ring's env (its observation the depth cameras), and a planner's gains change by name."""
    import json

    from swarm_mj.eval_cli import main as evaluate_main

    out = tmp_path / "eval"
    assert evaluate_main(["planner", "planner-depth", "planner:clearance=2.6", "--episodes", "1", "--seed", "907781",
                          "--out", str(out)]) == 0
    rows = {r["policy"]: r for r in json.loads((out / "report.json").read_text())["results"]}
    assert set(rows) == {"planner", "planner-depth", "planner:clearance=2.6"}
    assert rows["planner-depth"]["observation"] == "pixels" and rows["planner"]["observation"] == "state"
    for row in rows.values():
        assert row["success_rate"] == 1.0 and row["min_obstacle_clearance"]["mean"] > 2.0
    assert rows["planner:clearance=2.6"]["min_obstacle_clearance"]["mean"] > rows["planner"]["min_obstacle_clearance"]["mean"]


def test_evaluate_refuses_the_depth_planner_without_cameras_and_unknown_gains():
    from swarm_mj.evaluate import EvalError, resolve_policy

    with pytest.raises(EvalError, match="planner-depth: .*--obs 'state' has none"):
        resolve_policy("planner-depth", observation="state")
    with pytest.raises(EvalError, match="'speed=2' is not allowed.*'clearance'"):
        resolve_policy("planner:speed=2")
