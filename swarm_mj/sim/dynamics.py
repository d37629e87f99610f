"""Two drone dynamics behind one interface, vectorised over the swarm with numpy.

Both take a commanded horizontal acceleration (N,2) in m/s^2 (already clipped to a_max by the caller)
and an `active` mask; inactive (crashed) drones are held still where they are and report zero thrust.
`step` returns (specific_thrust (N,), contacts (3,N) bool: drone, obstacle, floor) with contacts
OR-ed over every physics evaluation inside the control step.
"""

from __future__ import annotations

import mujoco
import numpy as np

from swarm_mj.config import EnvConfig
from swarm_mj.constants import GRAVITY
from swarm_mj.sim.physics import Physics

TRAVEL_SPEED = 0.3  # m/s: above this the drone yaws toward its velocity; below it keeps its heading


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


class PointMass:
    """The paper's kinematic model, eq. (1), written into MuJoCo kinematically.

    v' = v + a dt, then the speed cap: if |v'| > v_max, v' is scaled to v_max (direction kept).
    x' = x + (v + v') dt / 2, the trapezoid of old and new velocity. Uncapped this is exactly eq. (1),
    x' = x + v dt + a dt^2 / 2; capped, the position follows the velocity the drone actually had.
    Altitude is fixed at cfg.altitude, attitude level, yaw along v' (kept when v' is ~0).
    Specific thrust is ||(a_eff_x, a_eff_y, g)|| with a_eff = (v' - v)/dt, the acceleration actually
    applied (equal to the command unless the cap bit).
    """

    def __init__(self, cfg: EnvConfig, physics: Physics):
        self.cfg, self.phys = cfg, physics
        self.vel = np.zeros((physics.n, 2))
        self.yaw = np.zeros(physics.n)

    def reset(self, drone_xy: np.ndarray, heading: np.ndarray) -> None:
        self.vel[:] = 0.0
        self.yaw[:] = heading
        self._write(np.asarray(drone_xy, dtype=float))

    def _write(self, xy: np.ndarray) -> None:
        pos = np.column_stack([xy, np.full(len(xy), self.cfg.altitude)])
        vel = np.column_stack([self.vel, np.zeros(len(xy))])
        self.phys.set_drone_state(np.arange(self.phys.n), pos, self.yaw, vel)
        mujoco.mj_forward(self.phys.model, self.phys.data)  # kinematics + collision: contacts

    def step(self, accel: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dt, vmax = self.cfg.dt, self.cfg.v_max
        active = np.asarray(active, dtype=bool)
        xy = self.phys.drone_positions()[:, :2]
        v0 = np.where(active[:, None], self.vel, 0.0)
        v1 = v0 + np.where(active[:, None], accel, 0.0) * dt
        speed = np.linalg.norm(v1, axis=1)
        v1 *= np.minimum(1.0, vmax / np.maximum(speed, 1e-12))[:, None]
        xy = xy + 0.5 * (v0 + v1) * dt
        moving = np.linalg.norm(v1, axis=1) > 1e-6
        self.yaw = np.where(moving, np.arctan2(v1[:, 1], v1[:, 0]), self.yaw)
        self.vel = v1
        self._write(xy)
        a_eff = (v1 - v0) / dt
        thrust = np.sqrt((a_eff ** 2).sum(axis=1) + GRAVITY ** 2)
        return np.where(active, thrust, 0.0), np.stack(self.phys.contacts())


class QuadrotorController:
    """Cascaded controller: horizontal acceleration -> force -> roll/pitch/yaw -> torques -> rotors.

    Outer loop (once per control step): the command is integrated into a reference velocity with
    the point mass's own cap (|v_ref| <= v_max), and the drone flies a_ff + K_VEL (v_ref - v): the feed-forward gives
    the response, the feedback removes the lag of the attitude loop, so the quadrotor follows the
    paper's eq. (1) closely. As a guard the result then loses its component along the velocity beyond
    K_SPEED (v_max - |v|): no acceleration at v_max, braking above it. Altitude is a PD to cfg.altitude. The force vector sets the
    desired roll and pitch exactly for a ZYX attitude (tilts stay below MAX_TILT, far from gimbal
    lock), yaw tracks the direction of travel with a wrapped error. Inner loop (every substep): PD on
    the Euler errors with body rates as the derivative. Gains are natural frequencies times the model's inertia.
    Written as flat (N,) arithmetic: the controller runs every substep and numpy call overhead, not
    flops, is its cost.
    """

    K_VEL = 2.0  # 1/s: velocity-reference feedback
    MAX_SLIP = 0.5  # m/s: the reference never runs further than this ahead of the drone (anti-windup)
    K_SPEED = 4.0  # 1/s: how hard the guard holds the speed cap
    W_ALT, Z_ALT = 4.0, 1.0  # altitude loop: natural frequency (rad/s), damping ratio
    W_ATT, Z_ATT = 18.0, 0.9  # roll/pitch loop (omega h = 0.23 at the 80 Hz controller rate)
    W_YAW, Z_YAW = 6.0, 1.0  # yaw loop
    MAX_TILT = np.radians(35.0)

    def __init__(self, cfg: EnvConfig, physics: Physics):
        self.cfg, self.phys = cfg, physics
        self.yaw_ref = np.zeros(physics.n)
        j = physics.inertia
        self.k_att = j[:, :2] * self.W_ATT ** 2  # (N,2): roll, pitch
        self.d_att = j[:, :2] * 2.0 * self.Z_ATT * self.W_ATT
        self.k_yaw = j[:, 2] * self.W_YAW ** 2
        self.d_yaw = j[:, 2] * 2.0 * self.Z_YAW * self.W_YAW
        # Mixer: rotor i at (x_i, y_i) gives thrust f_i, roll torque y_i f_i, pitch torque -x_i f_i.
        # The minimum-norm inverse of that 3x4 map splits (T, tau_x, tau_y) over the rotors.
        x, y = physics.rotor_xy[:, 0], physics.rotor_xy[:, 1]
        self.mixer_t = np.linalg.pinv(np.stack([np.ones(4), y, -x])).T  # (3,4)
        self.tan_tilt = np.tan(self.MAX_TILT)
        self.rotor_lo, self.rotor_hi = physics.rotor_range[:, 0], physics.rotor_range[:, 1]
        self.yaw_lo, self.yaw_hi = physics.yaw_range
        self._err = np.zeros((physics.n, 2))

    def reset(self, heading: np.ndarray) -> None:
        self.yaw_ref = np.array(heading, dtype=float)
        self.v_ref = np.zeros((self.phys.n, 2))
        self.accel = np.zeros((self.phys.n, 2))  # outer-loop output: world horizontal m/s^2
        self.up = np.full(self.phys.n, GRAVITY)  # outer-loop output: vertical specific force

    def outer(self, accel: np.ndarray, active: np.ndarray) -> None:
        """Once per control step (20 Hz is plenty for these slow loops): velocity reference,
        speed guard, altitude PD and yaw reference. The inner loop runs every substep."""
        cfg, dt = self.cfg, self.cfg.dt
        qpos, qvel = self.phys.qpos, self.phys.qvel
        vel = qvel[:, :2]
        speed = np.sqrt((vel * vel).sum(axis=1))
        # Reference velocity: the point mass's own update, cap included.
        v_end = self.v_ref + accel * dt
        v_end *= np.minimum(1.0, cfg.v_max / np.maximum(np.sqrt((v_end * v_end).sum(axis=1)), 1e-12))[:, None]
        a_ff = (v_end - self.v_ref) / dt
        slip = self.v_ref - vel
        slip *= np.minimum(1.0, self.MAX_SLIP / np.maximum(np.sqrt((slip * slip).sum(axis=1)), 1e-12))[:, None]
        a = a_ff + self.K_VEL * slip
        self.v_ref = np.where(active[:, None], v_end, 0.0)
        # Guard: drop the part of a that would push the measured speed past v_max.
        vhat = vel / np.maximum(speed, 1e-9)[:, None]
        excess = np.maximum((a * vhat).sum(axis=1) - self.K_SPEED * (cfg.v_max - speed), 0.0)
        self.accel = a - excess[:, None] * vhat
        up = GRAVITY + self.W_ALT ** 2 * (cfg.altitude - qpos[:, 2]) - 2 * self.Z_ALT * self.W_ALT * qvel[:, 2]
        self.up = np.maximum(up, 0.2 * GRAVITY)
        self.yaw_ref = np.where(speed > TRAVEL_SPEED, np.arctan2(vel[:, 1], vel[:, 0]), self.yaw_ref)

    def inner(self) -> tuple[np.ndarray, np.ndarray]:
        """Every substep: (N,4) rotor thrusts in N and (N,) yaw torques in N m, clipped to the
        actuator ranges, realising the outer loop's acceleration at the current attitude."""
        phys = self.phys
        qpos, rates = phys.qpos, phys.qvel[:, 3:]  # one gather each
        w, x, y, z = qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6]
        xx, yy = x * x, y * y
        r_zz = 1.0 - 2.0 * (xx + yy)  # = cos(roll) cos(pitch)
        roll = np.arctan2(2.0 * (w * x + y * z), r_zz)
        pitch = np.arcsin(np.minimum(np.maximum(2.0 * (w * y - z * x), -1.0), 1.0))
        yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (yy + z * z))
        # Command in the heading frame; tilt-limited so a sustained push never tips the airframe.
        a, up = self.accel, self.up
        c, s = np.cos(yaw), np.sin(yaw)
        fwd, left = c * a[:, 0] + s * a[:, 1], c * a[:, 1] - s * a[:, 0]
        scale = np.minimum(1.0, self.tan_tilt * up / np.maximum(np.hypot(fwd, left), 1e-9)) / up
        pitch_d = np.arctan(fwd * scale)
        err = self._err
        err[:, 0] = np.arctan(-left * scale * np.cos(pitch_d)) - roll  # exact for R = Rz Ry Rx
        err[:, 1] = pitch_d - pitch
        tau = self.k_att * err - self.d_att * rates[:, :2]
        tau_z = self.k_yaw * _wrap(self.yaw_ref - yaw) - self.d_yaw * rates[:, 2]
        rotors = (phys.mass * up / r_zz)[:, None] * self.mixer_t[0] + tau @ self.mixer_t[1:]
        # minimum/maximum rather than np.clip: same result, a third of the call overhead.
        rotors = np.minimum(np.maximum(rotors, self.rotor_lo), self.rotor_hi)
        return rotors, np.minimum(np.maximum(tau_z, self.yaw_lo), self.yaw_hi)


class Quadrotor:
    """Free-body quadrotors flown by QuadrotorController; physics runs `substeps` MuJoCo steps per
    control step and the controller is re-evaluated every `ctrl_every` of them (zero-order hold)."""

    def __init__(self, cfg: EnvConfig, physics: Physics, ctrl_every: int = 1):
        self.cfg, self.phys = cfg, physics
        self.ctrl = QuadrotorController(cfg, physics)
        self.substeps = max(1, int(round(cfg.dt / physics.model.opt.timestep)))
        self.ctrl_every = ctrl_every
        self.hold_qpos = np.zeros((physics.n, 7))
        self.was_active = np.ones(physics.n, dtype=bool)
        self.hover_force = physics.mass * GRAVITY  # gravity compensation of a held drone

    def reset(self, drone_xy: np.ndarray, heading: np.ndarray) -> None:
        phys = self.phys
        pos = np.column_stack([drone_xy, np.full(phys.n, self.cfg.altitude)])
        phys.set_drone_state(np.arange(phys.n), pos, heading)
        phys.data.xfrc_applied[:] = 0.0
        hover = self.hover_force / 4.0
        phys.data.ctrl[phys.rotor_ctrl] = hover[:, None]
        phys.data.ctrl[phys.yaw_ctrl] = 0.0
        self.ctrl.reset(heading)
        self.was_active[:] = True
        mujoco.mj_forward(phys.model, phys.data)

    def _hold(self, active: np.ndarray) -> None:
        """Crashed drones: snapshot where they stopped, then pin them there, weightless and still."""
        phys = self.phys
        newly = self.was_active & ~active
        if newly.any():
            self.hold_qpos[newly] = phys.qpos[newly]
            phys.data.xfrc_applied[phys.drone_core[newly], 2] = self.hover_force[newly]
        self.was_active = active.copy()
        frozen = ~active
        if frozen.any():
            phys.data.qpos[phys.qpos_adr[frozen]] = self.hold_qpos[frozen]
            phys.data.qvel[phys.qvel_adr[frozen]] = 0.0

    def step(self, accel: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        phys = self.phys
        active = np.asarray(active, dtype=bool)
        thrust_sum = np.zeros(phys.n)
        hits = np.zeros((3, phys.n), dtype=bool)
        ticks = 0
        self._hold(active)
        self.ctrl.outer(accel, active)
        for _ in range(0, self.substeps, self.ctrl_every):
            self._hold(active)
            rotors, tau_z = self.ctrl.inner()
            rotors[~active] = 0.0
            tau_z[~active] = 0.0
            phys.data.ctrl[phys.rotor_ctrl] = rotors
            phys.data.ctrl[phys.yaw_ctrl] = tau_z
            mujoco.mj_step(phys.model, phys.data, self.ctrl_every)
            thrust_sum += rotors.sum(axis=1)  # parallel rotor axes: ||sum of vectors|| = sum
            hits |= np.stack(phys.contacts())
            ticks += 1
        self._hold(active)
        mujoco.mj_forward(phys.model, phys.data)
        return thrust_sum / (ticks * phys.mass), hits
