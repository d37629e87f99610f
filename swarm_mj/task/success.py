"""Rounded-up detection: every drone within d_goal of the target for hold_steps consecutive steps,
with no crash in the episode (docs/task.md, "Success")."""

from __future__ import annotations

import numpy as np


class RoundUpTracker:
    """One world (shape ()) or a batch of worlds (shape (B,)): drones' arrays carry one more axis."""

    def __init__(self, d_goal: float, hold_steps: int, shape: tuple[int, ...] = ()):
        self.d_goal, self.hold_steps = d_goal, hold_steps
        self.held = np.zeros(shape, dtype=np.int64)
        self.any_crash = np.zeros(shape, dtype=bool)

    def reset(self, worlds=...) -> None:
        """Start over, in every world or in the ones indexed by `worlds`."""
        self.held[worlds] = 0
        self.any_crash[worlds] = False

    def update(self, distance_to_target: np.ndarray, crashed: np.ndarray, present: np.ndarray | None = None
               ) -> np.ndarray:
        """Feed one step ((..., N) arrays); True where the capture has been held long enough. Drones not
        `present` (absent this episode) are left out of the capture."""
        self.any_crash |= np.any(crashed, axis=-1)
        near = distance_to_target <= self.d_goal
        inside = np.all(near if present is None else near | ~present, axis=-1) & ~self.any_crash
        self.held = np.where(inside, self.held + 1, 0)
        return self.held >= self.hold_steps
