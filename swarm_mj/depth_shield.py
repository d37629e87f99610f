"""A braking shield from each drone's own depth cameras: a drone that could no longer stop short of what its
depth images show ahead of it brakes, whatever its policy asks for, as a collision-avoidance layer (PX4's
collision prevention, from a distance sensor) brakes a drone before an obstacle.

Per drone, the depth strip's horizon band (the rows that meet the floor, if at all, beyond depth_max) gives for
each column how near the nearest surface is along that column's bearing: another drone's hull, an obstacle, the
target. Flying at w m/s toward a surface along a column's ray, the drone needs w^2 / (2 a_max) to stop, plus w
times the latency (the images are up to render_every - 1 steps old, and an action acts for a whole step), plus
`margin` metres to spare before its hull touches. Where a column leaves less room than that, the drone gets full
braking along the ray of the worst column; the part of its action across that ray is kept. Nothing is learned.

An obstacle may be given a wider berth than the rest (`obstacle_margin`): a column whose nearest surface still
stands, at the same range, TALL metres above the cameras is a pillar (the obstacles rise 2 m above the flight
altitude; a neighbour's hull 0.25 m, the target's marker 0.2 m), so a berth kept from the obstacles need not
keep the drones off the target or each other.

The images are in the drone's body frame, the action in world axes: the shield tracks the heading as the flight
controller turns it (HeadingTracker): toward the direction of travel once faster than TRAVEL_SPEED, through the
yaw loop; at reset each drone faces the target. So it reads only the drone's own depth images and proprio entries
(velocity, the target's offset at reset): what a camera-only actor already reads. An onboard version would read
the heading from the flight controller instead.

Why: nearly every miss of the camera-only `pixels` students on the static target is a drone-drone collision
(BENCHMARKS.md, "A braking shield from the depth cameras"). Off unless asked for: `evaluate.py POLICY
--depth-shield M`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_mj.config import EnvConfig
from swarm_mj.geofence import check_margin
from swarm_mj.sim.dynamics import TRAVEL_SPEED, QuadrotorController

CAMERA_AHEAD = 0.26  # m from the drone centre to each camera, along its axis (docs/task.md, "Camera")
GUARD = "depth shield"  # its name in a refused margin's message
OBSTACLE_GUARD = "depth shield obstacle"  # its name in a refused obstacle margin's message
ARENA_TIMESTEP = 0.0125  # s: assets/arena.xml's physics step; make_controller passes the env model's own
TALL = 0.75  # m above the cameras: what a column shows that high at the range of its nearest surface is a pillar
SAME_SURFACE = 0.3  # m: two depths of one column this close are one upright surface (bytes are 0.04 m apart)


@dataclass(frozen=True, eq=False)
class DepthShield:
    bearing: np.ndarray  # (W,) radians from the heading of each strip column's centre ray, left column first
    cos: np.ndarray  # (W,) cosine of each column's angle from its own camera's axis
    rows: slice  # the horizon band of the depth image
    depth_max: float
    a_max: float
    v_max: float
    hull: float  # m: the drone's collision radius; a surface nearer its centre than this is a crash
    latency: float  # s: the oldest image's age plus the step an action acts for
    margin: float  # m left between the stopping point and contact
    dt: float  # s: a control step
    substep: float  # s: a physics step, at which the flight controller's inner loop (yaw included) runs
    dynamics: str  # how the heading turns: "quadrotor" (the yaw loop) or "point_mass" (at once)
    rise: np.ndarray  # (H,) tangent of each depth image row's elevation above the camera's axis, top row first
    obstacle_margin: float  # m left before an obstacle (a column that shows a pillar); `margin` unless widened

    @classmethod
    def for_env(cls, cfg: EnvConfig, margin: float, substep: float = ARENA_TIMESTEP,
                obstacle_margin: float | None = None) -> DepthShield:
        height = cfg.depth_hw[0]
        axis, local = column_angles(cfg)
        bearing = axis + local
        rise = (1.0 - (np.arange(height) + 0.5) / (height / 2)) * math.tan(math.radians(cfg.camera_fovy_deg) / 2)
        margin = check_margin(margin, GUARD)
        obstacle_margin = margin if obstacle_margin is None else check_margin(obstacle_margin, OBSTACLE_GUARD)
        return cls(bearing, np.cos(local), horizon_rows(cfg, height), cfg.depth_max, cfg.a_max,
                   cfg.v_max, cfg.drone_radius, cfg.render_every * cfg.dt, margin, cfg.dt, substep,
                   cfg.dynamics, rise, obstacle_margin)

    @property
    def wider_berth(self) -> bool:
        """Whether the obstacles get a margin of their own (then the pillars are looked for)."""
        return self.obstacle_margin != self.margin


def column_angles(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per column of the depth strip (left first), its camera's axis from the heading and its centre ray's angle
    from that axis, both (W,) radians, +yaw to the left."""
    k, per_camera = cfg.num_cameras, cfg.depth_hw[1]  # the strip holds k cameras' images side by side
    tangent = math.tan(cfg.camera_half_width)
    local = -np.arctan(((np.arange(per_camera) + 0.5) / (per_camera / 2) - 1.0) * tangent)
    axes = np.radians([360.0 * ((k - 1) / 2 - c) / k for c in range(k)])  # strip order: +120, 0, -120 for 3
    return np.repeat(axes, per_camera), np.tile(local, k)


def horizon_rows(cfg: EnvConfig, height: int) -> slice:
    """The depth image rows whose rays, from a level drone at cfg.altitude, meet the floor beyond depth_max."""
    tangent = math.tan(math.radians(cfg.camera_fovy_deg) / 2)
    below = np.abs((np.arange(height) + 0.5) / (height / 2) - 1.0) * tangent  # tan of each row's angle off level
    band = np.nonzero(below * cfg.depth_max <= cfg.altitude)[0]
    if not len(band):
        raise ValueError(f"depth images of {height} rows have no row level enough to see past the floor")
    return slice(int(band[0]), int(band[-1]) + 1)


def why_not(cfg: EnvConfig) -> str | None:
    """Why the shield cannot fly a policy trained in `cfg`, or None: it needs the depth cameras, drawing the other
    drones as their collision hulls (`visible_hulls`); drawn as the 5 cm airframe, a neighbour is mostly missed in
    the horizon band, and the shield brakes for its arms now and then instead (a point-mass camera policy without
    hulls rounded up 72% of 50 development episodes behind it, 88% bare)."""
    if cfg.observation != "pixels":
        return f"it reads {cfg.observation!r}, not the depth cameras"
    if not cfg.visible_hulls:
        return "its cameras draw the drones as airframes, not as their hulls (visible_hulls)"
    return None


def shielded(shield: DepthShield, action, velocity, heading, depth, xp=np):
    """`action` (N, 2) with braking for each drone that, at `velocity` (N, 2) m/s and `heading` (N,) radians,
    could not stop short of what its `depth` (N, H, W) uint8 strip shows; numpy arrays with xp=np (float64),
    tensors with xp=torch (in the action's dtype: the exported graph)."""
    braking, u = brake_rays(shield, velocity, heading, depth, xp, action.dtype if xp is not np else None)
    return braked(action, braking, u, xp)


def braked(action, braking, u, xp=np):
    """`action` (N, 2) with full braking along `u` (N, 2) for the `braking` (N,) drones, the part across u kept."""
    across = action - (action * u).sum(-1)[:, None] * u
    return xp.where(braking[:, None], xp.clip(across - u, -1.0, 1.0), action)


def brake_rays(shield: DepthShield, velocity, heading, depth, xp=np, dtype=None):
    """(braking (N,) bool, u (N, 2)): which drones must brake, and the world direction of the ray each would brake
    along (its most violated column's; any column's for a drone that need not)."""
    cos, bearing = (shield.cos, shield.bearing) if xp is np else (
        xp.as_tensor(shield.cos, dtype=dtype), xp.as_tensor(shield.bearing, dtype=dtype))
    seen, along_axis = nearest_surface(shield, depth, xp)
    distance = along_axis / cos + CAMERA_AHEAD * cos  # from the drone centre, along the ray
    angle = heading[:, None] + bearing[None]
    ray = xp.stack([xp.cos(angle), xp.sin(angle)], -1)  # (N, W, 2) world directions
    closing = (ray * velocity[:, None, :]).sum(-1)
    margin = shield.margin
    if shield.wider_berth:
        margin = xp.where(pillars(shield, depth, along_axis, xp), shield.obstacle_margin, shield.margin)
    needed = closing * closing / (2.0 * shield.a_max) + closing * shield.latency + margin
    shortfall = xp.where(seen & (closing > 0), needed - (distance - shield.hull), -math.inf)
    worst = shortfall.argmax(1)
    drones = xp.arange(velocity.shape[0])
    return shortfall[drones, worst] > 0, ray[drones, worst]


def nearest_surface(shield: DepthShield, depth, xp=np):
    """(seen, along_axis), both (N, W): per strip column whether the horizon band shows a surface, and the nearest
    one's depth in metres along its camera's axis."""
    band = xp.amin(depth[:, shield.rows], 1)  # nearest surface per column, as depth bytes
    seen = (band > 0) & (band < 255)  # 255: nothing within depth_max; 0: a drone whose cameras are off
    return seen, band * (shield.depth_max / 255.0)


def pillars(shield: DepthShield, depth, along_axis, xp=np):
    """(N, W) bool: the columns whose nearest surface in the horizon band, `along_axis` metres out, is upright and
    rises TALL metres above the cameras (the same depth, within SAME_SURFACE, at a row that high at that range)."""
    rise = shield.rise if xp is np else xp.as_tensor(shield.rise, dtype=along_axis.dtype)
    metres = depth * (shield.depth_max / 255.0)  # (N, H, W) along each camera's axis
    same = xp.abs(metres - along_axis[:, None, :]) < SAME_SURFACE
    high = metres * rise[None, :, None] >= TALL
    return xp.any(same & high & (depth < 255), 1)


class HeadingTracker:
    """Each drone's heading as its dynamics turn it (swarm_mj.sim.dynamics), from the drone's own proprio entries.
    The quadrotor's yaw reference is the direction of travel once faster than TRAVEL_SPEED, else the last one, and
    the yaw follows it through the controller's loop, a critically damped PD at W_YAW, integrated here over the
    same substeps: without the loop the estimate would jump at once to a new direction of travel the drone takes
    half a second to turn to, and map every column to the wrong bearing in between. The point mass faces its
    velocity at once whenever it moves."""

    def __init__(self, v_max: float, dt: float, substep: float, dynamics: str = "quadrotor") -> None:
        self.v_max, self.substep, self.substeps = v_max, substep, max(1, round(dt / substep))
        self.turns_at_once = dynamics == "point_mass"
        self.heading = self.rate = self.reference = None

    def reset(self) -> None:
        self.heading = self.rate = self.reference = None

    def update(self, proprio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(velocity (N, 2) m/s, heading (N,) radians) at this observation."""
        velocity = proprio[:, 0:2].astype(np.float64) * self.v_max
        speed = np.hypot(velocity[:, 0], velocity[:, 1])
        if self.heading is None:  # at reset every drone faces the target, still: its offset is entries 4-5
            self.heading = np.arctan2(proprio[:, 5], proprio[:, 4]).astype(np.float64)
            self.rate, self.reference = np.zeros_like(self.heading), self.heading.copy()
        elif self.turns_at_once:
            self.heading = np.where(speed > 0, np.arctan2(velocity[:, 1], velocity[:, 0]), self.heading)
            return velocity, self.heading
        else:  # the step just flown turned the drone toward the reference set from the observation before
            for _ in range(self.substeps):
                error = np.angle(np.exp(1j * (self.reference - self.heading)))
                self.rate = self.rate + self.yaw_accel(error) * self.substep
                self.heading = self.heading + self.rate * self.substep
        self.reference = np.where(speed > TRAVEL_SPEED, np.arctan2(velocity[:, 1], velocity[:, 0]), self.reference)
        return velocity, self.heading

    def yaw_accel(self, error: np.ndarray) -> np.ndarray:
        """rad/s²: the yaw loop's response to the heading `error` at the present rate, as a linear PD. MuJoCo caps
        it at the yaw actuator's torque limit, which this leaves out: a drone hovering with its reference flipping
        is then tracked up to 37 degrees off (bench/heading_tracker.py)."""
        w, z = QuadrotorController.W_YAW, QuadrotorController.Z_YAW
        return w * w * error - 2.0 * z * w * self.rate


class DepthShielded:
    """A controller (act(obs, eval_mode) -> (N, 2)) with the depth shield between it and the env."""

    def __init__(self, controller, shield: DepthShield) -> None:
        self.controller, self.shield = controller, shield
        self.tracker = HeadingTracker(shield.v_max, shield.dt, shield.substep, shield.dynamics)

    def reset(self) -> None:
        self.tracker.reset()
        if hasattr(self.controller, "reset"):
            self.controller.reset()

    def act(self, obs: dict, eval_mode: bool = True) -> np.ndarray:
        action = np.asarray(self.controller.act(obs, eval_mode=eval_mode), dtype=np.float32)
        velocity, heading = self.pose(obs)
        return shielded(self.shield, action, velocity, heading, np.asarray(obs["depth"])).astype(np.float32)

    def pose(self, obs: dict) -> tuple[np.ndarray, np.ndarray]:
        """Each drone's velocity (N, 2) m/s and heading (N,) radians, from its proprio entries (HeadingTracker)."""
        return self.tracker.update(np.asarray(obs["proprio"]))
