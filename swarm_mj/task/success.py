"""Rounded-up detection: every drone within d_goal of the target for hold_steps consecutive steps,
with no crash in the episode (docs/task.md, "Success")."""

from __future__ import annotations

import numpy as np


class RoundUpTracker:
    def __init__(self, d_goal: float, hold_steps: int):
        self.d_goal, self.hold_steps = d_goal, hold_steps
        self.reset()

    def reset(self) -> None:
        self.held = 0
        self.any_crash = False

    def update(self, distance_to_target: np.ndarray, crashed: np.ndarray) -> bool:
        """Feed one step; True once the capture has been held long enough."""
        self.any_crash |= bool(np.any(crashed))
        inside = bool(np.all(distance_to_target <= self.d_goal)) and not self.any_crash
        self.held = self.held + 1 if inside else 0
        return self.held >= self.hold_steps
