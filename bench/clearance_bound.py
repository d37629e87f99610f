"""The kinematic ring bound when every drone keeps `clearance` metres from every obstacle surface: what issue 17's
clearance bar (2.2 m) costs in time before any policy flies.

For each random layout of the evaluation (seeds --seed.., the env's defaults: 5 drones from 16-21 m, 4 obstacles),
swarm_mj.metrics' ring bound with straight flights, and the same bound with each drone flying the shortest path
that keeps its centre `clearance` m from every cylinder's surface: the cylinders grown by the clearance, drawn as
polygons of SIDES sides that enclose them (a path round one is at most 0.1% long). Along the path the drone still
accelerates at a_max to v_max and turns for free, so the bound stays a bound: no policy keeping that clearance
can round up sooner. Prints a table; writes JSON with --out.

    python bench/clearance_bound.py --episodes 100 --seed 204400 --clearance 1 1.5 2.2 2.5 \\
        --out bench/results/clearance_bound_epyc.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import shortest_path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402

from swarm_mj.config import EnvConfig  # noqa: E402
from swarm_mj.metrics import kinematic_ring_bound, straight_lines  # noqa: E402
from swarm_mj.training.checkpoint import atomic_write_text  # noqa: E402

SIDES = 64


def clear_of(a: np.ndarray, b: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """(A, B) True where the segment from a[i] to b[j] keeps out of every disc (centres (M, 2), radius)."""
    d = b[None, :, :] - a[:, None, :]  # (A, B, 2)
    to_centre = centres[None, None, :, :] - a[:, None, None, :]  # (A, 1, M, 2)
    length2 = np.maximum((d * d).sum(-1), 1e-12)[..., None]  # (A, B, 1)
    t = np.clip((to_centre * d[:, :, None, :]).sum(-1) / length2, 0.0, 1.0)  # nearest point's fraction
    nearest = a[:, None, None, :] + t[..., None] * d[:, :, None, :]
    gap = np.linalg.norm(nearest - centres[None, None], axis=-1)  # (A, B, M)
    return (gap >= radius - 1e-9).all(axis=-1)


class GrownObstacles:
    """Shortest paths in the plane outside discs of `radius` round `centres`: a visibility graph over the
    vertices of polygons that enclose the discs (the discs do not overlap: obstacle surfaces stand 4.4 m
    apart, so discs grown by up to 2.2 m at most touch)."""

    def __init__(self, centres: np.ndarray, radius: float) -> None:
        self.centres, self.radius = np.asarray(centres, float).reshape(-1, 2), float(radius)
        angles = 2 * math.pi * np.arange(SIDES) / SIDES
        ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) * (self.radius / math.cos(math.pi / SIDES))
        self.vertices = (self.centres[:, None, :] + ring[None]).reshape(-1, 2)
        seen = clear_of(self.vertices, self.vertices, self.centres, self.radius)
        hops = np.where(seen, np.linalg.norm(self.vertices[:, None] - self.vertices[None], axis=-1), 0.0)
        # (V, V) metres between vertices round the discs, and each path's previous vertex (to trace it back)
        self.between, self.previous = shortest_path(hops, directed=False, return_predecessors=True)
        self._from_starts = {}

    def from_starts(self, starts: np.ndarray) -> np.ndarray:
        """(N, V) metres from each start to every vertex along clear paths; kept for starts asked about again,
        as fastest_ring asks once per rotation of the ring."""
        key = np.asarray(starts, float).tobytes()
        if key not in self._from_starts:
            if len(self._from_starts) > 64:
                self._from_starts.clear()
            self._from_starts[key] = (self.legs(np.asarray(starts, float))[:, :, None] + self.between[None]).min(axis=1)
        return self._from_starts[key]

    def legs(self, points: np.ndarray) -> np.ndarray:
        """(P, V) metres from each point to every vertex in its sight, else inf."""
        near = np.linalg.norm(points[:, None] - self.vertices[None], axis=-1)
        return np.where(clear_of(points, self.vertices, self.centres, self.radius), near, np.inf)

    def path_length(self, starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """(N, K) metres of the shortest clear path from each start to each goal."""
        straight = straight_lines(starts, goals)
        if not len(self.centres):
            return straight
        via = (self.from_starts(starts)[:, None, :] + self.legs(goals)[None]).min(axis=-1)  # (N, K)
        return np.where(clear_of(starts, goals, self.centres, self.radius), straight, via)

    def path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """(K, 2) points of the shortest clear path from start to goal (the straight line when it is clear or
        when no clear path exists)."""
        if not len(self.centres) or clear_of(start[None], goal[None], self.centres, self.radius)[0, 0]:
            return np.stack([start, goal])
        total = self.legs(start[None])[0][:, None] + self.between + self.legs(goal[None])[0][None]  # (V, V)
        first, last = np.unravel_index(np.argmin(total), total.shape)
        if not np.isfinite(total[first, last]):
            return np.stack([start, goal])
        chain = [last]
        while chain[-1] != first:
            chain.append(int(self.previous[first, chain[-1]]))
        return np.vstack([start, self.vertices[chain[::-1]], goal])


def layouts(seed: int, episodes: int):
    """(start (N, 2), target (2,), obstacles (M, 2)) of the evaluation's random layouts, seed, seed + 1, ..."""
    import gymnasium as gym

    import swarm_mj  # noqa: F401  (registers swarm_mj/RoundUp-v0)

    env = gym.make("swarm_mj/RoundUp-v0", observation="state", dynamics="quadrotor")
    try:
        for s in range(seed, seed + episodes):
            _, info = env.reset(seed=s)
            yield (np.asarray(info["positions"])[:, :2].copy(), np.asarray(info["target_position"])[:2].copy(),
                   np.asarray(env.unwrapped.obstacle_xy, float).reshape(-1, 2).copy())
    finally:
        env.close()


def bounds(seed: int, episodes: int, clearances: list[float]) -> list[dict]:
    """Per layout: the ring bound (steps) at each clearance, 0 being straight flights."""
    cfg = EnvConfig()
    kin = dict(v_max=cfg.v_max, a_max=cfg.a_max, dt=cfg.dt, hold_steps=cfg.hold_steps)
    rows = []
    for i, (start, target, obstacles) in enumerate(layouts(seed, episodes)):
        row = {"seed": seed + i}
        for c in clearances:
            paths = GrownObstacles(obstacles, cfg.obstacle_radius + c).path_length if c > 0 else straight_lines
            row[f"{c:g}"] = kinematic_ring_bound(start, target, **kin, path_length=paths)
        rows.append(row)
    return rows


def summary(rows: list[dict], clearances: list[float], bar: float = 1.1) -> dict:
    plain = np.array([r["0"] for r in rows], float)
    out = {}
    for c in clearances:
        steps = np.array([r[f"{c:g}"] for r in rows], float)
        ratio = steps / plain
        out[f"{c:g}"] = {"bound_steps": {"mean": steps.mean(), "std": steps.std()},
                         "over_the_straight_bound": {"mean": ratio.mean(), "std": ratio.std(), "max": ratio.max()},
                         f"share_over_{bar:g}x": float((ratio > bar).mean())}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=204400)
    p.add_argument("--clearance", type=float, nargs="+", default=[0.0, 1.0, 1.5, 2.2],
                   help="metres from every obstacle surface (0: straight flights, the evaluation's bound)")
    p.add_argument("--out", default=None, help="JSON file to write")
    args = p.parse_args(argv)
    if any(not math.isfinite(c) or c < 0 for c in args.clearance):
        p.error(f"--clearance {args.clearance} is not valid; each must be a finite number of metres >= 0")
    clearances = sorted({0.0, *args.clearance})
    rows = bounds(args.seed, args.episodes, clearances)
    table = summary(rows, clearances)
    print("| clearance | ring bound (steps) | / straight bound | layouts over 1.1x |\n|---|---:|---:|---:|")
    for c, s in table.items():
        b, r = s["bound_steps"], s["over_the_straight_bound"]
        print(f"| {c} m | {b['mean']:.0f} ± {b['std']:.0f} | {r['mean']:.3f} ± {r['std']:.3f} (max {r['max']:.2f}) "
              f"| {100 * s['share_over_1.1x']:.0f}% |")
    if args.out:
        result = {"bench": "bench/clearance_bound.py", "machine": machine(), "seed": args.seed,
                  "episodes": args.episodes, "summary": table, "layouts": rows}
        atomic_write_text(Path(args.out), json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
