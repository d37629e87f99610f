"""The camera-only SAC policy shipped in results/ still rounds up: a change to the cameras, the
observation layout or the checkpoint format that would silently break it fails here."""

from pathlib import Path

import pytest

from swarm_mj import evaluate as ev

SHIPPED = Path(__file__).resolve().parents[1] / "results" / "sac_pixels_ring_aux_336k.pt"


@pytest.fixture(scope="module")
def spec() -> ev.PolicySpec:
    return ev.resolve_policy(str(SHIPPED))


def test_shipped_pixel_policy_is_camera_only_asymmetric_sac(spec):
    assert spec.algo == "sac" and spec.env_kwargs["observation"] == "pixels"
    assert spec.env_kwargs["num_cameras"] == 3 and spec.env_kwargs["camera_fovy_deg"] == 120.0


def test_shipped_pixel_policy_rounds_up_the_four_layouts(spec):
    result = ev.evaluate(spec, "static", ev.episode_plan(None, ["up", "down", "left", "right"], seed=0))
    outcomes = [(e["layout"], e["success"], sum(e["collisions"].values())) for e in result.per_episode]
    assert all(success and crashes == 0 for _, success, crashes in outcomes), outcomes
