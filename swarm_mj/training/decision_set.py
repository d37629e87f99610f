"""The decisions a DAgger student learns from, in memory: each visited observation (camera frames as uint8, the
rest float32) with its labels (the teacher's pre-tanh mean and log-std, or the scripted ring's action).
Preallocated and filled in order; `rows` and `extend` move them to and from the files of
swarm_mj.training.dagger_state."""

from __future__ import annotations

import numpy as np
import torch

from swarm_mj.rl.networks import PIXEL_KEYS

STUDENT_KEYS = (*PIXEL_KEYS, "proprio")  # what a camera-only actor reads


class DecisionSet:
    """Every decision a student will learn from: its observation entries `keys` (camera frames as uint8,
    the rest float32) and its labels, each (act_dim,) float32 (here the teacher's pre-tanh mean and
    log-std on the privileged state). Preallocated, filled in order."""

    def __init__(self, capacity: int, shapes: dict[str, tuple[int, ...]], act_dim: int,
                 keys: tuple[str, ...] = STUDENT_KEYS, labels: tuple[str, ...] = ("mean", "log_std")) -> None:
        self.obs = {k: np.zeros((capacity, *shapes[k]), np.uint8 if k in PIXEL_KEYS else np.float32) for k in keys}
        self.labels = {k: np.zeros((capacity, act_dim), np.float32) for k in labels}
        self.size = 0

    def add(self, obs: dict[str, np.ndarray], rows: np.ndarray, *labels: np.ndarray) -> None:
        """The decisions `rows` of one step's (N, ...) observation, with one (N, act_dim) array per label."""
        end = self.size + len(rows)
        for k, store in self.obs.items():
            store[self.size:end] = obs[k][rows]
        for store, label in zip(self.labels.values(), labels, strict=True):
            store[self.size:end] = label[rows]
        self.size = end

    def rows(self, start: int, end: int) -> dict[str, np.ndarray]:
        """Rows start:end as named arrays (what `extend` takes back)."""
        return {k: v[start:end] for k, v in (self.obs | self.labels).items()}

    def extend(self, arrays: dict[str, np.ndarray]) -> None:
        rows = np.arange(len(arrays[next(iter(self.labels))]))
        self.add({k: arrays[k] for k in self.obs}, rows, *(arrays[k] for k in self.labels))

    def sample(self, idx: np.ndarray, device: torch.device) -> tuple:
        """(observation tensors by key, then one tensor per label) for the rows `idx`."""
        obs = {k: torch.as_tensor(v[idx], device=device) for k, v in self.obs.items()}
        return obs, *(torch.as_tensor(v[idx], device=device) for v in self.labels.values())
