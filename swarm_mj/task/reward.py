"""The paper's reward, eq. (11)-(17), as pure functions over per-drone arrays.

r = r_g + r_a + r_f + r_s with r_g = r_goal + r_angle. Every band edge is inclusive on the upper side,
as in the paper ("d_o <= 1.2", "1.2 < d_o <= 1.5", ...). Each function takes and returns (N,) arrays.
"""

from __future__ import annotations

import numpy as np

TERM_NAMES = ("goal", "angle", "avoid", "formation", "speed")


def goal_reward(distance_to_target: np.ndarray, d_goal: float = 2.0) -> np.ndarray:
    """Eq. (13): -d_g/14 + 1 while outside the capture radius, +100 inside it."""
    d = np.asarray(distance_to_target, dtype=np.float64)
    return np.where(d > d_goal, -d / 14.0 + 1.0, 100.0)


def angle_reward(heading_deg: np.ndarray, distance_to_target: np.ndarray, d_goal: float = 2.0) -> np.ndarray:
    """Eq. (14): 0 up to 40 deg, -1.5 up to 70 deg, else -3; only while the drone is outside d_goal.

    Inside the capture radius the drone should hold station, not keep flying at the target, so the
    heading term is switched off there (docs/task.md, "Reward").
    """
    a = np.asarray(heading_deg, dtype=np.float64)
    band = np.where(a <= 40.0, 0.0, np.where(a <= 70.0, -1.5, -3.0))
    return np.where(np.asarray(distance_to_target) > d_goal, band, 0.0)


def avoid_reward(obstacle_clearance: np.ndarray) -> np.ndarray:
    """Eq. (15) over d_o, the clearance from the drone centre to the nearest cylinder surface."""
    d = np.asarray(obstacle_clearance, dtype=np.float64)
    return np.where(d <= 1.2, -100.0, np.where(d <= 1.5, -30.0, np.where(d <= 2.2, -20.0, 0.0)))


def formation_reward(neighbor_distance: np.ndarray) -> np.ndarray:
    """Eq. (16) over d_u, the centre-to-centre distance to the nearest other drone."""
    d = np.asarray(neighbor_distance, dtype=np.float64)
    return np.where(d <= 0.5, -50.0, np.where(d <= 1.3, -8.0, np.where(d <= 2.2, -4.0, 0.0)))


def speed_reward(speed: np.ndarray) -> np.ndarray:
    """Eq. (17) over the horizontal speed v_u; a hovering drone (v_u = 0) gets 0 like 0 < v_u <= 1.8."""
    v = np.asarray(speed, dtype=np.float64)
    return np.where(v <= 1.8, 0.0, np.where(v <= 2.2, -2.0, -6.5))


def reward_terms(
    distance_to_target: np.ndarray,
    heading_deg: np.ndarray,
    obstacle_clearance: np.ndarray,
    neighbor_distance: np.ndarray,
    speed: np.ndarray,
    d_goal: float = 2.0,
) -> dict[str, np.ndarray]:
    """All five terms by name; their sum is the per-drone reward of eq. (11)."""
    return {
        "goal": goal_reward(distance_to_target, d_goal),
        "angle": angle_reward(heading_deg, distance_to_target, d_goal),
        "avoid": avoid_reward(obstacle_clearance),
        "formation": formation_reward(neighbor_distance),
        "speed": speed_reward(speed),
    }


def total_reward(terms: dict[str, np.ndarray]) -> np.ndarray:
    return sum(terms[name] for name in TERM_NAMES)
