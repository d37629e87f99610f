"""bench/shield_brakes.py: it records the drones the depth shield brakes, with the true state beside each."""

import json
import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from shield_brakes import main  # noqa: E402

POLICY = str(Path(__file__).resolve().parents[1] / "results" / "pixels_route_ff.pt")  # the route's camera policy


def test_early_in_an_episode_the_shield_brakes_drones_in_transit_behind_a_neighbour(tmp_path):
    """80 steps (4 s) from starts 16-21 m out: every brake is still far from the target, each beside a neighbour,
    and the figures land in the JSON, written whole."""
    out = tmp_path / "brakes.json"
    assert main([POLICY, "--scenario", "dynamic", "--episodes", "1", "--seed", "908730", "--max-steps", "80",
                 "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert not list(tmp_path.glob("*.tmp"))
    assert result["braked_drone_steps_per_episode"] > 0
    assert result["share_more_than_4_m_from_the_target"] == 1.0
    assert result["share_with_a_neighbour_within_2_5_m"] == 1.0
    assert min(result["quantiles_10_25_50_75_90"]["to_target"]) > 8.0  # at most 8 m flown at 2 m/s
    assert result["share_with_a_drone_along_the_ray"] > 0.5
    assert result["machine"]["cpu_count"] >= 1


def test_a_bad_episode_count_is_refused_by_name(capsys):
    with pytest.raises(SystemExit) as exc:
        main([POLICY, "--episodes", "0"])
    assert exc.value.code == 2
    assert "--episodes 0 is not valid" in capsys.readouterr().err
