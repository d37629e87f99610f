"""Distances and angles between drones, obstacles and the target (pure functions, metres and degrees).

Every function takes drones as (..., N, 2) and the target as (..., 2): one world or a batch of them."""

from __future__ import annotations

import numpy as np

# Below this speed the direction of travel is undefined; such a drone counts as not heading to the target.
MIN_HEADING_SPEED = 0.05


def norm(v: np.ndarray) -> np.ndarray:
    """Length over the last axis: np.linalg.norm's own arithmetic for real input, without its checks,
    which cost more than the sum itself on a swarm's few points (the step computes a dozen)."""
    return np.sqrt((v * v).sum(axis=-1))


def distance_to_target(drone_xy: np.ndarray, target_xy: np.ndarray) -> np.ndarray:
    return norm(drone_xy - target_xy[..., None, :])


def obstacle_clearance(drone_xy: np.ndarray, obstacle_xy: np.ndarray, obstacle_radius: float) -> np.ndarray:
    """Drone centre to the nearest cylinder surface (negative inside a cylinder); inf with no obstacles."""
    if obstacle_xy.shape[-2] == 0:
        return np.full(drone_xy.shape[:-1], np.inf)
    centre = norm(drone_xy[..., :, None, :] - obstacle_xy[..., None, :, :])
    return centre.min(axis=-1) - obstacle_radius


def pairwise_distances(drone_xy: np.ndarray) -> np.ndarray:
    """(..., N, N) centre-to-centre distances with inf on the diagonal."""
    d = norm(drone_xy[..., :, None, :] - drone_xy[..., None, :, :])
    diagonal = np.arange(d.shape[-1])
    d[..., diagonal, diagonal] = np.inf
    return d


def neighbor_distance(drone_xy: np.ndarray) -> np.ndarray:
    """Centre to centre distance to the nearest other drone; inf for a lone drone."""
    return pairwise_distances(drone_xy).min(axis=-1)


def heading_angle_deg(velocity_xy: np.ndarray, drone_xy: np.ndarray, target_xy: np.ndarray) -> np.ndarray:
    """Angle between each drone's velocity and its direction to the target, in [0, 180] degrees.

    A drone slower than MIN_HEADING_SPEED gets 180: hovering away from the target is not heading to it.
    """
    to_target = target_xy[..., None, :] - drone_xy
    speed = norm(velocity_xy)
    dist = norm(to_target)
    cos = (velocity_xy * to_target).sum(axis=-1) / np.maximum(speed * dist, 1e-12)
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return np.where(speed < MIN_HEADING_SPEED, 180.0, angle)


def outside_region(drone_xy: np.ndarray, low: float, high: float) -> np.ndarray:
    return np.any((drone_xy < low) | (drone_xy > high), axis=-1)
