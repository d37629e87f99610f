"""B worlds: B MjData of one MjModel, read and written as (B, N, ...) arrays.

The dynamics and the task compute over whole batches; only what MuJoCo needs per MjData (stepping,
writing controls, reading contacts) loops over the worlds, and that loop is a few calls each. With
`threads` > 1 (0: one per available core) the physics steps on that many threads, each stepping its own block of worlds: mj_step
releases the GIL, and each MjData is its own, so every world computes exactly what it does alone.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from swarm_mj.sim.physics import Physics


def available_cores() -> int:
    """The cores this process may run on (its affinity mask, which a scheduler or taskset may narrow)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class Worlds:
    def __init__(self, model: mujoco.MjModel, num_worlds: int, num_drones: int, num_obstacles: int,
                 threads: int = 1):
        if num_worlds < 1:
            raise ValueError(f"num_worlds={num_worlds!r} is not allowed; expected a positive integer")
        if not isinstance(threads, int | np.integer) or threads < 0:
            raise ValueError(f"physics_threads={threads!r} is not allowed; expected 0 (one per available core) "
                             "or a positive integer")
        self.model, self.b, self.n = model, num_worlds, num_drones
        self.datas = [mujoco.MjData(model) for _ in range(num_worlds)]
        first = Physics(model, self.datas[0], num_drones, num_obstacles)
        self.physics = [first] + [first.with_data(d) for d in self.datas[1:]]
        self.index = first  # the index arrays, the same for every world
        self._check_packed(first)
        # Each MjData's arrays are views of memory it keeps for life: fetched once, they spare every
        # step an attribute lookup per world and array (the bindings build a new view each time).
        self.qpos_views, self.qvel_views = [d.qpos for d in self.datas], [d.qvel for d in self.datas]
        self.ctrl_views = [d.ctrl for d in self.datas]
        # No more threads than worlds: a thread's block is at least one world.
        self.threads = min(int(threads) or available_cores(), num_worlds)
        self._blocks = [[self.datas[i] for i in block] for block in np.array_split(np.arange(num_worlds), self.threads)]
        # The calling thread steps the first block itself, so the pool holds one thread fewer.
        self._pool = ThreadPoolExecutor(self.threads - 1, "swarm_mj-physics") if self.threads > 1 else None

    def _check_packed(self, index: Physics) -> None:
        """The arena gives every drone a free joint and its five actuators, drone after drone, and
        nothing else a joint or an actuator (obstacles and the target are mocap bodies): a world's qpos,
        qvel and ctrl are its drones' rows back to back, read and written by reshaping, not gathering."""
        model, rows = self.model, np.column_stack([index.rotor_ctrl, index.yaw_ctrl])
        for name, adr, size in (("qpos", index.qpos_adr, model.nq), ("qvel", index.qvel_adr, model.nv),
                                ("ctrl", rows, model.nu)):
            if not np.array_equal(adr.ravel(), np.arange(size)):
                raise ValueError(f"the model's {name} is not the drones' rows back to back ({adr.tolist()} of "
                                 f"{size}); swarm_mj.sim.worlds reads it by reshaping")

    # --- drones, all worlds -----------------------------------------------------------------------
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(B, N, 7) position and quaternion (w x y z) and (B, N, 6) world linear and body angular
        velocity of every drone: fresh arrays, each gathered from every world in one call."""
        return (np.concatenate(self.qpos_views).reshape(self.b, self.n, 7),
                np.concatenate(self.qvel_views).reshape(self.b, self.n, 6))

    def set_controls(self, ctrl: np.ndarray) -> None:
        """(B, N, 5) controls, each drone's four rotor thrusts and yaw torque, into every world's data.ctrl."""
        for data_ctrl, row in zip(self.ctrl_views, ctrl.reshape(self.b, -1)):
            data_ctrl[:] = row

    def step(self, nstep: int = 1) -> None:
        if self._pool is None:
            self._step_block(self.datas, nstep)
            return
        others = [self._pool.submit(self._step_block, block, nstep) for block in self._blocks[1:]]
        self._step_block(self._blocks[0], nstep)
        for done in others:
            done.result()  # re-raises a worker's error here

    def _step_block(self, datas: list[mujoco.MjData], nstep: int) -> None:
        for data in datas:
            mujoco.mj_step(self.model, data, nstep)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
        self._pool = None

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
