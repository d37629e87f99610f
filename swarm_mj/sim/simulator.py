"""Simulator: owns the compiled scene and steps the swarm one control step (cfg.dt) at a time."""

from __future__ import annotations

import mujoco
import numpy as np

from swarm_mj.config import EnvConfig
from swarm_mj.sim.arena import build_model
from swarm_mj.sim.dynamics import PointMass, Quadrotor
from swarm_mj.sim.physics import Physics


class Simulator:
    """N drones, M cylinder obstacles, one mocap target marker, in MuJoCo.

    Units: metres, seconds, radians. Arrays: positions (N,3), velocities (N,3) world frame.
    """

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg
        self.model = build_model(cfg)
        self.data = mujoco.MjData(self.model)
        self.physics = Physics(self.model, self.data, cfg.num_drones, cfg.num_obstacles)
        if cfg.dynamics == "quadrotor":
            self.dynamics = Quadrotor(cfg, self.physics)
        else:
            self.dynamics = PointMass(cfg, self.physics)
        n = cfg.num_drones
        self._thrust = np.full(n, 9.81)
        self._contacts = np.zeros((3, n), dtype=bool)
        self.target_velocity = np.zeros(2)

    # --- episode control ---------------------------------------------------------------------------
    def reset(self, drone_xy, obstacle_xy, target_xy, heading) -> None:
        """Place drones at cfg.altitude, level and still, yawed to heading (N,) radians."""
        cfg = self.cfg
        drone_xy = np.asarray(drone_xy, dtype=float).reshape(cfg.num_drones, 2)
        heading = np.broadcast_to(np.asarray(heading, dtype=float), (cfg.num_drones,)).copy()
        mujoco.mj_resetData(self.model, self.data)
        self.physics.set_obstacle_xy(obstacle_xy)
        self.set_target(target_xy, np.zeros(2))
        self.dynamics.reset(drone_xy, heading)  # ends with mj_forward: contacts of the start pose
        self._contacts = np.stack(self.physics.contacts())
        self._thrust = np.full(cfg.num_drones, 9.81)

    def step(self, accel, active=None) -> None:
        """Advance one control step with commanded horizontal acceleration accel (N,2) m/s^2."""
        accel = np.asarray(accel, dtype=float).reshape(self.cfg.num_drones, 2)
        active = np.ones(self.cfg.num_drones, dtype=bool) if active is None else np.asarray(active, bool)
        self._thrust, self._contacts = self.dynamics.step(accel, active)

    def set_target(self, xy, velocity_xy=(0.0, 0.0)) -> None:
        """Move the target marker; its velocity is kept for the task to read (the marker is mocap,
        so the task, not the physics, moves it each step)."""
        self.physics.set_target_xy(np.asarray(xy, dtype=float))
        self.target_velocity = np.asarray(velocity_xy, dtype=float).copy()

    # --- state ------------------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        return self.physics.drone_positions()

    @property
    def velocities(self) -> np.ndarray:
        return self.physics.drone_velocities()

    @property
    def yaw(self) -> np.ndarray:
        return self.physics.drone_yaw()

    @property
    def specific_thrust(self) -> np.ndarray:
        """(N,) ||rotor thrust|| / mass in m/s^2 averaged over the last step; 0 for inactive drones."""
        return self._thrust.copy()

    def contacts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(drone_contact, obstacle_contact, floor_contact), each (N,) bool, over the last step."""
        return self._contacts[0].copy(), self._contacts[1].copy(), self._contacts[2].copy()

    @property
    def obstacle_xy(self) -> np.ndarray:
        return self.physics.obstacle_xy()

    @property
    def target_xy(self) -> np.ndarray:
        return self.physics.target_xy()

    @property
    def time(self) -> float:
        return float(self.data.time)
