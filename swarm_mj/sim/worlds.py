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
        self._qpos, self._qvel = np.zeros((num_worlds, model.nq)), np.zeros((num_worlds, model.nv))
        # Each MjData's arrays are views of memory it keeps for life: fetched once, they spare every
        # step an attribute lookup per world and array (the bindings build a new view each time).
        self.views = [(d.qpos, d.qvel, d.ctrl) for d in self.datas]

    # --- drones, all worlds -----------------------------------------------------------------------
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(B, N, 7) position and quaternion (w x y z) and (B, N, 6) world linear and body angular
        velocity of every drone, gathered in one pass over the worlds."""
        qpos, qvel = self._qpos, self._qvel
        for w, (q, v, _) in enumerate(self.views):
            qpos[w] = q
            qvel[w] = v
        return qpos[:, self.index.qpos_adr], qvel[:, self.index.qvel_adr]

    def set_controls(self, rotors: np.ndarray, yaw_torque: np.ndarray) -> None:
        """(B, N, 4) rotor thrusts and (B, N) yaw torques into every world's data.ctrl."""
        ctrl = self._ctrl
        ctrl[:, self.index.rotor_ctrl] = rotors
        ctrl[:, self.index.yaw_ctrl] = yaw_torque
        for (_, _, data_ctrl), row in zip(self.views, ctrl):
            data_ctrl[:] = row

    def step(self, nstep: int = 1) -> None:
        for data in self.datas:
            mujoco.mj_step(self.model, data, nstep)

    def pose(self) -> None:
        """Bodies, geoms, cameras and lights where qpos puts them: all that rendering and readers of
        data.xpos need after mj_step, without mj_forward's collision and dynamics (the next mj_step
        computes those itself)."""
        for data in self.datas:
            mujoco.mj_kinematics(self.model, data)
            mujoco.mj_camlight(self.model, data)

    def touching(self) -> list[tuple[int, np.ndarray]]:
        """(world, a copy of its contact geom pairs (K, 2)) of every world touching anything now; most
        steps touch nothing, so most worlds cost one read of ncon."""
        return [(w, data.contact.geom[:data.ncon].copy()) for w, data in enumerate(self.datas) if data.ncon]

    def classify(self, touching: list[tuple[int, np.ndarray]]) -> np.ndarray:
        """(3, B, N) bool: each drone touching (another drone, an obstacle, the floor) in any of the
        `touching()` lists given, all classified together in one pass."""
        if not touching:
            return np.zeros((3, self.b, self.n), dtype=bool)
        world = np.repeat([w for w, _ in touching], [len(pairs) for _, pairs in touching])
        return self.index.classify(np.concatenate([pairs for _, pairs in touching]), world, self.b)

    def contacts(self) -> np.ndarray:
        """classify() of the contacts now."""
        return self.classify(self.touching())
