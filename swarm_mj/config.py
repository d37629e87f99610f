"""Environment configuration: one frozen, validated dataclass with the paper's defaults.

The task's geometry, motion, timing and observation switches (docs/task.md) are fields here; the
reward bands are constants of swarm_mj/task/reward.py, the airframe's mass and rotors are in
assets/quadrotor.xml. Invalid values raise ValueError naming the field,
the value and what is allowed, so a typo in a config or a CLI flag fails at construction, not mid-run.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal, get_args

# Each allowed-value list is declared once, as the type the CLI shows; the tuples are read from it.
Scenario = Literal["static", "dynamic", "evasive"]
Observation = Literal["state", "pixels"]
Dynamics = Literal["quadrotor", "point_mass"]
Trajectory = Literal["random", "line", "circle", "figure8"]
CameraFloor = Literal["checker", "plain"]
RouteMap = Literal["field", "depth"]
SCENARIOS: tuple[str, ...] = get_args(Scenario)
OBSERVATIONS: tuple[str, ...] = get_args(Observation)
DYNAMICS: tuple[str, ...] = get_args(Dynamics)
TRAJECTORIES: tuple[str, ...] = get_args(Trajectory)
CAMERA_FLOORS: tuple[str, ...] = get_args(CameraFloor)
ROUTE_MAPS: tuple[str, ...] = get_args(RouteMap)
LAYOUTS = ("up", "down", "left", "right")
RENDER_MODES = (None, "rgb_array")


def _choice(name: str, value, allowed) -> None:
    if value not in allowed:
        raise ValueError(f"{name}={value!r} is not allowed; choose one of {list(allowed)}")


def check_positive(name: str, value, integer: bool = False) -> None:
    """One ValueError naming the field unless value is a positive finite number (or integer); bools are refused."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0
    if integer:
        ok = ok and isinstance(value, int)
    if not ok:
        kind = "a positive integer" if integer else "a positive finite number"
        raise ValueError(f"{name}={value!r} is not allowed; it must be {kind}")


def check_non_negative_int(name: str, value) -> None:
    """One ValueError naming the field unless value is an integer >= 0 (bools are refused)."""
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise ValueError(f"{name}={value!r} is not allowed; it must be a non-negative integer")


def fresh_frame_every(action_repeat: int, render_every: int) -> int:
    """The cameras' render interval for a policy deciding every `action_repeat` steps: the largest that divides
    both, so that every decision reads a frame rendered at it and the cameras never render less often than asked."""
    return math.gcd(action_repeat, render_every)


def _counts(name: str, value, what: str, low: int, high: int, high_name: str) -> tuple[int, ...]:
    """A mix of counts (EnvConfig.swarm_size_mix, obstacle_count_mix) as a tuple, each in [low, high]."""
    if isinstance(value, (str, int)) or not all(isinstance(v, int) and not isinstance(v, bool) and low <= v <= high
                                                for v in value):
        raise ValueError(f"{name}={value!r} is not allowed; it must be a list of {what}, integers in "
                         f"[{low}, {high_name}={high}]")
    return tuple(value)


def _image_size(name: str, value) -> tuple[int, int]:
    try:
        h, w = value
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not allowed; it must be (height, width)") from None
    for v in (h, w):
        if not isinstance(v, int) or isinstance(v, bool) or not 8 <= v <= 4096:
            raise ValueError(f"{name}={value!r} is not allowed; height and width must be integers in [8, 4096]")
    return (h, w)


@dataclass(frozen=True)
class EnvConfig:
    """What the simulator and the task are. Units: metres, seconds, radians unless named otherwise."""

    scenario: Scenario = "static"
    """static (the paper), dynamic (known trajectory, velocity observed; the paper), evasive (flees; not in the paper)"""
    scenario_mix: tuple[Scenario, ...] = ()
    """not in the paper, for training one policy on several targets: each episode draws its scenario
    uniformly from these (e.g. static dynamic evasive); empty: every episode is `scenario`"""
    observation: Observation = "state"
    """state: 18 entries per drone (24 with neighbour_velocities); pixels: gray + depth cameras + proprio
    for a CNN actor, with the state kept for the critic (asymmetric actor-critic)"""
    dynamics: Dynamics = "quadrotor"
    """quadrotor: a free-body airframe flown by a cascaded controller; point_mass: the paper's eq. (1)"""
    num_drones: int = 5
    swarm_size_mix: tuple[int, ...] = ()
    """not in the paper, for training one policy on several swarm sizes: each episode draws how many of
    the num_drones fly, uniformly from these (e.g. 3 5 8 with num_drones 8); the others are absent for the
    episode: parked far outside the field, held still, in no observation, reward, crash or round-up.
    Empty: all num_drones fly"""
    num_obstacles: int = 4
    obstacle_count_mix: tuple[int, ...] = ()
    """not in the paper, for training one policy on several fields: each episode draws how many of the
    num_obstacles stand, uniformly from these (e.g. 0 2 4 6 8 with num_obstacles 8); the others are
    parked far outside the field, where they read as missing. Empty: all num_obstacles stand"""
    camera_size: tuple[int, int] = (64, 64)
    gray_size: tuple[int, int] | None = None  # None: camera_size
    depth_size: tuple[int, int] | None = None  # None: camera_size
    depth_max: float = 10.0
    max_steps: int = 600
    render_mode: str | None = None
    trajectory: Trajectory = "random"  # dynamic scenario: random picks line, circle or figure8 per episode

    # Geometry (docs/task.md).
    region_low: float = -20.0
    region_high: float = 10.0
    altitude: float = 2.0
    drone_radius: float = 0.25
    obstacle_radius: float = 1.0
    obstacle_height: float = 4.0
    # Motion.
    dt: float = 0.05
    v_max: float = 2.0
    a_max: float = 2.0
    target_speed: float = 0.6  # dynamic: speed along the known trajectory (slower than the drones)
    evasive_speed: float = 1.2  # evasive: flee speed, still below v_max
    # Task.
    approach_range: tuple[float, float] = (16.0, 21.0)  # m, swarm centre to target in random layouts
    d_goal: float = 2.0
    hold_steps: int = 10
    camera_fovy_deg: float = 90.0
    # Cameras per drone (not in the paper, which has one looking ahead): an odd number K in [1, 7], yawed
    # 360/K apart about the heading, their images side by side (K = 3 with 120 degrees: all around).
    num_cameras: int = 1
    # Not in the paper: append the 3 nearest neighbours' relative velocities to `state` (18 -> 24).
    neighbour_velocities: bool = False
    # m per input unit of the neighbours' relative positions in `state` (the other offsets: 5 m). The
    # paper does not say; 5 m keeps every offset on one scale, smaller ones resolve the 0.5-2.2 m bands.
    neighbour_scale: float = 5.0
    # Not in the paper: pixel mode's `proprio` also carries the neighbour entries of `state` (shared GPS);
    # state-only envs have no `proprio`, so there it changes nothing.
    proprio_neighbours: bool = False
    # Not in the paper: `state` lists only the neighbours the drone's depth camera could see (inside its
    # horizontal field of view about the heading, nearer than depth_max); the rest read as missing. A
    # state teacher trained so knows no more of its neighbours than a camera-only student can.
    visible_neighbours: bool = False
    # Not in the paper: pixel mode renders the cameras only on episode steps that are multiples of this
    # (and on the last step); in between `gray` and `depth` repeat the last frame. A learner that holds
    # each action for k steps reads only those frames, so k = its action repeat saves (k-1)/k of the
    # rendering, most of a pixel env step. 1: every step (the Gymnasium contract of a current frame).
    render_every: int = 1
    # Not in the paper: the drones' cameras draw every other drone as its collider, the 0.25 m sphere,
    # as a propeller cage would look. The airframe alone is 5 cm tall: level with the camera it falls
    # between the pixel rows of a 40 x 40 image at 120 degrees, and a neighbour 1 m ahead covers no pixel.
    # With it, 12 depth pixels at 2 m and 4 at 4 m. Off: the airframe only (what older policies saw).
    visible_hulls: bool = False
    # Not in the paper: how the drones' cameras draw the floor. checker: the arena's checker texture (what
    # policies before the plain floor saw); plain: one flat colour, the checker's mean, which makes their
    # render loop about 1.1x cheaper. Depth is the same either way; the overview and videos keep the checker.
    camera_floor: CameraFloor = "checker"
    # Not in the paper: a mission order gives each drone its slot on the ring at reset, as a ground station
    # knowing the GPS fixes and the field's map would: a ring at the ring bound's 1.9 m whose latest arrival
    # along paths keeping mission_clearance from the obstacles is soonest (task/mission.py), fixed in angle and moving
    # with the target. `state` (and `proprio`) end with the offset to it (2 more entries), so that a student
    # of a teacher that keeps its ring knows which slot is its own.
    mission_slots: bool = False
    # Not in the paper: the mission order is a route too (needs mission_slots): `state` (and `proprio`) end with
    # 2 more entries, the offset to the next corner of the drone's shortest path to its slot round the field's map,
    # keeping mission_clearance from the obstacles and planned afresh from where it is (task/mission.py).
    mission_route: bool = False
    # m from the obstacle surfaces that the mission order's slots and routes are planned to keep: the planner
    # teacher's 2.4 m. A route policy flies wider of the obstacles on a wider one, and takes longer (BENCHMARKS.md,
    # "The mission route's planned clearance").
    mission_clearance: float = 2.4
    # What the route is planned round: the field's map (the ground station's), or the obstacles the swarm's own
    # depth cameras have shown so far this episode (swarm_mj/depth_map.py; needs the pixel observation). The slots
    # stay the order's either way.
    route_map: RouteMap = "field"

    def __post_init__(self) -> None:
        _choice("scenario", self.scenario, SCENARIOS)
        mix = self.scenario_mix
        if isinstance(mix, str) or not all(sc in SCENARIOS for sc in mix):
            raise ValueError(f"scenario_mix={mix!r} is not allowed; it must be a list of scenarios from {list(SCENARIOS)}")
        object.__setattr__(self, "scenario_mix", tuple(mix))
        _choice("observation", self.observation, OBSERVATIONS)
        _choice("dynamics", self.dynamics, DYNAMICS)
        _choice("trajectory", self.trajectory, TRAJECTORIES)
        _choice("render_mode", self.render_mode, RENDER_MODES)
        _choice("camera_floor", self.camera_floor, CAMERA_FLOORS)
        _choice("route_map", self.route_map, ROUTE_MAPS)
        for name in ("num_drones", "max_steps", "hold_steps", "render_every"):
            check_positive(name, getattr(self, name), integer=True)
        check_positive("mission_clearance", self.mission_clearance)
        object.__setattr__(self, "swarm_size_mix", _counts("swarm_size_mix", self.swarm_size_mix, "swarm sizes", 1,
                                                            self.num_drones, "num_drones"))
        for name in ("neighbour_velocities", "proprio_neighbours", "visible_neighbours", "visible_hulls", "mission_slots",
                     "mission_route"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed; it must be true or false")
        if self.mission_route and not self.mission_slots:
            raise ValueError("mission_route=True is not allowed without mission_slots=True: the route leads to the "
                             "mission order's slot")
        if self.mission_route and self.route_map == "depth" and self.observation != "pixels":
            raise ValueError(f"route_map='depth' is not allowed with observation={self.observation!r}: the map is "
                             "built from the depth cameras (choose observation='pixels')")
        if not isinstance(self.num_cameras, int) or isinstance(self.num_cameras, bool) or self.num_cameras not in (1, 3, 5, 7):
            raise ValueError(f"num_cameras={self.num_cameras!r} is not allowed; choose one of [1, 3, 5, 7] "
                             "(odd, so the ring is symmetric about the heading)")
        if self.num_drones > 16:
            raise ValueError(f"num_drones={self.num_drones!r} is not allowed; it must be in [1, 16]")
        if not isinstance(self.num_obstacles, int) or isinstance(self.num_obstacles, bool) or not 0 <= self.num_obstacles <= 16:
            raise ValueError(f"num_obstacles={self.num_obstacles!r} is not allowed; it must be an integer in [0, 16]")
        object.__setattr__(self, "obstacle_count_mix", _counts("obstacle_count_mix", self.obstacle_count_mix,
                                                                "obstacle counts", 0, self.num_obstacles, "num_obstacles"))
        for name in ("depth_max", "altitude", "drone_radius", "obstacle_radius", "obstacle_height", "dt",
                     "v_max", "a_max", "target_speed", "evasive_speed", "d_goal", "camera_fovy_deg", "neighbour_scale"):
            check_positive(name, getattr(self, name))
        if not self.camera_fovy_deg < 180:  # a pinhole camera sees less than a half-space
            raise ValueError(f"camera_fovy_deg={self.camera_fovy_deg!r} is not allowed; it must be in (0, 180) degrees")
        if not self.region_low < self.region_high:
            raise ValueError(f"region_low={self.region_low!r} must be below region_high={self.region_high!r}")
        if self.obstacle_height <= self.altitude:
            raise ValueError(f"obstacle_height={self.obstacle_height!r} must exceed altitude={self.altitude!r}")
        try:
            near, far = (float(v) for v in self.approach_range)
        except (TypeError, ValueError):
            raise ValueError(f"approach_range={self.approach_range!r} is not allowed; it must be (near, far) in metres") from None
        if not (math.isfinite(near) and math.isfinite(far) and self.d_goal < near <= far <= self.region_high - self.region_low):
            raise ValueError(f"approach_range={self.approach_range!r} is not allowed; it must satisfy d_goal={self.d_goal} "
                             f"< near <= far <= {self.region_high - self.region_low} (the region's width)")
        object.__setattr__(self, "approach_range", (near, far))
        camera = _image_size("camera_size", self.camera_size)
        object.__setattr__(self, "camera_size", camera)
        for name in ("gray_size", "depth_size"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _image_size(name, getattr(self, name)))

    @property
    def gray_hw(self) -> tuple[int, int]:
        return self.camera_size if self.gray_size is None else self.gray_size

    @property
    def depth_hw(self) -> tuple[int, int]:
        return self.camera_size if self.depth_size is None else self.depth_size

    @property
    def region_center(self) -> float:
        return 0.5 * (self.region_low + self.region_high)

    @property
    def region_half(self) -> float:
        return 0.5 * (self.region_high - self.region_low)

    @property
    def camera_half_width(self) -> float:
        """Half of one depth camera's horizontal field of view, radians (fovy is vertical; pixels are square)."""
        h, w = self.depth_hw
        return math.atan(math.tan(math.radians(self.camera_fovy_deg) / 2) * w / h)

    @property
    def camera_yaws_deg(self) -> list[float]:
        """Each camera's yaw off the heading in image-strip order (left to right), e.g. +120, 0, -120 for 3.
        Symmetric about the heading, so a mirrored world sees each drone's strip flipped left-right."""
        centre = (self.num_cameras - 1) // 2
        return [360.0 * (centre - k) / self.num_cameras for k in range(self.num_cameras)]

    @property
    def image_widths(self) -> tuple[int, int]:
        """Widths of the gray and depth observations: each camera's width times num_cameras."""
        return self.gray_hw[1] * self.num_cameras, self.depth_hw[1] * self.num_cameras

    def replace(self, **changes) -> EnvConfig:
        return dataclasses.replace(self, **changes)

    def to_kwargs(self) -> dict:
        """Constructor keywords (JSON-friendly) that rebuild this config."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
