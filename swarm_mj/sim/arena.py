"""Scene composition with dm_control.mjcf: one arena, N attached quadrotors, M obstacles, a target marker.

Each physical thing is its own MJCF beside the code (assets/); copies are attached under name prefixes,
so element names in the compiled model are e.g. "uav_0/core", "obstacle_2", "target".
"""

from __future__ import annotations

import math

import mujoco
from dm_control import mjcf

from swarm_mj import constants
from swarm_mj.config import EnvConfig

OBSTACLE_RGBA = (0.55, 0.55, 0.6, 1.0)
TARGET_RGBA = (1.0, 0.1, 0.1, 1.0)
HULL_RGBA = (0.2, 0.2, 0.25, 1.0)  # the airframe's colour, opaque


def drone_name(index: int) -> str:
    return f"{constants.DRONE_PREFIX}{index}"


def obstacle_name(index: int) -> str:
    return f"{constants.OBSTACLE_PREFIX}{index}"


def _add_obstacles(root: mjcf.RootElement, cfg: EnvConfig) -> None:
    # Mocap bodies: fixed in the world like static bodies, but placed through data.mocap_pos, so every
    # MjData of one model (the worlds of a batch) has its own field. They start far outside the region
    # so an un-reset world has a clear field.
    half = 0.5 * cfg.obstacle_height
    for j in range(cfg.num_obstacles):
        body = root.worldbody.add("body", name=obstacle_name(j), mocap=True, pos=[100.0 + 5 * j, 100.0, half])
        body.add("geom", name=obstacle_name(j), type="cylinder", size=[cfg.obstacle_radius, half],
                 rgba=OBSTACLE_RGBA, contype=2, conaffinity=1)


def _add_target(root: mjcf.RootElement, cfg: EnvConfig) -> None:
    # A mocap body: moved by the task, never simulated, never collides.
    body = root.worldbody.add("body", name=constants.TARGET_BODY, mocap=True, pos=[0.0, 0.0, cfg.altitude])
    body.add("geom", name="target_marker", type="sphere", size=[0.2], rgba=TARGET_RGBA,
             contype=0, conaffinity=0, group=1)
    # A pole down to the floor makes the marker's ground position readable in the overview video;
    # group 2 is overview-only (drone cameras skip it, one draw call fewer per camera).
    body.add("geom", name="target_pole", type="cylinder", size=[0.03, 0.5 * cfg.altitude],
             pos=[0.0, 0.0, -0.5 * cfg.altitude], rgba=TARGET_RGBA, contype=0, conaffinity=0, group=2)


def camera_names(num_cameras: int) -> list[str]:
    """`eye` (straight ahead, as in quadrotor.xml) and `eye_<strip index>` for the others."""
    centre = (num_cameras - 1) // 2
    return [constants.EYE_CAMERA if k == centre else f"{constants.EYE_CAMERA}_{k}" for k in range(num_cameras)]


def _add_camera_ring(drone: mjcf.RootElement, cfg: EnvConfig) -> None:
    eye = drone.find("camera", constants.EYE_CAMERA)
    eye.fovy = cfg.camera_fovy_deg
    reach = float(eye.pos[0])  # the forward camera's offset ahead of the centre, kept by every camera
    for name, yaw in zip(camera_names(cfg.num_cameras), cfg.camera_yaws_deg):
        if name == constants.EYE_CAMERA:
            continue
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        # The forward camera's axes turned by yaw about body z: image x is the body's right, (s, -c, 0).
        eye.parent.add("camera", name=name, pos=[reach * c, reach * s, float(eye.pos[2])],
                       xyaxes=[s, -c, 0.0, 0.0, 0.0, 1.0], fovy=cfg.camera_fovy_deg)


def _attach_drones(root: mjcf.RootElement, cfg: EnvConfig) -> None:
    for i in range(cfg.num_drones):
        drone = mjcf.from_path(str(constants.QUADROTOR_XML))
        drone.model = drone_name(i)  # the attachment prefix: "uav_0/..."
        _add_camera_ring(drone, cfg)
        if cfg.visible_hulls:  # group 1: drawn by the drones' cameras and the overview alike
            hull = drone.find("geom", "hull")
            hull.group, hull.rgba = 1, HULL_RGBA
            # The opaque 0.25 m sphere hides the airframe (its farthest vertex is 0.24 m out; a rotor tip
            # grazes the tessellated sphere's edge in about one pixel of a million): the mesh would cost
            # every camera a draw call for nothing.
            drone.find("geom", "airframe").remove()
        # MuJoCo allows a free joint only on a top-level body, and attach() nests the drone's root
        # body under an attachment frame; so the joint moves from the airframe onto that frame.
        drone.find("joint", "root").remove()
        frame = root.attach(drone)
        frame.add("freejoint", name="root")
        # Spread the un-reset drones so they start out of contact; reset places them properly.
        frame.pos = [2.0 * i, 0.0, cfg.altitude]


def build_mjcf(cfg: EnvConfig) -> mjcf.RootElement:
    """The composed scene as an MJCF tree (not compiled)."""
    root = mjcf.from_path(str(constants.ARENA_XML))
    _attach_drones(root, cfg)
    _add_obstacles(root, cfg)
    _add_target(root, cfg)
    return root


def build_model(cfg: EnvConfig) -> mujoco.MjModel:
    """Compile the composed scene straight to an MjModel (no dm_control Physics wrapper)."""
    root = build_mjcf(cfg)
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
