"""Shortest paths in the plane that keep clear of the cylinders: each grown by a clearance into a disc, drawn as a
polygon of SIDES sides that encloses it (a path round one is at most 0.1% long), and a visibility graph over the
polygons' vertices. The mission order's slots (task/mission.py) and the path-planner teacher
(bench/planner_bars.py) plan along them; bench/clearance_bound.py bounds the ring with them.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse.csgraph import shortest_path

from swarm_mj.metrics import straight_lines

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


def outside(points: np.ndarray, grown: GrownObstacles) -> np.ndarray:
    """Each point inside a grown disc moved out radially to just past its edge, the others as they are."""
    points = np.array(points, float)
    for centre in grown.centres:
        offset = points - centre
        r = np.linalg.norm(offset, axis=1)
        inside = r < grown.radius + 1e-6
        points[inside] = centre + offset[inside] / np.maximum(r[inside, None], 1e-9) * (grown.radius + 1e-6)
    return points


class GrownObstacles:
    """Shortest paths in the plane outside discs of `radius` round `centres`: a visibility graph over the
    vertices of polygons that enclose the discs. Obstacle surfaces stand 4.4 m apart, so discs grown by up to
    2.2 m at most touch; grown by more (the planner's and the mission order's 2.4 m) they may overlap, and a
    vertex inside another disc has no clear leg, so no path goes through it."""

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

    def next_corners(self, starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """(N, 2) the point after each start on its shortest clear path to its own goal (starts and goals (N, 2)):
        path(start, goal)[1] for every row at once; a clear line costs no search."""
        starts, goals = np.asarray(starts, float), np.asarray(goals, float)
        corners = goals.copy()
        if not len(self.centres) or not len(starts):
            return corners
        turn = np.flatnonzero(~np.diagonal(clear_of(starts, goals, self.centres, self.radius)))
        if len(turn):
            first, _, reachable = self.entry_and_exit(starts[turn], goals[turn])
            corners[turn[reachable]] = self.vertices[first[reachable]]  # else the straight line, as path() flies it
        return corners

    def entry_and_exit(self, starts: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per row of starts and goals (N, 2): the first and the last vertex of its shortest path round the discs,
        and whether that path exists (no clear leg from the start or to the goal: it does not)."""
        total = (self.legs(starts)[:, :, None] + self.between[None]) + self.legs(goals)[:, None, :]  # (N, V, V)
        flat = total.reshape(len(starts), -1)
        best = flat.argmin(axis=1)
        first, last = np.divmod(best, total.shape[2])
        return first, last, np.isfinite(flat[np.arange(len(starts)), best])

    def path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """(K, 2) points of the shortest clear path from start to goal (the straight line when it is clear or
        when no clear path exists)."""
        if not len(self.centres) or clear_of(start[None], goal[None], self.centres, self.radius)[0, 0]:
            return np.stack([start, goal])
        (first,), (last,), (reachable,) = self.entry_and_exit(start[None], goal[None])
        if not reachable:
            return np.stack([start, goal])
        chain = [int(last)]
        while chain[-1] != first:
            chain.append(int(self.previous[first, chain[-1]]))
        return np.vstack([start, self.vertices[chain[::-1]], goal])
