"""B worlds: B MjData of one MjModel, read and written as (B, N, ...) arrays.

The dynamics and the task compute over whole batches; only what MuJoCo needs per MjData (stepping,
writing controls, reading contacts) loops over the worlds, and that loop is a few calls each.
"""

from __future__ import annotations

import mujoco
import numpy as np

from swarm_mj.sim.physics import Physics


class Worlds:
    def __init__(self, model: mujoco.MjModel, num_worlds: int, num_drones: int, num_obstacles: int):
        if num_worlds < 1:
            raise ValueError(f"num_worlds={num_worlds!r} is not allowed; expected a positive integer")
        self.model, self.b, self.n = model, num_worlds, num_drones
        self.datas = [mujoco.MjData(model) for _ in range(num_worlds)]
        first = Physics(model, self.datas[0], num_drones, num_obstacles)
        self.physics = [first] + [first.with_data(d) for d in self.datas[1:]]
        self.index = first  # the index arrays, the same for every world
        self._ctrl = np.zeros((num_worlds, model.nu))

    # --- drones, all worlds -----------------------------------------------------------------------
    def qpos(self) -> np.ndarray:
        """(B, N, 7) position and quaternion (w x y z) of every drone."""
        if self.b == 1:  # no stack: the single env's every substep
            return self.datas[0].qpos[self.index.qpos_adr][None]
        return np.stack([d.qpos for d in self.datas])[:, self.index.qpos_adr]

    def qvel(self) -> np.ndarray:
        """(B, N, 6) world linear and body angular velocity of every drone."""
        if self.b == 1:
            return self.datas[0].qvel[self.index.qvel_adr][None]
        return np.stack([d.qvel for d in self.datas])[:, self.index.qvel_adr]

    def set_controls(self, rotors: np.ndarray, yaw_torque: np.ndarray) -> None:
        """(B, N, 4) rotor thrusts and (B, N) yaw torques into every world's data.ctrl."""
        ctrl = self._ctrl
        ctrl[:, self.index.rotor_ctrl] = rotors
        ctrl[:, self.index.yaw_ctrl] = yaw_torque
        for data, row in zip(self.datas, ctrl):
            data.ctrl[:] = row

    def step(self, nstep: int = 1) -> None:
        for data in self.datas:
            mujoco.mj_step(self.model, data, nstep)

    def forward(self) -> None:
        for data in self.datas:
            mujoco.mj_forward(self.model, data)

    def contacts(self) -> np.ndarray:
        """(3, B, N) bool: each drone touching (another drone, an obstacle, the floor) in data.contact."""
        hit = np.zeros((3, self.b, self.n), dtype=bool)
        for w, (data, phys) in enumerate(zip(self.datas, self.physics)):
            if data.ncon:  # most steps touch nothing: skip the classification
                hit[:, w] = phys.contacts()
        return hit
