"""The policies shipped in results/ still round up: a change to the cameras, the observation layout,
the dynamics or the checkpoint format that would silently break one fails here."""

from pathlib import Path

import pytest

from swarm_mj import evaluate as ev

RESULTS = Path(__file__).resolve().parents[1] / "results"
# file -> what it must be: observation, dynamics, cameras per drone
SHIPPED = {

    "state_quadrotor.pt": ("state", "quadrotor", None),  # `python train.py state`
    "sac_pixels_ring_aux_336k.pt": ("pixels", "point_mass", 3),  # camera-only asymmetric SAC from scratch
}


@pytest.fixture(scope="module", params=sorted(SHIPPED))
def shipped(request) -> tuple[str, ev.PolicySpec]:
    return request.param, ev.resolve_policy(str(RESULTS / request.param))


def test_shipped_policy_is_what_its_name_says(shipped):
    name, spec = shipped
    observation, dynamics, cameras = SHIPPED[name]
    assert spec.algo == "sac" and spec.env_kwargs["observation"] == observation
    assert spec.env_kwargs["dynamics"] == dynamics
    if cameras:
        assert spec.env_kwargs["num_cameras"] == cameras and spec.env_kwargs["camera_fovy_deg"] == 120.0


def test_shipped_policy_rounds_up_the_four_layouts(shipped):
    _, spec = shipped
    result = ev.evaluate(spec, "static", ev.episode_plan(None, ["up", "down", "left", "right"], seed=0))
    outcomes = [(e["layout"], e["success"], sum(e["collisions"].values())) for e in result.per_episode]
    assert all(success and crashes == 0 for _, success, crashes in outcomes), outcomes
