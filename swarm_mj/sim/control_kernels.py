"""The quadrotor controller's two loops, compiled with numba: each one call for every drone of every world.

The inner (attitude) loop runs every physics substep and the outer loop every control step, for B x N
drones. Written as numpy they were ~45 and ~30 ufunc calls, each costing its dispatch rather than its
arithmetic on a swarm's few drones; compiled, each loop is one call. They are scalar code, drone by
drone, in numpy's order of operations, so a world of a batch computes exactly what a batch of one does
whatever B is, and the bits are the numpy code's. The laws are QuadrotorController's
(swarm_mj.sim.dynamics), which holds the constants and the state.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_mj.jit import kernel


@kernel
def attitude_controls(qpos, qvel, ax, ay, up, yaw_ref, on, tan_tilt, mass, gains, mixer_t, rotor_lo, rotor_hi,
                      yaw_lo, yaw_hi, ctrl, thrust_sum):
    """Writes ctrl (B, N, 5): four rotor thrusts (N) and the yaw torque (N m) of every drone, clipped
    to the actuator ranges and zero where `on` is 0 (a held drone), and adds the rotors' sum to
    thrust_sum (B, N).

    qpos (B, N, 7) position and quaternion (w x y z), qvel (B, N, 6) with body rates in 3:6; ax, ay, up,
    yaw_ref (B, N): the outer loop's terms; on (B, N); tan_tilt = tan(MAX_TILT); mass (N,); gains (6, N):
    k_roll, k_pitch, d_roll, d_pitch, k_yaw, d_yaw; mixer_t (3, 4); rotor_lo, rotor_hi (4,)."""
    b, n = ax.shape
    for i in range(b):
        for j in range(n):
            w, x, y, z = qpos[i, j, 3], qpos[i, j, 4], qpos[i, j, 5], qpos[i, j, 6]
            xx, yy = x * x, y * y
            r_zz = 1.0 - 2.0 * (xx + yy)  # = cos(roll) cos(pitch)
            roll = math.atan2(2.0 * (w * x + y * z), r_zz)
            pitch = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
            yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (yy + z * z))
            # Command in the heading frame; tilt-limited so a sustained push never tips the airframe.
            c, s = math.cos(yaw), math.sin(yaw)
            fwd, left = c * ax[i, j] + s * ay[i, j], c * ay[i, j] - s * ax[i, j]
            scale = min(1.0, tan_tilt * up[i, j] / max(math.hypot(fwd, left), 1e-9)) / up[i, j]
            pitch_d = math.atan(fwd * scale)
            roll_err = math.atan(-left * scale * math.cos(pitch_d)) - roll  # exact for R = Rz Ry Rx
            tau_x = gains[0, j] * roll_err - gains[2, j] * qvel[i, j, 3]
            tau_y = gains[1, j] * (pitch_d - pitch) - gains[3, j] * qvel[i, j, 4]
            yaw_err = (yaw_ref[i, j] - yaw + np.pi) % (2.0 * np.pi) - np.pi
            tau_z = gains[4, j] * yaw_err - gains[5, j] * qvel[i, j, 5]
            lift = mass[j] * up[i, j] / r_zz
            total = 0.0
            for k in range(4):
                rotor = lift * mixer_t[0, k] + tau_x * mixer_t[1, k] + tau_y * mixer_t[2, k]
                rotor = min(max(rotor, rotor_lo[k]), rotor_hi[k]) * on[i, j]
                ctrl[i, j, k] = rotor
                total += rotor
            ctrl[i, j, 4] = min(max(tau_z, yaw_lo), yaw_hi) * on[i, j]
            thrust_sum[i, j] += total


@kernel
def _shrink(vx, vy, limit, floor):
    """The factor min(1, limit / max(|v|, floor)) that caps a 2-vector's length at `limit`."""
    return min(1.0, limit / max(math.sqrt(vx * vx + vy * vy), floor))


@kernel
def outer_loop(qpos, qvel, accel, active, dt, v_max, max_slip, k_vel, k_speed, altitude, alt_terms, travel, v_ref,
               out):
    """One control step of the outer loop for every drone: updates v_ref (B, N, 2) and writes
    out (4, B, N) = (a_x, a_y, up, yaw_ref), yaw_ref updated in place.

    accel (B, N, 2) is the command, active (B, N) bool; alt_terms = (gravity, w^2, 2 zeta w, floor) of
    the altitude PD, up = max(gravity + w^2 (altitude - z) - 2 zeta w v_z, floor)."""
    b, n = active.shape
    gravity, w2, damping, floor = alt_terms
    for i in range(b):
        for j in range(n):
            vx, vy = qvel[i, j, 0], qvel[i, j, 1]
            speed = math.sqrt(vx * vx + vy * vy)
            # Reference velocity: the point mass's own update, cap included.
            ex, ey = v_ref[i, j, 0] + accel[i, j, 0] * dt, v_ref[i, j, 1] + accel[i, j, 1] * dt
            f = _shrink(ex, ey, v_max, 1e-12)
            ex, ey = ex * f, ey * f
            sx, sy = v_ref[i, j, 0] - vx, v_ref[i, j, 1] - vy
            f = _shrink(sx, sy, max_slip, 1e-12)
            ax = (ex - v_ref[i, j, 0]) / dt + k_vel * (sx * f)
            ay = (ey - v_ref[i, j, 1]) / dt + k_vel * (sy * f)
            v_ref[i, j, 0], v_ref[i, j, 1] = (ex, ey) if active[i, j] else (0.0, 0.0)
            # Guard: drop the part of a that would push the measured speed past v_max.
            inv = max(speed, 1e-9)
            hx, hy = vx / inv, vy / inv
            excess = max((ax * hx + ay * hy) - k_speed * (v_max - speed), 0.0)
            up = max(gravity + w2 * (altitude - qpos[i, j, 2]) - damping * qvel[i, j, 2], floor)
            out[0, i, j], out[1, i, j] = ax - excess * hx, ay - excess * hy
            out[2, i, j] = up
            if speed > travel:
                out[3, i, j] = math.atan2(vy, vx)
