"""Simulator layer: dynamics against closed forms, controller behaviour, contacts, freezing, cameras."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from swarm_mj.config import EnvConfig  # noqa: E402
from swarm_mj.constants import GRAVITY  # noqa: E402
from swarm_mj.sim import Simulator  # noqa: E402
from swarm_mj.sim.cameras import DroneCameras, OverviewRenderer, drone_view_option  # noqa: E402

FAR_OBSTACLES = np.array([[-18.0, 8.0], [-18.0, -18.0], [8.0, -18.0], [8.0, 8.0]])
SPREAD = np.array([[0.0, 0.0], [0.0, 4.0], [0.0, -4.0], [-4.0, 4.0], [-4.0, -4.0]])


def make(dynamics, **kw):
    return Simulator(EnvConfig(dynamics=dynamics, **kw))


def run(sim, accel, steps, active=None):
    for _ in range(steps):
        sim.step(np.broadcast_to(accel, (sim.cfg.num_drones, 2)), active)


@pytest.fixture(scope="module")
def quad():
    return make("quadrotor")


@pytest.fixture(scope="module")
def point():
    return make("point_mass")


# --- point mass: eq (1) and the speed cap in closed form ---------------------------------------------
def test_point_mass_matches_eq1_uncapped(point):
    point.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
    a = np.array([0.6, -0.8])  # |a| = 1, stays below v_max for 30 steps (v = 1.5)
    run(point, a, 30)
    t = 30 * point.cfg.dt
    np.testing.assert_allclose(point.positions[:, :2], SPREAD + 0.5 * a * t ** 2, atol=1e-9)
    np.testing.assert_allclose(point.velocities[:, :2], np.broadcast_to(a * t, (5, 2)), atol=1e-9)
    np.testing.assert_allclose(point.positions[:, 2], point.cfg.altitude)
    np.testing.assert_allclose(point.specific_thrust, np.hypot(1.0, GRAVITY))
    np.testing.assert_allclose(point.yaw, np.arctan2(-0.8, 0.6), atol=1e-9)


def test_point_mass_speed_cap_closed_form(point):
    """a = 1.5 along x from rest, dt = 0.05, v_max = 2: v_k = 0.075 k up to k = 26 (1.95); step 27
    would give 2.025 and is capped to 2; the position then follows the trapezoid of old and new
    velocity, x_27 = x_26 + (1.95 + 2) dt / 2, and grows by v_max dt per step after that."""
    point.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
    dt, a = point.cfg.dt, 1.5
    run(point, [a, 0.0], 26)
    x26 = 0.5 * a * (26 * dt) ** 2
    np.testing.assert_allclose(point.positions[0, 0], x26, atol=1e-9)
    run(point, [a, 0.0], 1)
    x27 = x26 + 0.5 * (1.95 + 2.0) * dt
    np.testing.assert_allclose(point.velocities[0, :2], [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(point.positions[0, 0], x27, atol=1e-9)
    # The thrust reflects the acceleration actually applied: (2 - 1.95) / dt = 1 m/s^2.
    np.testing.assert_allclose(point.specific_thrust[0], np.hypot(1.0, GRAVITY), atol=1e-9)
    run(point, [a, 0.0], 10)
    np.testing.assert_allclose(point.positions[0, 0], x27 + 10 * 2.0 * dt, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(point.velocities[:, :2], axis=1), 2.0, atol=1e-12)
    np.testing.assert_allclose(point.specific_thrust, GRAVITY, atol=1e-9)


# --- quadrotor controller ----------------------------------------------------------------------------
def test_quadrotor_hover(quad):
    quad.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.linspace(-3, 3, 5))
    thrust = []
    for _ in range(60):  # 3 s
        quad.step(np.zeros((5, 2)))
        thrust.append(quad.specific_thrust)
    assert np.all(np.abs(quad.positions[:, 2] - 2.0) < 0.05)
    assert np.all(np.linalg.norm(quad.positions[:, :2] - SPREAD, axis=1) < 0.05)
    assert np.all(np.abs(np.array(thrust) - GRAVITY) < 0.2)
    np.testing.assert_allclose(quad.time, 3.0, atol=1e-9)


def test_quadrotor_tracks_acceleration(quad):
    """a = (1, 0) for 1 s from rest: v -> a t = 1 m/s. Without feedback the attitude loop (18 rad/s,
    damping 0.9) would lag the command by 2 zeta / omega = 0.1 s, i.e. 0.1 m/s short; the velocity
    reference feedback (K_VEL = 2/s) removes all but e^-2 ~ 14% of that lag after 1 s: allow 0.03."""
    quad.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
    run(quad, [1.0, 0.0], 20)
    np.testing.assert_allclose(quad.velocities[:, 0], 1.0, atol=0.03)
    assert np.all(np.abs(quad.velocities[:, 1]) < 0.02)
    assert np.all(np.abs(quad.positions[:, 2] - 2.0) < 0.05)
    assert np.all(quad.specific_thrust > GRAVITY)  # tilted: more thrust than hover


@pytest.mark.parametrize("direction", [(1.0, 0.0), (-0.6, 0.8)])
def test_quadrotor_speed_cap(quad, direction):
    quad.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
    a = 2.0 * np.array(direction)  # a_max, sustained for 4 s
    top = 0.0
    for _ in range(80):
        quad.step(np.broadcast_to(a, (5, 2)))
        top = max(top, np.linalg.norm(quad.velocities[:, :2], axis=1).max())
    assert top <= quad.cfg.v_max + 0.05
    assert np.linalg.norm(quad.velocities[0, :2]) > quad.cfg.v_max - 0.1  # it does reach the cap


def test_quadrotor_yaws_toward_travel(quad):
    quad.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.array([0.0, np.pi, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(quad.yaw[:2], [0.0, np.pi], atol=1e-9)
    run(quad, [0.0, 1.0], 40)  # travel +y: every drone turns to +pi/2 (drone 1 from behind)
    np.testing.assert_allclose(quad.yaw, np.pi / 2, atol=0.1)
    assert np.all(np.abs(quad.positions[:, 2] - 2.0) < 0.1)


def test_attitude_loop_levels_a_tilted_drone_and_leaves_held_drones_off(quad):
    """The compiled inner loop at hover terms: drone 0 rolled +0.2 rad gets a roll torque back toward
    level (rotors on +y push less), its rotors sum to mass g / cos(roll), the yaw torque turns it toward
    its yaw reference; drone 1 is held (on = 0): all its controls and thrust are 0."""
    ctrl_loop = quad.batch.dynamics.ctrl
    quad.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
    qpos, qvel = quad.batch.worlds.state()
    ctrl_loop.outer(np.zeros((1, 5, 2)), np.ones((1, 5), bool), qpos, qvel)  # at rest at the altitude: hover
    roll = 0.2
    qpos[0, 0, 3:] = [np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0]
    ctrl_loop.yaw_ref[0, 0] = 0.3
    on = np.ones((1, 5))
    on[0, 1] = 0.0
    ctrl, thrust = np.full((1, 5, 5), np.nan), np.zeros((1, 5))
    ctrl_loop.inner(qpos, qvel, on, ctrl, thrust)
    rotors, yaw_torque = ctrl[0, 0, :4], ctrl[0, 0, 4]
    rotor_y = quad.batch.worlds.index.rotor_xy[:, 1]
    assert (rotors * rotor_y).sum() < 0.0  # roll torque sum y_i f_i < 0: back toward level
    np.testing.assert_allclose(rotors.sum(), ctrl_loop.mass[0] * GRAVITY / np.cos(roll), rtol=1e-9)
    assert yaw_torque > 0.0
    np.testing.assert_array_equal(ctrl[0, 1], 0.0)
    np.testing.assert_allclose(thrust[0], ctrl[0, :, :4].sum(axis=-1))
    assert thrust[0, 1] == 0.0 and np.all(np.isfinite(ctrl))


# --- contacts and crashed drones ---------------------------------------------------------------------
@pytest.mark.parametrize("dynamics", ["quadrotor", "point_mass"])
def test_crash_into_obstacle_and_drone(dynamics):
    sim = make(dynamics)
    drones = np.array([[0.0, 0.0], [0.0, 5.0], [1.5, 5.0], [-8.0, -8.0], [-8.0, 8.0]])
    obstacles = np.array([[3.0, 0.0], [-18.0, -18.0], [8.0, -18.0], [8.0, 8.0]])
    sim.reset(drones, obstacles, [5.0, 5.0], np.zeros(5))
    assert not any(flag.any() for flag in sim.contacts())
    accel = np.zeros((5, 2))
    accel[0] = [2.0, 0.0]  # into the obstacle at 1.75 m centre-to-surface... minus the hull
    accel[1], accel[2] = [1.0, 0.0], [-1.0, 0.0]  # head-on, 1.0 m gap between hulls
    seen = np.zeros((3, 5), dtype=bool)
    for _ in range(40):
        sim.step(accel)
        seen |= np.stack(sim.contacts())
    np.testing.assert_array_equal(seen[0], [False, True, True, False, False])
    np.testing.assert_array_equal(seen[1], [True, False, False, False, False])
    assert not seen[2].any()


def test_floor_contact():
    sim = make("quadrotor", altitude=0.2)  # below the 0.25 m hull radius: touching the floor
    sim.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
    sim.step(np.zeros((5, 2)))
    assert sim.contacts()[2].all()


@pytest.mark.parametrize("dynamics", ["quadrotor", "point_mass"])
def test_frozen_drone_stays_put(dynamics):
    sim = make(dynamics)
    sim.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
    run(sim, [1.0, 0.5], 10)  # moving when it "crashes"
    active = np.array([True, False, True, True, False])
    held = sim.positions.copy()
    run(sim, [1.0, 0.5], 20, active)
    np.testing.assert_allclose(sim.positions[~active], held[~active], atol=1e-9)
    np.testing.assert_allclose(sim.velocities[~active], 0.0, atol=1e-9)
    assert np.all(sim.specific_thrust[~active] == 0.0)
    assert np.all(np.linalg.norm(sim.positions[active] - held[active], axis=1) > 0.5)


@pytest.mark.parametrize("dynamics", ["quadrotor", "point_mass"])
def test_a_reset_releases_the_drones_held_in_the_last_episode(dynamics):
    sim, fresh = make(dynamics), make(dynamics)
    sim.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
    run(sim, [1.0, 0.5], 10, np.array([True, False, True, True, False]))  # drones 1 and 4 held
    start = SPREAD + [2.0, -1.0]
    for s in (sim, fresh):
        s.reset(start, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
        run(s, [1.0, 0.5], 20, np.ones(5, dtype=bool))
    np.testing.assert_allclose(sim.positions, fresh.positions, atol=1e-9)  # flown like any new episode


def test_obstacles_and_target_placement(point):
    obstacles = np.array([[-10.0, -3.0], [2.0, 2.0], [-15.0, 5.0], [5.0, -15.0]])
    point.reset(SPREAD, obstacles, [1.0, -2.0], np.zeros(5))
    np.testing.assert_allclose(point.obstacle_xy, obstacles)
    np.testing.assert_allclose(point.target_xy, [1.0, -2.0])
    point.set_target([3.0, 4.0], [0.5, 0.0])
    np.testing.assert_allclose(point.target_xy, [3.0, 4.0])
    np.testing.assert_allclose(point.target_velocity, [0.5, 0.0])


# --- cameras -----------------------------------------------------------------------------------------
def test_depth_pixel_at_known_distance(point):
    """Drone 0 looks along +x at a cylinder whose surface is 3.0 m ahead of its camera."""
    cam_x = point.model.cam_pos[point.model.camera("uav_0/eye").id][0]  # camera ahead of the centre
    obstacles = FAR_OBSTACLES.copy()
    obstacles[0] = [cam_x + 3.0 + point.cfg.obstacle_radius, 0.0]
    drones = SPREAD - [6.0, 0.0]
    drones[0] = [0.0, 0.0]
    point.reset(drones, obstacles, [-10.0, 5.0], np.zeros(5))
    cams = DroneCameras(point.model, (64, 64), (64, 64), point.cfg.depth_max)
    try:
        gray, depth = cams.render(point.data)
        metres = cams.render_metric_depth(point.data)
    finally:
        cams.close()
    quantum = point.cfg.depth_max / 255.0
    assert abs(depth[0, 32, 32] * quantum - 3.0) <= quantum
    # The cylinder is drawn as a 24-gon (arena.xml numslices): its faces lie up to
    # 1 - cos(7.5 deg) = 0.9 cm inside the true surface.
    assert abs(metres[0, 32, 32] - 3.0) < 0.01
    assert depth[0, 0, 32] == 255  # sky above the cylinder: beyond depth_max
    assert depth[0, 63, 32] < depth[0, 32, 32]  # floor below is nearer: the image is top row first
    assert gray.shape == depth.shape == (5, 64, 64) and gray.dtype == depth.dtype == np.uint8


@pytest.mark.parametrize("fovy", [90.0, 150.0])
def test_field_of_view_places_an_obstacle_by_the_pinhole_model(fovy):
    """An obstacle 60 degrees left of the heading: outside a 90 degree view, and with 150 degrees between
    the columns the pinhole model gives its two silhouette edges, u = W/2 - f tan(60 +- asin(r / c)),
    f = (W/2) / tan(fovy/2), c the camera-to-centre distance; and at its axial depth."""
    sim = make("point_mass", camera_fovy_deg=fovy)
    cam_x = sim.model.cam_pos[sim.model.camera("uav_0/eye").id][0]
    bearing, gap = np.radians(60.0), 4.0  # m from the camera to the obstacle's surface
    reach = gap + sim.cfg.obstacle_radius
    obstacles = np.array([[cam_x + reach * np.cos(bearing), reach * np.sin(bearing)],
                          [-18.0, 8.0], [-18.0, -18.0], [-18.0, -5.0]])
    drones = SPREAD - [6.0, 0.0]
    drones[0] = [0.0, 0.0]
    sim.reset(drones, obstacles, [-10.0, 5.0], np.zeros(5))
    cams = DroneCameras(sim.model, (64, 64), (64, 64), sim.cfg.depth_max)
    try:
        metres = cams.render_metric_depth(sim.data)[0]
    finally:
        cams.close()
    row = metres[28]  # just above the horizon: sky except where the obstacle is
    seen = np.flatnonzero(row < sim.cfg.depth_max)
    if fovy < 120.0:  # tan(60) > tan(fovy / 2): out of view
        assert seen.size == 0
        return
    focal = 32.0 / np.tan(np.radians(fovy) / 2)
    half_width = np.arcsin(sim.cfg.obstacle_radius / reach)
    # Image x is the drone's right, so what is further left has lower columns.
    left_edge, right_edge = (32.0 - focal * np.tan(bearing + sign * half_width) for sign in (1, -1))
    assert abs(seen.min() - left_edge) < 1.0 and abs(seen.max() + 1 - right_edge) < 1.0
    # Depth is along the optical axis: the surface's nearest point in x, visible from the camera, is r short
    # of the centre's (24-gon faces: within 1 cm).
    assert abs(row[seen].min() - (reach * np.cos(bearing) - sim.cfg.obstacle_radius)) < 0.02


@pytest.mark.parametrize("bearing_deg, camera", [(120.0, 0), (0.0, 1), (-120.0, 2)])
def test_a_ring_of_three_cameras_sees_all_around_in_strip_order(bearing_deg, camera):
    """Three 120 degree cameras, images side by side left to right (+120, 0, -120 off the heading): an
    obstacle on a camera's axis is centred in that camera's third of the strip, at its axial depth."""
    sim = make("point_mass", num_cameras=3, camera_fovy_deg=120.0)
    cam_x = sim.model.cam_pos[sim.model.camera("uav_0/eye").id][0]  # every camera of the ring this far out
    bearing, reach = np.radians(bearing_deg), 5.0  # m from the drone's centre to the obstacle's
    obstacles = np.array([[reach * np.cos(bearing), reach * np.sin(bearing)], [-18.0, 8.0], [-18.0, -18.0],
                          [8.0, -18.0]])
    drones = np.array([[0.0, 0.0], [-18.0, 0.0], [-18.0, 3.0], [-15.0, -8.0], [-10.0, 8.0]])
    sim.reset(drones, obstacles, [-10.0, -5.0], np.zeros(5))
    cams = DroneCameras(sim.model, (64, 64), (64, 64), sim.cfg.depth_max)
    try:
        assert cams.cam_ids.shape == (5, 3)
        metres = cams.render_metric_depth(sim.data)[0]
    finally:
        cams.close()
    assert metres.shape == (64, 192)
    row = metres[28]  # above the horizon: sky except where the obstacle is
    seen = np.flatnonzero(row < sim.cfg.depth_max)
    focal = 32.0 / np.tan(np.radians(60.0))
    half = focal * np.tan(np.arcsin(sim.cfg.obstacle_radius / (reach - cam_x)))  # seen from the camera
    assert abs(seen.min() - (64 * camera + 32 - half)) < 1.0 and abs(seen.max() + 1 - (64 * camera + 32 + half)) < 1.0
    assert abs(row[seen].min() - (reach - cam_x - sim.cfg.obstacle_radius)) < 0.02


def test_depth_conversion_matches_mujoco_renderer(point):
    """Our one-pass colour+depth read and reversed-Z decoding agree with mujoco.Renderer's depth mode."""
    import mujoco

    obstacles = FAR_OBSTACLES.copy()
    obstacles[0] = [4.0, 0.7]
    point.reset(SPREAD, obstacles, [2.0, 0.0], np.zeros(5))
    cams = DroneCameras(point.model, (64, 64), (64, 64), point.cfg.depth_max)
    renderer = mujoco.Renderer(point.model, 64, 64)
    try:
        ours = cams.render_metric_depth(point.data)[0]
        option = drone_view_option()  # what the drone cameras draw
        renderer.enable_depth_rendering()
        renderer.update_scene(point.data, camera="uav_0/eye", scene_option=option)
        reference = renderer.render()
    finally:
        cams.close()
        renderer.close()
    near = reference < 50.0  # the far plane (120 m) differs in float32 rounding only
    np.testing.assert_allclose(ours[near], reference[near], atol=1e-3)


def test_every_drone_and_ring_camera_tile_matches_mujoco_renderer():
    """All cameras render into tiles of one buffer read once: drone i's strip, camera k's third, is
    exactly what mujoco.Renderer draws from uav_i's k-th camera (depth), for every drone."""
    import mujoco

    sim = make("point_mass", num_cameras=3, camera_fovy_deg=120.0)
    obstacles = FAR_OBSTACLES.copy()
    obstacles[0] = [2.0, 2.5]
    sim.reset(SPREAD, obstacles, [2.0, -1.0], np.radians([0.0, 30.0, 100.0, -70.0, 180.0]))
    cams = DroneCameras(sim.model, (40, 40), (40, 40), sim.cfg.depth_max)
    renderer = mujoco.Renderer(sim.model, 40, 40)
    try:
        ours = cams.render_metric_depth(sim.data)
        option = drone_view_option()
        renderer.enable_depth_rendering()
        for i, row in enumerate(cams.cam_ids):
            for k, cam in enumerate(row):
                renderer.update_scene(sim.data, camera=int(cam), scene_option=option)
                reference = renderer.render()
                near = reference < 50.0
                np.testing.assert_allclose(ours[i, :, 40 * k:40 * (k + 1)][near], reference[near], atol=1e-3)
    finally:
        cams.close()
        renderer.close()


@pytest.mark.parametrize("visible_hulls, seen", [(False, False), (True, True)])
def test_a_level_neighbour_is_seen_only_with_visible_hulls(visible_hulls, seen):
    """The airframe is 5 cm tall: level with the camera it falls between the rows of a 40 x 40 image at
    120 degrees, even 2 m ahead. Drawn as its 0.25 m collider it covers pixels; a drone's own hull never
    shows in its own images."""
    sim = make("point_mass", num_cameras=3, camera_fovy_deg=120.0, visible_hulls=visible_hulls, num_obstacles=0)
    cams = DroneCameras(sim.model, (40, 40), (40, 40), sim.cfg.depth_max)
    far = np.array([[-15.0, 8.0], [-15.0, -8.0], [8.0, -15.0]])
    try:
        sim.reset(np.vstack([[0.0, 0.0], [-15.0, 0.0], far]), np.zeros((0, 2)), [8.0, 8.0], np.zeros(5))
        _, alone = cams.render(sim.data)
        sim.reset(np.vstack([[0.0, 0.0], [2.0, 0.0], far]), np.zeros((0, 2)), [8.0, 8.0], np.zeros(5))
        _, near = cams.render(sim.data)
    finally:
        cams.close()
    changed = alone[0] != near[0]
    assert changed.any() == seen
    if seen:  # in the forward (middle) camera, about 2 m away
        rows, cols = np.nonzero(changed)
        assert (40 <= cols).all() and (cols < 80).all()
        quantum = sim.cfg.depth_max / 255.0
        assert abs(near[0][changed].min() * quantum - (2.0 - 0.25 - 0.26)) < 0.1
    assert (alone[0][:19] == 255).all()  # above the horizon nothing but sky: no own hull in view


def test_drone_cameras_draw_no_sites():
    """A site is no obstacle: blown up to a 1 m sphere on the drone ahead, it leaves the drones' depth
    unchanged (it would cover the middle of the image if sites were drawn)."""
    import mujoco

    sim = make("point_mass", num_obstacles=0)
    cams = DroneCameras(sim.model, (40, 40), (40, 40), sim.cfg.depth_max)
    far = np.array([[-15.0, 8.0], [-15.0, -8.0], [8.0, -15.0]])
    imu = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, "uav_1/imu")
    try:
        sim.reset(np.vstack([[0.0, 0.0], [3.0, 0.0], far]), np.zeros((0, 2)), [8.0, 8.0], np.zeros(5))
        _, small = cams.render(sim.data)
        sim.model.site_size[imu] = 1.0
        _, large = cams.render(sim.data)
    finally:
        cams.close()
    np.testing.assert_array_equal(large, small)


def test_a_plain_floor_changes_the_floor_pixels_only_and_keeps_depth_and_the_overview():
    """camera_floor="plain": the drones' cameras draw the floor untextured in the checker's mean colour,
    as untexturing the material itself would; depth is unchanged, and the overview keeps its checker."""
    import mujoco

    sim = make("point_mass", num_cameras=3, camera_fovy_deg=120.0)
    sim.reset(SPREAD, FAR_OBSTACLES, [2.0, -1.0], np.radians([0.0, 30.0, 100.0, -70.0, 180.0]))
    overview = OverviewRenderer(sim.model, 120, 160)
    frame_before = overview.render(sim.data)  # before any plain-floor camera exists or draws
    checker = DroneCameras(sim.model, (40, 40), (40, 40), sim.cfg.depth_max)
    plain = DroneCameras(sim.model, (40, 40), (40, 40), sim.cfg.depth_max, plain_floor=True)
    try:
        (gray_c, depth_c), (gray_p, depth_p) = checker.render(sim.data), plain.render(sim.data)
        frame_after = overview.render(sim.data)
        floor_rows = gray_c[:, 25:]  # below the horizon of these level cameras: floor and obstacles
        np.testing.assert_array_equal(depth_p, depth_c)
        assert (gray_p[:, :15] == gray_c[:, :15]).all()  # the sky
        assert len(np.unique(floor_rows)) > 2 * len(np.unique(gray_p[:, 25:]))  # the checker is gone
        np.testing.assert_array_equal(frame_after, frame_before)

        material = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_MATERIAL, "floor")
        np.testing.assert_allclose(plain._floor.rgb, [0.36, 0.39, 0.345], atol=0.005)  # arena.xml's rgb1, rgb2
        sim.model.mat_texid[material, mujoco.mjtTextureRole.mjTEXROLE_RGB] = -1
        sim.model.mat_rgba[material, :3] = plain._floor.rgb
        untextured = DroneCameras(sim.model, (40, 40), (40, 40), sim.cfg.depth_max)
        try:
            gray_u, _ = untextured.render(sim.data)
        finally:
            untextured.close()
        assert np.abs(gray_u.astype(int) - gray_p).max() <= 1
    finally:
        for view in (checker, plain, overview):
            view.close()


@pytest.mark.parametrize("name", ["no_such_geom", "border_south"])  # absent; a geom without a material
def test_a_plain_floor_needs_a_geom_with_a_material(point, name):
    from swarm_mj.sim.cameras import PlainFloor

    with pytest.raises(ValueError, match=f"no geom '{name}' with a material"):
        PlainFloor(point.model, name)


@pytest.mark.parametrize("visible_hulls", [False, True])
def test_the_airframe_mesh_is_built_only_where_the_hull_does_not_hide_it(visible_hulls):

    model = make("point_mass", visible_hulls=visible_hulls).model
    names = {model.geom(g).name for g in range(model.ngeom)}
    assert ("uav_0/airframe" in names) != visible_hulls
    assert "uav_0/hull" in names


def test_cameras_at_paper_sizes(point):
    point.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
    cams = DroneCameras(point.model, (540, 720), (224, 224), point.cfg.depth_max)
    try:
        gray, depth = cams.render(point.data)
    finally:
        cams.close()
    assert gray.shape == (5, 540, 720) and depth.shape == (5, 224, 224)
    assert gray.dtype == depth.dtype == np.uint8
    assert gray.std() > 0 and (depth < 255).any()  # something visible (floor) in every frame


def test_overview_frame(point):
    point.reset(SPREAD, FAR_OBSTACLES, [5.0, 5.0], np.zeros(5))
    overview = OverviewRenderer(point.model)
    try:
        frame = overview.render(point.data)
    finally:
        overview.close()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8 and frame.std() > 0


def test_the_kernels_compile_in_memory_where_numba_has_no_cache_directory():
    """With no cache locator that can write (a read-only install, no writable home, no NUMBA_CACHE_DIR),
    importing the env still works: the kernels compile in memory, with one warning naming NUMBA_CACHE_DIR."""
    import subprocess
    import sys

    script = ("import warnings; warnings.simplefilter('always')\n"
              "import gymnasium as gym, swarm_mj\n"
              "env = gym.make('swarm_mj/RoundUp-v0'); env.reset(seed=0)\n"
              "env.step(env.action_space.sample()); print('stepped')\n")
    env = dict(os.environ, NUMBA_CACHE_LOCATOR_CLASSES="ZipCacheLocator")  # a locator that never applies here
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "stepped" in proc.stdout
    assert proc.stderr.count("NUMBA_CACHE_DIR") == 1
