"""Two drone dynamics behind one interface, over every world and drone at once (numpy; the quadrotor's
controller loops compiled, swarm_mj.sim.control_kernels).

Both step B worlds of N drones (swarm_mj.sim.worlds.Worlds) at once. They take a commanded horizontal
acceleration (B,N,2) in m/s^2 (already clipped to a_max by the caller) and an `active` mask (B,N);
inactive (crashed) drones are held still where they are and report zero thrust. `step` returns
(specific_thrust (B,N), contacts (3,B,N) bool: drone, obstacle, floor) with contacts OR-ed over every
physics evaluation inside the control step. `reset(w, ...)` starts world w alone.
"""

from __future__ import annotations

import mujoco
import numpy as np

from swarm_mj.config import EnvConfig
from swarm_mj.constants import GRAVITY
from swarm_mj.sim.control_kernels import attitude_controls, outer_loop
from swarm_mj.sim.worlds import Worlds

TRAVEL_SPEED = 0.3  # m/s: above this the drone yaws toward its velocity; below it keeps its heading

class PointMass:
    """The paper's kinematic model, eq. (1), written into MuJoCo kinematically.

    v' = v + a dt, then the speed cap: if |v'| > v_max, v' is scaled to v_max (direction kept).
    x' = x + (v + v') dt / 2, the trapezoid of old and new velocity. Uncapped this is exactly eq. (1),
    x' = x + v dt + a dt^2 / 2; capped, the position follows the velocity the drone actually had.
    Altitude is fixed at cfg.altitude, attitude level, yaw along v' (kept when v' is ~0).
    Specific thrust is ||(a_eff_x, a_eff_y, g)|| with a_eff = (v' - v)/dt, the acceleration actually
    applied (equal to the command unless the cap bit).
    """

    def __init__(self, cfg: EnvConfig, worlds: Worlds):
        self.cfg, self.worlds = cfg, worlds
        self.vel = np.zeros((worlds.b, worlds.n, 2))
        self.yaw = np.zeros((worlds.b, worlds.n))

    def reset(self, w: int, drone_xy: np.ndarray, heading: np.ndarray) -> None:
        self.vel[w] = 0.0
        self.yaw[w] = heading
        self._write(w, np.asarray(drone_xy, dtype=float))

    def get_state(self) -> dict[str, np.ndarray]:
        """What the next step reads beside MuJoCo's state: copies of every world's velocities and headings."""
        return {"vel": self.vel.copy(), "yaw": self.yaw.copy()}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        self.vel, self.yaw = np.array(state["vel"], dtype=float), np.array(state["yaw"], dtype=float)

    def _write(self, w: int, xy: np.ndarray) -> None:
        n = len(xy)
        pos = np.column_stack([xy, np.full(n, self.cfg.altitude)])
        vel = np.column_stack([self.vel[w], np.zeros(n)])
        phys = self.worlds.physics[w]
        phys.set_drone_state(np.arange(n), pos, self.yaw[w], vel)
        mujoco.mj_forward(phys.model, phys.data)  # kinematics + collision: contacts

    def step(self, accel: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dt, vmax = self.cfg.dt, self.cfg.v_max
        active = np.asarray(active, dtype=bool)
        xy = self.worlds.state()[0][..., :2]
        v0 = np.where(active[..., None], self.vel, 0.0)
        v1 = v0 + np.where(active[..., None], accel, 0.0) * dt
        speed = np.linalg.norm(v1, axis=-1)
        v1 *= np.minimum(1.0, vmax / np.maximum(speed, 1e-12))[..., None]
        xy = xy + 0.5 * (v0 + v1) * dt
        moving = np.linalg.norm(v1, axis=-1) > 1e-6
        self.yaw = np.where(moving, np.arctan2(v1[..., 1], v1[..., 0]), self.yaw)
        self.vel = v1
        for w in range(self.worlds.b):
            self._write(w, xy[w])
        a_eff = (v1 - v0) / dt
        thrust = np.sqrt((a_eff ** 2).sum(axis=-1) + GRAVITY ** 2)
        return np.where(active, thrust, 0.0), self.worlds.contacts()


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
    Both loops are compiled scalar code over every drone of every world (swarm_mj.sim.control_kernels), so
    one world of a batch computes exactly what a batch of one does; this class holds their constants and state.
    """

    K_VEL = 2.0  # 1/s: velocity-reference feedback
    MAX_SLIP = 0.5  # m/s: the reference never runs further than this ahead of the drone (anti-windup)
    K_SPEED = 4.0  # 1/s: how hard the guard holds the speed cap
    W_ALT, Z_ALT = 4.0, 1.0  # altitude loop: natural frequency (rad/s), damping ratio
    W_ATT, Z_ATT = 18.0, 0.9  # roll/pitch loop (omega h = 0.23 at the 80 Hz controller rate)
    W_YAW, Z_YAW = 6.0, 1.0  # yaw loop
    MAX_TILT = np.radians(35.0)

    def __init__(self, cfg: EnvConfig, worlds: Worlds):
        self.cfg = cfg
        phys = worlds.index
        shape = (worlds.b, worlds.n)
        self.mass = phys.mass
        j = phys.inertia
        # (6, N): k_roll, k_pitch, d_roll, d_pitch, k_yaw, d_yaw, the attitude PD's gains
        # as attitude_controls reads them.
        self.gains = np.stack([j[:, 0] * self.W_ATT ** 2, j[:, 1] * self.W_ATT ** 2,
                               j[:, 0] * 2.0 * self.Z_ATT * self.W_ATT, j[:, 1] * 2.0 * self.Z_ATT * self.W_ATT,
                               j[:, 2] * self.W_YAW ** 2, j[:, 2] * 2.0 * self.Z_YAW * self.W_YAW])
        # Mixer: rotor i at (x_i, y_i) gives thrust f_i, roll torque y_i f_i, pitch torque -x_i f_i.
        # The minimum-norm inverse of that 3x4 map splits (T, tau_x, tau_y) over the rotors.
        x, y = phys.rotor_xy[:, 0], phys.rotor_xy[:, 1]
        self.mixer_t = np.linalg.pinv(np.stack([np.ones(4), y, -x])).T  # (3,4)
        self.tan_tilt = np.tan(self.MAX_TILT)
        self.rotor_lo, self.rotor_hi = phys.rotor_range[:, 0], phys.rotor_range[:, 1]
        self.yaw_lo, self.yaw_hi = (float(v) for v in phys.yaw_range)
        self.v_ref = np.zeros((*shape, 2))
        # The outer loop's output, what the inner loop reads every substep: (4, B, N) rows a_x, a_y (world
        # horizontal m/s^2), up (vertical specific force) and the yaw reference.
        self.terms = np.zeros((4, *shape))
        self._ax, self._ay, self.up, self.yaw_ref = self.terms  # views of its rows
        self.up[:] = GRAVITY
        # The altitude PD as outer_loop takes it: gravity, w^2, 2 zeta w, and the floor of `up`.
        self._alt_terms = (GRAVITY, self.W_ALT ** 2, 2 * self.Z_ALT * self.W_ALT, 0.2 * GRAVITY)

    def reset(self, w: int, heading: np.ndarray) -> None:
        self.yaw_ref[w] = heading
        self.v_ref[w] = 0.0
        self._ax[w] = self._ay[w] = 0.0
        self.up[w] = GRAVITY

    def outer(self, accel: np.ndarray, active: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Once per control step (20 Hz is plenty for these slow loops): velocity reference, speed guard,
        altitude PD and yaw reference, into self.terms. The inner loop runs every substep. Compiled
        (swarm_mj.sim.control_kernels.outer_loop)."""
        cfg = self.cfg
        outer_loop(qpos, qvel, np.asarray(accel, dtype=float), np.asarray(active, dtype=bool), cfg.dt, cfg.v_max,
                   self.MAX_SLIP, self.K_VEL, self.K_SPEED, cfg.altitude, self._alt_terms, TRAVEL_SPEED, self.v_ref,
                   self.terms)

    def inner(self, qpos: np.ndarray, qvel: np.ndarray, on: np.ndarray, ctrl: np.ndarray, thrust_sum: np.ndarray) -> None:
        """Every substep: writes ctrl (B,N,5), each drone's four rotor thrusts in N and yaw torque in N m,
        clipped to the actuator ranges and zero where `on` is 0, realising the outer loop's acceleration
        at the current attitude; adds the rotors' sum to thrust_sum (B,N). Compiled
        (swarm_mj.sim.control_kernels.attitude_controls)."""
        attitude_controls(qpos, qvel, self._ax, self._ay, self.up, self.yaw_ref, on, self.tan_tilt, self.mass,
                          self.gains, self.mixer_t, self.rotor_lo, self.rotor_hi, self.yaw_lo, self.yaw_hi, ctrl,
                          thrust_sum)


class Quadrotor:
    """Free-body quadrotors flown by QuadrotorController; physics runs `substeps` MuJoCo steps per
    control step and the controller is re-evaluated every `ctrl_every` of them (zero-order hold)."""

    def __init__(self, cfg: EnvConfig, worlds: Worlds, ctrl_every: int = 1):
        self.cfg, self.worlds = cfg, worlds
        self.ctrl = QuadrotorController(cfg, worlds)
        self.substeps = max(1, int(round(cfg.dt / worlds.model.opt.timestep)))
        self.ctrl_every = ctrl_every
        self.hold_qpos = np.zeros((worlds.b, worlds.n, 7))
        self.was_active = np.ones((worlds.b, worlds.n), dtype=bool)
        self.hover_force = worlds.index.mass * GRAVITY  # gravity compensation of a held drone
        self._pins: list[tuple] | None = None  # _freeze's last answer, kept while `active` stays the same

    def reset(self, w: int, drone_xy: np.ndarray, heading: np.ndarray) -> None:
        phys = self.worlds.physics[w]
        pos = np.column_stack([drone_xy, np.full(phys.n, self.cfg.altitude)])
        phys.set_drone_state(np.arange(phys.n), pos, heading)
        phys.data.xfrc_applied[:] = 0.0
        phys.data.ctrl[phys.rotor_ctrl] = (self.hover_force / 4.0)[:, None]
        phys.data.ctrl[phys.yaw_ctrl] = 0.0
        self.ctrl.reset(w, heading)
        self.was_active[w] = True
        self._pins = None  # world w holds nobody any more
        mujoco.mj_forward(phys.model, phys.data)

    def get_state(self) -> dict[str, np.ndarray]:
        """What the next step reads beside MuJoCo's state (copies): the controller's velocity reference and
        outer-loop terms, and where each crashed drone is held."""
        return {"v_ref": self.ctrl.v_ref.copy(), "terms": self.ctrl.terms.copy(), "hold_qpos": self.hold_qpos.copy(),
                "was_active": self.was_active.copy()}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        self.ctrl.v_ref[:] = state["v_ref"]
        self.ctrl.terms[:] = state["terms"]  # in place: the inner loop reads views of its rows
        self.hold_qpos[:] = state["hold_qpos"]
        self.was_active[:] = state["was_active"]
        self._pins = None  # rebuilt from hold_qpos on the next step

    def _freeze(self, active: np.ndarray) -> list[tuple]:
        """Crashed drones: snapshot where they stopped (once, at the crash), and make them weightless.
        Returns what `_pin` writes back every substep: (qpos, qvel, their addresses, the pose)
        of each world with a held drone; nothing at all while every drone flies."""
        if self._pins is not None and np.array_equal(active, self.was_active):
            return self._pins  # nobody crashed or restarted since the last step
        newly = self.was_active & ~active
        if newly.any():
            qpos = self.worlds.state()[0]
            for w, i in zip(*np.nonzero(newly)):
                phys = self.worlds.physics[w]
                self.hold_qpos[w, i] = qpos[w, i]
                phys.data.xfrc_applied[phys.drone_core[i], 2] = self.hover_force[i]
        self.was_active = active.copy()
        frozen = ~active
        self._pins = []
        for w in np.flatnonzero(frozen.any(axis=1)):
            phys, held = self.worlds.physics[w], frozen[w]
            self._pins.append((self.worlds.qpos_views[w], self.worlds.qvel_views[w], phys.qpos_adr[held],
                               phys.qvel_adr[held], self.hold_qpos[w, held]))
        return self._pins

    @staticmethod
    def _pin(pins: list[tuple]) -> None:
        for qpos, qvel, qpos_adr, qvel_adr, pose in pins:
            qpos[qpos_adr] = pose
            qvel[qvel_adr] = 0.0

    def step(self, accel: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        worlds = self.worlds
        active = np.asarray(active, dtype=bool)
        thrust_sum = np.zeros(active.shape)
        touching = []  # every substep's contacts, classified once at the end
        ticks = 0
        pins = self._freeze(active)
        self._pin(pins)
        state = worlds.state()
        self.ctrl.outer(accel, active, *state)
        on = active.astype(float)  # a held drone's rotors are off
        ctrl = np.empty((*active.shape, 5))  # per drone: four rotor thrusts, then the yaw torque
        for k in range(0, self.substeps, self.ctrl_every):
            if k:  # held drones are pinned after every step: the state the next substep reads
                state = worlds.state()
            self.ctrl.inner(*state, on, ctrl, thrust_sum)  # parallel rotor axes: ||sum of vectors|| = sum
            worlds.set_controls(ctrl)
            worlds.step(self.ctrl_every)
            self._pin(pins)
            touching += worlds.touching()
            ticks += 1
        worlds.pose()
        return thrust_sum / (ticks * self.ctrl.mass), worlds.classify(touching)
