"""Frustum culling of the drones' cameras: the same bytes as drawing every geom, fewer geoms drawn."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from swarm_mj.config import EnvConfig  # noqa: E402
from swarm_mj.sim import Simulator  # noqa: E402
from swarm_mj.sim.cameras import DroneCameras  # noqa: E402
from swarm_mj.sim.culling import FrustumCull  # noqa: E402

SWARM = np.array([[0.0, 0.0], [2.0, 1.0], [-2.5, 0.5], [1.0, -3.0], [-1.0, 3.5]])
OBSTACLES = np.array([[4.0, 0.5], [-4.0, -2.0], [0.5, 5.0], [-8.0, 8.0]])


def pair(sim: Simulator, gray_hw, depth_hw) -> tuple[DroneCameras, DroneCameras]:
    cfg = sim.cfg
    return (DroneCameras(sim.model, gray_hw, depth_hw, cfg.depth_max, cull=False),
            DroneCameras(sim.model, gray_hw, depth_hw, cfg.depth_max, cull=True))


@pytest.mark.parametrize("cameras, gray_hw, depth_hw", [
    (dict(num_cameras=3, camera_fovy_deg=120.0), (40, 40), (40, 40)),  # the pixels preset's ring, one pass
    (dict(), (64, 64), (64, 64)),  # one forward camera
    (dict(), (27, 36), (22, 22)),  # gray and depth of different sizes and shapes: two passes a camera
])
def test_culled_cameras_draw_the_same_bytes_as_drawing_every_geom(cameras, gray_hw, depth_hw):
    """A swarm flying among obstacles and each other, drawn from every drone's cameras at every step of
    a 3 s flight, with every drone and with some absent: gray and depth identical, while culling left out
    geoms in every frame (and kept some)."""
    sim = Simulator(EnvConfig(dynamics="quadrotor", visible_hulls=True, **cameras))
    everything, culled = pair(sim, gray_hw, depth_hw)
    rng = np.random.default_rng(0)
    sim.reset(SWARM, OBSTACLES, [1.0, 1.5], rng.uniform(-np.pi, np.pi, 5))
    try:
        for _ in range(60):
            sim.step(rng.uniform(-4.0, 4.0, (5, 2)))
            # Every drone, then some absent (their cameras are skipped, so the culled scene jumps cameras).
            for drones in (None, rng.random(5) < 0.6):
                (gray_a, depth_a), (gray_b, depth_b) = everything.render(sim.data, drones), culled.render(sim.data, drones)
                np.testing.assert_array_equal(gray_b, gray_a)
                np.testing.assert_array_equal(depth_b, depth_a)
            outside = culled._cull._outside
            assert outside.any() and not outside.all()
    finally:
        everything.close()
        culled.close()


def test_a_camera_keeps_what_its_view_reaches_and_hides_what_lies_behind_or_beside_it():
    """One level forward camera (90 degrees, square image) near the origin looking along +x: an obstacle
    ahead is drawn, one behind and one well to the side are not, and one whose centre lies just outside
    the view but whose cylinder reaches into it is drawn."""
    sim = Simulator(EnvConfig(dynamics="point_mass", num_obstacles=4))
    far = np.array([[-15.0, 8.0], [-15.0, -8.0], [8.0, -15.0], [-8.0, 15.0]])
    # Half the view is 45 degrees and the camera sits 0.26 m ahead of the drone: 9.74 m ahead, the view's
    # edge is 9.74 m to the side, so a 1 m cylinder centred 10.3 m to the side reaches 0.4 m in; one 10 m
    # to the side only 2.74 m ahead lies 5.1 m beyond the edge, out of reach of its 2.24 m bounding sphere.
    obstacles = np.array([[10.0, 0.0], [-10.0, 0.0], [10.0, 10.3], [3.0, 10.0]])
    sim.reset(np.vstack([[0.0, 0.0], far]), obstacles, [12.0, -12.0], np.zeros(5))
    cams = DroneCameras(sim.model, (40, 40), (40, 40), sim.cfg.depth_max)
    try:
        cams.render(sim.data)
        cull = cams._cull
        hidden = {int(sim.model.geom_bodyid[cull._ids[k]]): bool(cull._outside[0, k]) for k in range(len(cull._ids))}
    finally:
        cams.close()
    body = [mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, f"obstacle_{j}") for j in range(4)]
    assert [hidden[b] for b in body] == [False, True, False, True]


def test_the_scene_keeps_its_geoms_after_a_culled_draw():
    sim = Simulator(EnvConfig(dynamics="point_mass", num_cameras=3, camera_fovy_deg=120.0))
    sim.reset(SWARM, OBSTACLES, [1.0, 1.5], np.zeros(5))
    cams = DroneCameras(sim.model, (40, 40), (40, 40), sim.cfg.depth_max)
    try:
        cams.render(sim.data)
        assert cams._cull._outside.any()
        scene = cams._scene
        assert all(g.type != mujoco.mjtGeom.mjGEOM_NONE for g in scene.geoms[:scene.ngeom])
    finally:
        cams.close()


def test_culling_refuses_a_reflective_material():
    """A mirror floor would show geoms from outside the view, so culling would change the image."""
    sim = Simulator(EnvConfig(dynamics="point_mass"))
    sim.model.mat_reflectance[0] = 0.3
    with pytest.raises(ValueError, match="mat_reflectance"):
        FrustumCull(sim.model, np.zeros(1, dtype=int), 1.0)


def test_culling_refuses_a_camera_whose_view_it_does_not_compute():
    sim = Simulator(EnvConfig(dynamics="point_mass"))
    eye = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_CAMERA, "uav_0/eye")
    sim.model.cam_projection[eye] = mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
    with pytest.raises(ValueError, match="uav_0/eye"):
        FrustumCull(sim.model, np.array([eye]), 1.0)
