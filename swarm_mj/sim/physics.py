"""Named accessors over (MjModel, MjData): every index is resolved once, by name, into numpy arrays.

Task code and dynamics read drones, obstacles and the target through this class, never through raw
MuJoCo indices, so the layout of the compiled model stays a private matter of arena.py.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from swarm_mj import constants
from swarm_mj.sim.arena import drone_name, obstacle_name

# Geom kinds for contact classification.
OTHER, DRONE, OBSTACLE, FLOOR = 0, 1, 2, 3


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    index = mujoco.mj_name2id(model, obj, name)
    if index < 0:
        raise KeyError(f"{obj.name} {name!r} is not in the model")
    return index


class Physics:
    """Cached index arrays and vectorised reads/writes for N drones, M obstacles and one target."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, num_drones: int, num_obstacles: int):
        self.model, self.data = model, data
        self.n, self.m = num_drones, num_obstacles
        body, geom = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM
        # The free body is the attachment frame "uav_i/"; the airframe "uav_i/core" is welded to it.
        self.drone_body = np.array([_id(model, body, drone_name(i) + "/") for i in range(self.n)])
        self.drone_core = np.array([_id(model, body, drone_name(i) + "/core") for i in range(self.n)])
        jnt = model.body_jntadr[self.drone_body]
        self.qpos_adr = model.jnt_qposadr[jnt][:, None] + np.arange(7)  # (N,7): xyz, quaternion wxyz
        self.qvel_adr = model.jnt_dofadr[jnt][:, None] + np.arange(6)  # (N,6): world lin, body ang
        self.mass = model.body_subtreemass[self.drone_body].copy()
        self.inertia = model.body_inertia[self.drone_core].copy()  # (N,3) principal, body frame
        self.obstacle_body = np.array([_id(model, body, obstacle_name(j)) for j in range(self.m)], dtype=int)
        self.obstacle_mocap = model.body_mocapid[self.obstacle_body]
        self.target_mocap = model.body_mocapid[_id(model, body, constants.TARGET_BODY)]
        self._actuators(model)
        self._geom_maps(model, geom)

    def with_data(self, data: mujoco.MjData) -> Physics:
        """The same accessors over another MjData of this model (another world of a batch)."""
        other = copy.copy(self)
        other.data = data
        return other

    def _actuators(self, model: mujoco.MjModel) -> None:
        act = mujoco.mjtObj.mjOBJ_ACTUATOR
        rotors = ("thrust_fl", "thrust_fr", "thrust_rl", "thrust_rr")
        self.rotor_ctrl = np.array([[_id(model, act, f"{drone_name(i)}/{r}") for r in rotors]
                                    for i in range(self.n)])  # (N,4)
        self.yaw_ctrl = np.array([_id(model, act, f"{drone_name(i)}/yaw") for i in range(self.n)])
        site = model.actuator_trnid[self.rotor_ctrl[0], 0]
        self.rotor_xy = model.site_pos[site, :2].copy()  # (4,2) rotor positions in the body frame
        self.rotor_range = model.actuator_ctrlrange[self.rotor_ctrl[0]].copy()  # (4,2)
        self.yaw_range = model.actuator_ctrlrange[self.yaw_ctrl[0]].copy()  # (2,)

    def _geom_maps(self, model: mujoco.MjModel, geom: mujoco.mjtObj) -> None:
        # geom -> drone index (-1 if none) and geom -> kind, so contacts classify with fancy indexing.
        root_to_drone = np.full(model.nbody, -1)
        root_to_drone[self.drone_body] = np.arange(self.n)
        self.geom_drone = root_to_drone[model.body_rootid[model.geom_bodyid]]
        self.geom_kind = np.full(model.ngeom, OTHER)
        self.geom_kind[self.geom_drone >= 0] = DRONE
        for j in range(self.m):
            self.geom_kind[_id(model, geom, obstacle_name(j))] = OBSTACLE
        self.geom_kind[_id(model, geom, "floor")] = FLOOR
        self.geom_row = np.array([3, 0, 1, 2])[self.geom_kind]  # kind -> row of contacts(): OTHER is row 3
        # Contact pair (g1, g2) -> for each side, the flat index into (4, N) of "this side's drone touches
        # the other side's kind", or 4N (a spare column) where this side is no drone.
        code = np.where(self.geom_drone[:, None] >= 0, self.geom_row[None, :] * self.n + self.geom_drone[:, None],
                        4 * self.n)  # [g, h]: g's drone touching h
        self.pair_code = np.stack([code, code.T], axis=-1)  # (ngeom, ngeom, 2)

    # --- drones -----------------------------------------------------------------------------------
    @property
    def qpos(self) -> np.ndarray:
        return self.data.qpos[self.qpos_adr]

    @property
    def qvel(self) -> np.ndarray:
        return self.data.qvel[self.qvel_adr]

    def drone_positions(self) -> np.ndarray:
        return self.data.qpos[self.qpos_adr[:, :3]]

    def drone_velocities(self) -> np.ndarray:
        """World-frame linear velocity (a free joint's first three dofs are in the world frame)."""
        return self.data.qvel[self.qvel_adr[:, :3]]

    def drone_quat(self) -> np.ndarray:
        return self.data.qpos[self.qpos_adr[:, 3:]]

    def drone_rotation(self) -> np.ndarray:
        """(N,3,3) body-to-world rotations from qpos (data.xmat lags one step behind mj_step)."""
        w, x, y, z = self.drone_quat().T
        return np.stack([
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ], axis=1)

    def drone_body_rates(self) -> np.ndarray:
        """(N,3) angular velocity in the body frame (free joint angular dofs are body-local)."""
        return self.data.qvel[self.qvel_adr[:, 3:]]

    def drone_yaw(self) -> np.ndarray:
        q = self.drone_quat()
        w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

    def set_drone_state(self, index: np.ndarray, pos: np.ndarray, yaw: np.ndarray,
                        vel: np.ndarray | None = None) -> None:
        """Level attitude at the given yaw; linear velocity vel (default 0), no rotation."""
        index = np.asarray(index)
        half = 0.5 * np.asarray(yaw)
        quat = np.stack([np.cos(half), np.zeros_like(half), np.zeros_like(half), np.sin(half)], axis=-1)
        self.data.qpos[self.qpos_adr[index]] = np.concatenate([pos, quat], axis=-1)
        qvel = np.zeros((len(index), 6))
        if vel is not None:
            qvel[:, :3] = vel
        self.data.qvel[self.qvel_adr[index]] = qvel

    # --- obstacles and target --------------------------------------------------------------------
    def obstacle_xy(self) -> np.ndarray:
        return self.data.mocap_pos[self.obstacle_mocap, :2].copy()

    def set_obstacle_xy(self, xy: np.ndarray) -> None:
        xy = np.asarray(xy, dtype=float).reshape(self.m, 2)
        self.data.mocap_pos[self.obstacle_mocap, :2] = xy

    def target_xy(self) -> np.ndarray:
        return self.data.mocap_pos[self.target_mocap, :2].copy()

    def set_target_xy(self, xy: np.ndarray) -> None:
        self.data.mocap_pos[self.target_mocap, :2] = xy

    # --- contacts --------------------------------------------------------------------------------
    def contacts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per drone: touching (another drone, an obstacle, the floor) in the current data.contact."""
        ncon = self.data.ncon
        hit = self.classify(self.data.contact.geom[:ncon], np.zeros(ncon, dtype=np.int64), 1)[:, 0]
        return hit[0], hit[1], hit[2]

    def classify(self, pairs: np.ndarray, world: np.ndarray, num_worlds: int) -> np.ndarray:
        """(3, B, N) bool from contact geom pairs (K, 2) of any worlds of this model, `world` (K,) saying
        whose: each drone touching (another drone, an obstacle, the floor)."""
        hit = np.zeros((num_worlds, 4 * self.n + 1), dtype=bool)  # rows drone, obstacle, floor, other; spare
        hit[world[:, None], self.pair_code[pairs[:, 0], pairs[:, 1]]] = True
        return hit[:, :-1].reshape(num_worlds, 4, self.n).transpose(1, 0, 2)[:3]
