"""Bare-MuJoCo references an env's rate is measured against, in the same run (machines differ 3-5x):

- physics: `mj_step` alone on the env's own model, the same substeps per env step, no Python around it;
- render: the same frames (every drone's cameras, colour + depth, one scene update per step, one read
  of a buffer tiled with every camera's image, the floor as the env's camera_floor draws it) rendered by
  plain mujoco calls from the env's own model;
- plain render: the same cameras in a plain scene (one sphere per drone, the cylinders, an untextured
  floor): what rendering those frames costs when the scene itself is cheap.
"""

from __future__ import annotations

import copy
import time

import mujoco
import numpy as np

from swarm_mj.sim.cameras import DroneCameras, PlainFloor, drone_camera_ids, drone_view_option
from swarm_mj.sim.gl import gl_context


def physics_rate(model: mujoco.MjModel, data: mujoco.MjData, substeps: int, steps: int) -> float:
    """Env steps/s of mj_step alone; the state is put back every 100 steps so the swarm stays airborne."""
    start_state, work = copy.copy(data), copy.copy(data)
    t0 = time.perf_counter()
    for i in range(steps):
        if i % 100 == 0:
            mujoco.mj_copyData(work, model, start_state)
        mujoco.mj_step(model, work, nstep=substeps)
    return steps / (time.perf_counter() - t0)


def render_rate(model: mujoco.MjModel, data: mujoco.MjData, cam_ids: np.ndarray, hw: tuple[int, int],
                steps: int, passes: int = 1, plain_floor: bool = False) -> float:
    """Env steps/s of rendering every listed camera once a step, colour + depth read back. With one pass
    (gray and depth of one size) every camera draws into its tile of one buffer and the frame is read once,
    the cheapest way to get those pixels; `passes` 2 when gray and depth differ in size and each camera
    is rendered and read twice (timed at the larger). `plain_floor`: the floor untextured, as the env's
    camera_floor="plain" draws it."""
    h, w = hw
    rows, ring = np.shape(cam_ids)
    tiled = passes == 1
    bw, bh = (ring * w, rows * h) if tiled else (w, h)
    context = gl_context(bw, bh)
    con = DroneCameras._context(model, bw, bh)  # an off-screen buffer of just this size, as the env's
    scene, option = mujoco.MjvScene(model, maxgeom=max(256, 2 * model.ngeom)), drone_view_option()
    cams = []
    for cid in np.ravel(cam_ids):
        cam = mujoco.MjvCamera()
        cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, int(cid)
        cams.append(cam)
    whole = mujoco.MjrRect(0, 0, bw, bh)
    tiles = [mujoco.MjrRect((i % ring) * w, (i // ring) * h, w, h) for i in range(len(cams))]
    rgb, depth = np.empty((bh, bw, 3), np.uint8), np.empty((bh, bw), np.float32)
    floor = PlainFloor(model) if plain_floor else None
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mjv_updateScene(model, data, option, None, cams[0], mujoco.mjtCatBit.mjCAT_ALL, scene)
        if floor is not None:
            floor.apply(scene)
        for i, cam in enumerate(cams):
            if i:
                mujoco.mjv_updateCamera(model, data, cam, scene)
            if tiled:
                mujoco.mjr_render(tiles[i], scene, con)
                continue
            for _ in range(passes):
                mujoco.mjr_render(whole, scene, con)
                mujoco.mjr_readPixels(rgb, depth, whole, con)
        if tiled:
            mujoco.mjr_readPixels(rgb, depth, whole, con)
    rate = steps / (time.perf_counter() - t0)
    con.free()
    context.free()
    return rate


def plain_scene(env_model: mujoco.MjModel, env_data: mujoco.MjData, cam_ids: np.ndarray,
                obstacles_xy: np.ndarray, obstacle_radius: float, obstacle_height: float) -> str:
    """MJCF of the plain scene: a sphere per drone carrying that drone's cameras (world pose and
    field of view copied from the env), the cylinders, an untextured floor; render quality, clip
    planes and lights as the arena's (no shadows, no multisampling), so only the scene's content differs."""
    bodies = []
    for row in cam_ids:
        cams = "".join(
            f'<camera pos="{" ".join(map(str, env_data.cam_xpos[c]))}" '
            f'xyaxes="{" ".join(map(str, env_data.cam_xmat[c].reshape(3, 3).T[:2].ravel()))}" '
            f'fovy="{env_model.cam_fovy[c]}"/>' for c in row)
        centre = env_data.cam_xpos[row[len(row) // 2]]
        bodies.append(f'<geom type="sphere" size="0.25" pos="{centre[0]} {centre[1]} {centre[2]}"/>{cams}')
    cylinders = "".join(f'<geom type="cylinder" size="{obstacle_radius} {obstacle_height / 2}" '
                        f'pos="{x} {y} {obstacle_height / 2}"/>' for x, y in obstacles_xy)
    q = env_model.vis.quality
    visual = (f'<global offwidth="{env_model.vis.global_.offwidth}" offheight="{env_model.vis.global_.offheight}"/>'
              f'<quality shadowsize="0" offsamples="0" numslices="{q.numslices}" numstacks="{q.numstacks}" '
              f'numquads="{q.numquads}"/><map znear="{env_model.vis.map.znear}" zfar="{env_model.vis.map.zfar}"/>')
    return (f'<mujoco><statistic extent="{env_model.stat.extent}" center="{" ".join(map(str, env_model.stat.center))}"/>'
            f'<visual>{visual}</visual><worldbody>'
            f'<light pos="0 0 30" dir="0.3 0.2 -1" directional="true" castshadow="false"/>'
            f'<geom type="plane" size="30 30 10" rgba="0.5 0.5 0.5 1"/>{"".join(bodies)}{cylinders}'
            f'</worldbody></mujoco>')


def references(env, steps: int) -> dict[str, float]:
    """Each reference's env steps/s for this env (made with gym.make and reset). Steps the env a little
    first, so its controller has set the rotors' commands the bare physics then holds."""
    for _ in range(10):
        env.step(np.zeros(env.action_space.shape, np.float32))
    u = env.unwrapped
    model, data = u.model, u.data
    substeps = max(1, round(u.config.dt / model.opt.timestep))
    out = {"bare_physics_steps_per_s": physics_rate(model, data, substeps, 10 * steps)}
    if u.config.observation == "pixels":
        cam_ids = drone_camera_ids(model)
        gray, depth = u.config.gray_hw, u.config.depth_hw
        hw, passes = (gray, 1) if gray == depth else (max(gray, depth), 2)
        every = u.config.render_every  # the env renders one step in `every`; so may the reference
        out["bare_render_steps_per_s"] = every * render_rate(model, data, cam_ids, hw, steps, passes,
                                                             plain_floor=u.config.camera_floor == "plain")
        xml = plain_scene(model, data, cam_ids, np.asarray(u.obstacle_xy).reshape(-1, 2), u.config.obstacle_radius,
                          u.config.obstacle_height)
        plain = mujoco.MjModel.from_xml_string(xml)
        plain_data = mujoco.MjData(plain)
        mujoco.mj_forward(plain, plain_data)
        ids = np.arange(plain.ncam).reshape(cam_ids.shape)
        out["plain_render_steps_per_s"] = every * render_rate(plain, plain_data, ids, hw, steps, passes)
    return {k: round(v, 1) for k, v in out.items()}
