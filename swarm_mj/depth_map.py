"""A map of the obstacles built from the drones' own depth cameras, for a planner that must not read the layout.

Each fresh depth strip (the env draws one every `render_every` steps) is read in its horizon band, as the depth
shield reads it: per column, the nearest surface along that column's bearing. Columns whose surface is a pillar
(depth_shield.pillars: upright, and still there TALL metres above the cameras, which no drone hull and not the
target's marker is) are cut into runs of neighbouring columns on one surface, each run of MIN_COLUMNS or more is
fitted with a circle of the obstacles' radius (every obstacle is a cylinder of that radius), and its centre joins
the swarm's map: merged into the mapped obstacle within MERGE metres (a mean weighted by the columns that saw it, so near views,
wider in the image, count most), or added as a new one. The layouts keep obstacle centres over 6 m apart, so two
obstacles never merge.

The depth bytes are 0.04 m apart and a column of the 40-column, 120-degree cameras spans 3 degrees: 0.5 m at the
10 m depth range. Views from nearer and from other drones refine an estimate as the swarm flies in.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_mj.config import EnvConfig
from swarm_mj.depth_shield import CAMERA_AHEAD, DepthShield, column_angles, nearest_surface, pillars

MERGE = 1.5  # m: a fitted centre this near a mapped one is that obstacle seen again
# Fewest columns a run must span to be fitted: an obstacle's grazing edges split off as runs of one or two columns
# whose fits miss by 0.2-0.8 m (median); four or more, 0.05 m or less (bench/depth_map_accuracy.py).
MIN_COLUMNS = 4
BREAK = 0.5  # m between neighbouring columns' points: a run ends there (another surface)
REMAP = 0.05  # m an obstacle's estimate moves before a planner (or the env's mission route) plans round the new map


class DepthMap:
    """The obstacle centres that the swarm's depth images have shown so far (reset per episode)."""

    def __init__(self, cfg: EnvConfig, min_columns: int = MIN_COLUMNS) -> None:
        if cfg.observation != "pixels":
            raise ValueError(f"a depth map reads the depth cameras; observation={cfg.observation!r} has none "
                             "(choose 'pixels')")
        self.shield = DepthShield.for_env(cfg, margin=1.0)  # its strip geometry and pillar test; it never brakes here
        self.axis, self.local = column_angles(cfg)
        self.per_camera = cfg.depth_hw[1]
        self.radius, self.min_columns = cfg.obstacle_radius, int(min_columns)
        if self.min_columns < 1:
            raise ValueError(f"min_columns={min_columns!r} is not allowed; a run spans at least 1 column")
        self.reset()

    def reset(self) -> None:
        self.sums, self.weights = np.zeros((0, 2)), np.zeros(0)

    @property
    def centres(self) -> np.ndarray:
        """(M, 2) the mapped obstacles' centres in world metres, in the order first seen."""
        return self.sums / self.weights[:, None]

    def update(self, depth: np.ndarray, position: np.ndarray, heading: np.ndarray) -> None:
        """Add what `depth` (N, H, W) uint8 strips show, drawn from `position` (N, 2) m at `heading` (N,) rad."""
        for points, ray in self.sightings(np.asarray(depth), np.asarray(position, float), np.asarray(heading, float)):
            self.add(fit_circle(points, ray, self.radius), len(points))

    def sightings(self, depth, position, heading, every_run: bool = False):
        """Each run of pillar columns of each drone's strip: its (K, 2) surface points and its middle ray; runs
        narrower than min_columns only with `every_run` (bench/depth_map_accuracy.py scores them)."""
        seen, along_axis = nearest_surface(self.shield, depth)
        tall = pillars(self.shield, depth, along_axis) & seen
        axis = heading[:, None] + self.axis[None]  # (N, W) each column's camera axis in the world
        a = np.stack([np.cos(axis), np.sin(axis)], -1)
        left = np.stack([-a[..., 1], a[..., 0]], -1)
        points = (position[:, None] + (CAMERA_AHEAD + along_axis)[..., None] * a
                  + (along_axis * np.tan(self.local))[..., None] * left)  # (N, W, 2)
        rays = axis + self.local[None]
        for i in range(len(depth)):
            for run in runs(tall[i], points[i], self.per_camera):
                if len(run) < self.min_columns and not every_run:
                    continue
                middle = rays[i, run[len(run) // 2]]
                yield points[i, run], np.array([math.cos(middle), math.sin(middle)])

    def add(self, centre: np.ndarray, weight: float) -> None:
        if len(self.weights):
            gap = np.linalg.norm(self.centres - centre, axis=1)
            j = int(gap.argmin())
            if gap[j] < MERGE:
                self.sums[j] += weight * centre
                self.weights[j] += weight
                return
        self.sums = np.vstack([self.sums, weight * centre])
        self.weights = np.append(self.weights, weight)


def remapped(planned: np.ndarray | None, mapped: np.ndarray) -> bool:
    """Whether a map's obstacle centres (M, 2) differ from those last planned round: none planned yet, an obstacle
    added, or an estimate moved REMAP metres."""
    return planned is None or len(mapped) != len(planned) or np.abs(mapped - planned).max(initial=0.0) > REMAP


def runs(tall: np.ndarray, points: np.ndarray, per_camera: int) -> list[list[int]]:
    """Columns of `tall` (W,) bool cut into runs of neighbours whose points lie within BREAK of each other; a run
    may go on into the next camera's first column (the ring's images meet edge to edge)."""
    width, out, run = len(tall), [], []
    for c in range(width):
        if tall[c] and run and np.linalg.norm(points[c] - points[run[-1]]) < BREAK:
            run.append(c)
            continue
        if run:
            out.append(run)
        run = [c] if tall[c] else []
    if run:
        out.append(run)
    if len(out) > 1 and out[0][0] == 0 and out[-1][-1] == width - 1 and per_camera < width \
            and np.linalg.norm(points[0] - points[-1]) < BREAK:  # the strip's two ends are one bearing
        out[0] = out.pop() + out[0]
    return out


def fit_circle(points: np.ndarray, ray: np.ndarray, radius: float, iterations: int = 5) -> np.ndarray:
    """The centre of the circle of `radius` through `points` (K, 2) seen along `ray`: from the middle point pushed
    `radius` along the ray, a few Gauss-Newton steps on the points' distances from the circle, damped toward that
    start (a narrow run's points barely constrain the depth); the start itself if the fit wanders off."""
    start = points[len(points) // 2] + radius * ray
    centre = start.copy()
    for _ in range(iterations):
        offset = points - centre
        r = np.maximum(np.linalg.norm(offset, axis=1), 1e-9)
        jacobian = -offset / r[:, None]
        residual = r - radius
        damping = 0.1 * np.eye(2)
        step = np.linalg.solve(jacobian.T @ jacobian + damping, -(jacobian.T @ residual) - damping @ (centre - start))
        centre = centre + step
    return centre if np.linalg.norm(centre - start) < radius else start
