"""Initial placements of drones, obstacles and target: random, the four fixed test layouts, or given.

Random layouts put the swarm on one side of the region and the target on the other with the obstacles
scattered across the corridor between them (paper sec. 5.1: random start and end points). The fixed
layouts (paper Fig. 7) are one canonical "up" layout rotated about the region centre.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from swarm_mj.config import LAYOUTS, EnvConfig

START_SPACING = 2.5  # m between neighbouring drones at the start: outside every formation band (2.2 m)
# The paper's obstacle reward (eq. 15) penalises any clearance under 2.2 m. Layouts leave room to fly
# clear of that band: a drone can start, pass between two obstacles and sit on the capture ring with
# more than SAFE_CLEARANCE to every obstacle surface (the paper's SAC kept 2.42 m, Table 5).
SAFE_CLEARANCE = 2.2
TARGET_KEEPOUT = 2.5  # m of free space kept between the capture ring (d_goal) and any obstacle surface
DRONE_KEEPOUT = 2.5  # m of free space kept between a starting drone and any obstacle surface
OBSTACLE_GAP = 2 * SAFE_CLEARANCE  # m between neighbouring obstacle surfaces
# Shorter corridors than this cannot hold the obstacles with their keep-outs: obstacles then scatter
# over the whole region instead (only start distributions wider than the default reach here).
MIN_CORRIDOR = 12.0
CORRIDOR_OBSTACLES = 4  # what a 16-21 m corridor holds 6.4 m apart; the rest scatter over the region
_ROTATIONS = {"up": 0.0, "left": 0.5 * np.pi, "down": np.pi, "right": 1.5 * np.pi}
# Canonical "up" layout, offsets from the region centre: swarm below, target above, obstacles between.
_UP_TARGET = np.array([0.0, 8.0])
_UP_OBSTACLES = np.array([[-4.5, -3.5], [2.5, -3.5], [-1.5, 2.5], [5.5, 3.0]])


@dataclass(frozen=True)
class Layout:
    drones: np.ndarray  # (N, 2)
    obstacles: np.ndarray  # (M, 2)
    target: np.ndarray  # (2,)
    approach_angle: float = 0.0  # rad: direction from the swarm to the target, frames known trajectories


def _line_formation(centre: np.ndarray, along: np.ndarray, n: int) -> np.ndarray:
    offsets = (np.arange(n) - (n - 1) / 2.0) * START_SPACING
    return centre[None, :] + offsets[:, None] * along[None, :]


def _rotate(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return points @ np.array([[c, s], [-s, c]])


def fixed_layout(name: str, cfg: EnvConfig) -> Layout:
    if name not in LAYOUTS:
        raise ValueError(f"layout={name!r} is not allowed; choose one of {list(LAYOUTS)}")
    if cfg.num_obstacles > len(_UP_OBSTACLES):
        raise ValueError(f"fixed layouts hold at most {len(_UP_OBSTACLES)} obstacles, num_obstacles={cfg.num_obstacles}")
    centre = np.full(2, cfg.region_center)
    swarm = _line_formation(np.array([0.0, -10.0]), np.array([1.0, 0.0]), cfg.num_drones)
    angle = _ROTATIONS[name]
    layout = Layout(
        drones=centre + _rotate(swarm, angle),
        obstacles=centre + _rotate(_UP_OBSTACLES[: cfg.num_obstacles], angle),
        target=centre + _rotate(_UP_TARGET[None, :], angle)[0],
        approach_angle=0.5 * np.pi + angle,
    )
    validate_layout(layout, cfg)
    return layout


def random_layout(rng: np.random.Generator, cfg: EnvConfig, target_path: np.ndarray | None = None) -> Layout:
    """Swarm and target on opposite sides of the centre, obstacles in the corridor between.

    `target_path` (K, 2): offsets from the target start, x along the approach axis; obstacles keep clear of it.
    """
    centre = np.full(2, cfg.region_center)
    margin = cfg.region_half - 3.0
    for _ in range(200):
        theta = rng.uniform(0.0, 2.0 * np.pi)
        axis = np.array([np.cos(theta), np.sin(theta)])
        approach = rng.uniform(*cfg.approach_range)
        swarm_centre = centre - axis * approach * rng.uniform(0.45, 0.55)
        target = swarm_centre + axis * approach
        path = target + (np.zeros((1, 2)) if target_path is None else _rotate(target_path, theta))
        drones = _line_formation(swarm_centre, np.array([-axis[1], axis[0]]), cfg.num_drones)
        if np.abs(np.concatenate([drones, path]) - centre).max() > margin:
            continue
        obstacles = _scatter_obstacles(rng, cfg, swarm_centre, target, drones, path)
        if obstacles is not None:
            return Layout(drones=drones, obstacles=obstacles, target=target, approach_angle=theta)
    raise RuntimeError("could not place a random layout; the region is too small for this many obstacles")


def _scatter_obstacles(rng, cfg: EnvConfig, start, goal, drones, path) -> np.ndarray | None:
    keepouts = _Keepouts(cfg, drones, path)
    placed = keepouts.placed
    along = goal - start
    side = np.array([-along[1], along[0]]) / max(np.linalg.norm(along), 1e-9)
    corridor = np.linalg.norm(along) >= MIN_CORRIDOR
    for _ in range(400):
        if len(placed) == cfg.num_obstacles:
            return np.array(placed).reshape(-1, 2)
        if corridor and len(placed) < CORRIDOR_OBSTACLES:
            # The first obstacle blocks the straight line from the swarm to the target; the rest scatter.
            lateral = 1.5 if not placed else 6.5
            p = start + along * rng.uniform(0.1, 0.9) + side * rng.uniform(-lateral, lateral)
        else:
            p = rng.uniform(cfg.region_low, cfg.region_high, 2)
        if keepouts.fits(float(p[0]), float(p[1])):
            placed.append((float(p[0]), float(p[1])))
    return np.array(placed).reshape(-1, 2) if len(placed) == cfg.num_obstacles else None


class _Keepouts:
    """Where an obstacle of the layout may go: inside the region, clear of the starting drones, the
    target's path and the obstacles placed so far. Plain float arithmetic (the same sums and square
    roots as np.linalg.norm): a layout tries ~50 candidates, and numpy's per-call cost dwarfed each."""

    def __init__(self, cfg: EnvConfig, drones: np.ndarray, path: np.ndarray):
        r = cfg.obstacle_radius
        self.centre, self.half = cfg.region_center, cfg.region_half - r
        self.drones, self.path = np.asarray(drones).tolist(), np.asarray(path).tolist()
        self.drone_gap, self.target_gap = r + DRONE_KEEPOUT + cfg.drone_radius, r + cfg.d_goal + TARGET_KEEPOUT
        self.obstacle_gap = 2 * r + OBSTACLE_GAP
        self.placed: list[tuple[float, float]] = []

    @staticmethod
    def _clear(x: float, y: float, points, gap: float) -> bool:
        return all(math.sqrt((px - x) * (px - x) + (py - y) * (py - y)) >= gap for px, py in points)

    def fits(self, x: float, y: float) -> bool:
        return (abs(x - self.centre) <= self.half and abs(y - self.centre) <= self.half
                and self._clear(x, y, self.drones, self.drone_gap) and self._clear(x, y, self.path, self.target_gap)
                and self._clear(x, y, self.placed, self.obstacle_gap))


def _as_points(name: str, value, count: int | None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"reset option {name}={value!r} is not allowed; it must be a list of [x, y] pairs") from None
    shape = (2,) if count is None else (count, 2)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise ValueError(f"reset option {name}={value!r} is not allowed; it must have shape {shape} with finite values")
    return arr


def layout_from_options(options: dict, rng: np.random.Generator, cfg: EnvConfig, target_path=None) -> Layout:
    """A layout from reset options: {"layout": name} or any of drones / obstacles / target given exactly."""
    allowed = {"layout", "drones", "obstacles", "target"}
    unknown = set(options) - allowed
    if unknown:
        # Warn, not raise: generic API checkers (PettingZoo's parallel_api_test) pass arbitrary options.
        warnings.warn(f"reset options {sorted(unknown)} are ignored; known keys are {sorted(allowed)}", stacklevel=3)
        options = {k: v for k, v in options.items() if k in allowed}
    if "layout" in options:
        if len(options) > 1:
            raise ValueError("reset option 'layout' cannot be combined with drones / obstacles / target")
        return fixed_layout(options["layout"], cfg)
    base = random_layout(rng, cfg, target_path)
    drones = _as_points("drones", options["drones"], cfg.num_drones) if "drones" in options else base.drones
    target = _as_points("target", options["target"], None) if "target" in options else base.target
    to_target = target - drones.mean(axis=0)
    layout = Layout(
        drones=drones,
        obstacles=_as_points("obstacles", options["obstacles"], cfg.num_obstacles) if "obstacles" in options else base.obstacles,
        target=target,
        approach_angle=float(np.arctan2(to_target[1], to_target[0])),
    )
    validate_layout(layout, cfg)
    return layout


def validate_layout(layout: Layout, cfg: EnvConfig) -> None:
    """Everything inside the region, and no two bodies overlapping (so no drone starts in contact)."""
    low, high = cfg.region_low, cfg.region_high
    for name, pts in (("drones", layout.drones), ("obstacles", layout.obstacles), ("target", layout.target[None])):
        bad = np.any((pts < low) | (pts > high), axis=1)
        if bad.any():
            raise ValueError(f"reset {name} position {pts[bad][0].tolist()} is outside the region [{low}, {high}]^2")
    d = np.linalg.norm(layout.drones[:, None] - layout.drones[None], axis=2) + np.eye(len(layout.drones)) * 1e9
    if d.min() <= 2 * cfg.drone_radius:
        i, j = np.unravel_index(d.argmin(), d.shape)
        raise ValueError(f"reset drones {i} and {j} overlap: centres {d.min():.3f} m apart, need > {2 * cfg.drone_radius} m")
    if len(layout.obstacles):
        c = np.linalg.norm(layout.drones[:, None] - layout.obstacles[None], axis=2) - cfg.obstacle_radius
        if c.min() <= cfg.drone_radius:
            i, j = np.unravel_index(c.argmin(), c.shape)
            raise ValueError(f"reset drone {i} overlaps obstacle {j}: clearance {c.min():.3f} m, need > {cfg.drone_radius} m")
        o = np.linalg.norm(layout.obstacles[:, None] - layout.obstacles[None], axis=2) + np.eye(len(layout.obstacles)) * 1e9
        if o.min() < 2 * cfg.obstacle_radius:
            i, j = np.unravel_index(o.argmin(), o.shape)
            raise ValueError(f"reset obstacles {i} and {j} overlap: centres {o.min():.3f} m apart")
