"""bench/env_throughput.py's batched case runs and reports each rate beside its bare limits."""

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import pytest  # noqa: E402
from env_throughput import world_steps_per_second  # noqa: E402


def test_batched_case_reports_world_steps_and_their_cost_against_bare_physics():
    out = world_steps_per_second("state", "point_mass", None, worlds=3, steps=60)
    assert out["worlds"] == 3 and out["world_steps_per_s"] > 0 and out["bare_physics_steps_per_s"] > 0
    # The JSON's figures are rounded: their quotient matches the reported cost to rounding.
    assert out["cost_vs_bare_physics"] == pytest.approx(out["bare_physics_steps_per_s"] / out["world_steps_per_s"],
                                                        rel=0.01, abs=0.01)


def test_batched_camera_case_reports_the_render_loops_too():
    out = world_steps_per_second("pixels", "point_mass", {"camera_size": (16, 16)}, worlds=2, steps=40)
    for name in ("bare_render", "plain_render"):
        ratio = out["world_steps_per_s"] / out[f"{name}_steps_per_s"]
        assert out[f"{name}_ratio"] > 0 and out[f"{name}_ratio"] == pytest.approx(ratio, rel=0.01, abs=0.002)
