"""Simulators: own the compiled scene and step the swarm one control step (cfg.dt) at a time.

`BatchSimulator` steps B worlds of one model together, arrays shaped (B, N, ...); `Simulator` is one
world with the same calls and (N, ...) arrays. Each world reads its state back once per step.
"""

from __future__ import annotations

import mujoco
import numpy as np

from swarm_mj.config import EnvConfig
from swarm_mj.constants import GRAVITY
from swarm_mj.sim.arena import build_model
from swarm_mj.sim.dynamics import PointMass, Quadrotor
from swarm_mj.sim.worlds import Worlds

EXACT = mujoco.mjtState.mjSTATE_INTEGRATION  # all of a world's state that mj_step reads
SIM_ARRAYS = ("specific_thrust", "contacts", "obstacle_xy", "target_xy", "target_velocity")


class BatchSimulator:
    """B worlds, each with N drones, M cylinder obstacles and one mocap target marker.

    Units: metres, seconds, radians. Arrays: positions (B,N,3), velocities (B,N,3) world frame.
    """

    def __init__(self, cfg: EnvConfig, num_worlds: int = 1, threads: int = 1):
        self.cfg = cfg
        self.model = build_model(cfg)
        self.worlds = Worlds(self.model, num_worlds, cfg.num_drones, cfg.num_obstacles, threads)
        self.num_worlds = b = num_worlds
        n, m = cfg.num_drones, cfg.num_obstacles
        self.dynamics = (Quadrotor if cfg.dynamics == "quadrotor" else PointMass)(cfg, self.worlds)
        self.specific_thrust = np.full((b, n), GRAVITY)  # (B,N) m/s^2 over the last step; 0 when inactive
        self.contacts = np.zeros((3, b, n), dtype=bool)  # drone, obstacle, floor contact over the last step
        self.obstacle_xy = np.zeros((b, m, 2))
        self.target_xy = np.zeros((b, 2))
        self.target_velocity = np.zeros((b, 2))
        self._read_state()

    # --- episode control ---------------------------------------------------------------------------
    def reset(self, w: int, drone_xy, obstacle_xy, target_xy, heading) -> None:
        """Start world w: drones at cfg.altitude, level and still, yawed to heading (N,) radians."""
        cfg = self.cfg
        drone_xy = np.asarray(drone_xy, dtype=float).reshape(cfg.num_drones, 2)
        heading = np.broadcast_to(np.asarray(heading, dtype=float), (cfg.num_drones,)).copy()
        phys = self.worlds.physics[w]
        mujoco.mj_resetData(self.model, phys.data)
        phys.set_obstacle_xy(obstacle_xy)
        self.obstacle_xy[w] = phys.obstacle_xy()
        self.set_target(w, target_xy, np.zeros(2))
        self.dynamics.reset(w, drone_xy, heading)  # ends with mj_forward: contacts of the start pose
        self.contacts[:, w] = phys.contacts()  # this world's only
        self.specific_thrust[w] = GRAVITY
        self._read_state()

    def step(self, accel, active) -> None:
        """Advance every world one control step with commanded horizontal acceleration accel (B,N,2) m/s^2."""
        self.specific_thrust, self.contacts = self.dynamics.step(accel, active)
        self._read_state()

    def get_state(self) -> dict[str, np.ndarray]:
        """Copies of everything the next step reads: each world's MuJoCo state for exact re-simulation
        (mjSTATE_INTEGRATION: time, qpos, qvel, controls, applied forces, mocap poses, the solver's warm
        start), the dynamics' own state, and the last step's thrust, contacts and target."""
        physics = np.empty((self.num_worlds, mujoco.mj_stateSize(self.model, EXACT)))
        for w, data in enumerate(self.worlds.datas):
            mujoco.mj_getState(self.model, data, physics[w], EXACT)
        return {"physics": physics, "dynamics": self.dynamics.get_state(),
                **{name: getattr(self, name).copy() for name in SIM_ARRAYS}}

    def set_state(self, state: dict) -> None:
        """Put back what get_state() returned, from a simulator of the same config and number of worlds."""
        physics = np.asarray(state["physics"], dtype=np.float64)
        expected = (self.num_worlds, mujoco.mj_stateSize(self.model, EXACT))
        if physics.shape != expected:
            raise ValueError(f"a saved physics state of shape {physics.shape} is not allowed here; expected {expected} "
                             "(worlds, state size): it was saved from another config or number of worlds")
        for w, data in enumerate(self.worlds.datas):
            mujoco.mj_setState(self.model, data, physics[w], EXACT)
        self.dynamics.set_state(state["dynamics"])
        for name in SIM_ARRAYS:
            getattr(self, name)[:] = state[name]
        self.worlds.pose()  # bodies and cameras where the restored qpos puts them
        self._read_state()

    def set_target(self, w: int, xy, velocity_xy=(0.0, 0.0)) -> None:
        """Move world w's target marker; its velocity is kept for the task to read (the marker is mocap,
        so the task, not the physics, moves it each step)."""
        self.worlds.physics[w].set_target_xy(np.asarray(xy, dtype=float))
        self.target_xy[w] = xy
        self.target_velocity[w] = velocity_xy

    def _read_state(self) -> None:
        qpos, qvel = self.worlds.state()
        self.positions, self.velocities = qpos[..., :3], qvel[..., :3]
        w, x, y, z = qpos[..., 3], qpos[..., 4], qpos[..., 5], qpos[..., 6]
        self.yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Simulator:
    """One world: N drones, M cylinder obstacles, one mocap target marker, in MuJoCo.

    Units: metres, seconds, radians. Arrays: positions (N,3), velocities (N,3) world frame.
    """

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg
        self.batch = BatchSimulator(cfg, 1)
        self.model, self.data = self.batch.model, self.batch.worlds.datas[0]
        self.physics = self.batch.worlds.physics[0]

    def reset(self, drone_xy, obstacle_xy, target_xy, heading) -> None:
        """Place drones at cfg.altitude, level and still, yawed to heading (N,) radians."""
        self.batch.reset(0, drone_xy, obstacle_xy, target_xy, heading)

    def step(self, accel, active=None) -> None:
        """Advance one control step with commanded horizontal acceleration accel (N,2) m/s^2."""
        n = self.cfg.num_drones
        accel = np.asarray(accel, dtype=float).reshape(1, n, 2)
        active = np.ones((1, n), dtype=bool) if active is None else np.asarray(active, bool).reshape(1, n)
        self.batch.step(accel, active)

    def set_target(self, xy, velocity_xy=(0.0, 0.0)) -> None:
        self.batch.set_target(0, xy, velocity_xy)

    # Copies, as before the batch: a caller may keep or change what it reads.
    @property
    def positions(self) -> np.ndarray:
        return self.batch.positions[0].copy()

    @property
    def velocities(self) -> np.ndarray:
        return self.batch.velocities[0].copy()

    @property
    def yaw(self) -> np.ndarray:
        return self.batch.yaw[0].copy()

    @property
    def specific_thrust(self) -> np.ndarray:
        """(N,) ||rotor thrust|| / mass in m/s^2 averaged over the last step; 0 for inactive drones."""
        return self.batch.specific_thrust[0].copy()

    def contacts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(drone_contact, obstacle_contact, floor_contact), each (N,) bool, over the last step."""
        hit = self.batch.contacts[:, 0]
        return hit[0].copy(), hit[1].copy(), hit[2].copy()

    @property
    def obstacle_xy(self) -> np.ndarray:
        return self.batch.obstacle_xy[0].copy()

    @property
    def target_xy(self) -> np.ndarray:
        return self.batch.target_xy[0].copy()

    @property
    def target_velocity(self) -> np.ndarray:
        return self.batch.target_velocity[0].copy()

    @property
    def time(self) -> float:
        return float(self.data.time)
