"""bench/apf_bars.py flies APF variants and marks each figure against issue 17's bar."""

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from apf_bars import BARS, Args, main  # noqa: E402


def test_each_variant_is_reported_against_every_bar(tmp_path):
    result = main(Args(episodes=1, variants=("apf", "apf:ring_radius=1.85"), out=str(tmp_path / "out")))
    assert [r["policy"] for r in result["results"]] == ["apf", "apf:ring_radius=1.85"]
    for row in result["results"]:
        for name, (bar, at_least) in BARS.items():
            if row[name] is not None:
                assert row[f"{name}_meets_bar"] == (row[name] >= bar if at_least else row[name] <= bar)
    assert result["results"][1]["ring_inter_uav_distance"] > result["results"][0]["ring_inter_uav_distance"]


def test_the_scenario_asked_for_is_flown(tmp_path):
    import json

    result = main(Args(episodes=1, variants=("apf",), scenario="evasive", out=str(tmp_path / "out")))
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert result["scenario"] == "evasive" and {e["scenario"] for e in report["results"]} == {"evasive"}
