"""The shared experience pool: one replay buffer that every drone of every env writes to.

Writers call `add` once per decision with one row per *stream* (a drone in an env) that was still
flying when it acted. `discount` is what the next observation's value is worth: gamma^m for a decision
that covered m env steps, 0 for a true terminal (a crash), so the critic's target is
reward + discount * Q(next). `last` marks the end of the stream's episode, which also covers
truncation at max_steps (last, discount > 0: the target still bootstraps). A crashed drone is simply
not passed again until reset.

Both pools link each transition to its stream's next one, so `n_step > 1` builds n-step returns at
sample time, following the links until n decisions, a terminal, an episode end or an overwritten slot:
reward r0 + d0 r1 + d0 d1 r2 ..., discount d0 d1 ... d(n-1), next observation that of the last one.

`StatePool` stores obs and next_obs as float32 rows (small). `FramePool` stores every observation
ONCE (gray/depth uint8, proprio, state) and links each transition to its next frame by slot index,
so images are never duplicated; see its docstring for how episode ends and ring wrap-around are kept
out of sampling.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import psutil
import torch

Obs = dict[str, np.ndarray]


class Batch(NamedTuple):
    obs: dict[str, torch.Tensor]
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: dict[str, torch.Tensor]
    discount: torch.Tensor  # gamma^(env steps to next_obs); 0 after a terminal


def check_fits(capacity: int, bytes_per_item: int, what: str) -> int:
    """Refuse at construction a pool that cannot fit in RAM (arrays are np.empty, so memory is only
    touched as the pool fills: failing late, hours into a run, is what this prevents)."""
    if not isinstance(capacity, int) or capacity < 1:
        raise ValueError(f"pool capacity={capacity!r} is not allowed; it must be a positive integer")
    needed = capacity * bytes_per_item
    available = psutil.virtual_memory().available
    if needed > 0.9 * available:
        raise ValueError(f"{what} capacity={capacity:,} needs {needed:,} bytes ({needed / 2**30:.1f} GiB) but only "
                         f"{available:,} bytes ({available / 2**30:.1f} GiB) are available; lower the pool size")
    return needed


class _Pool:
    """Shared plumbing: storage spec from the per-agent observation shapes, sampling to tensors."""

    def __init__(self, obs_shapes: dict[str, tuple[int, ...]], obs_dtypes: dict[str, np.dtype], act_dim: int,
                 capacity: int, device: torch.device | str = "cpu", seed: int | None = None, n_step: int = 1) -> None:
        if not isinstance(n_step, int) or n_step < 1:
            raise ValueError(f"n_step={n_step!r} is not allowed; it must be a positive integer")
        self.n_step = n_step
        self.obs_shapes = {k: tuple(v) for k, v in obs_shapes.items()}
        self.obs_dtypes = {k: np.dtype(v) for k, v in obs_dtypes.items()}
        self.act_dim = act_dim
        self.capacity = capacity
        self.device = torch.device(device)
        self.rng = np.random.default_rng(seed)
        self.pos = 0  # next slot to write
        self.full = False

    def cut_streams(self, streams) -> None:
        """These streams' writer lost its place (a restarted rollout worker): the next `add` of each
        starts a new episode instead of continuing the one whose end never arrived."""
        for s in np.asarray(streams).tolist():
            self.current.pop(s, None)

    def stream_state(self) -> dict:
        """Where each stream's episode stands in the pool, the write count and the sampling generator:
        with the arrays (state_dict), what a resumed run needs to add and sample exactly as this pool would."""
        return {"current": dict(self.current), "writes": self.writes, "rng": self.rng.bit_generator.state}

    def load_stream_state(self, state: dict) -> None:
        """After load_state_dict() of the same pool's arrays."""
        self.current = {int(s): (int(row), int(stamp)) for s, (row, stamp) in state["current"].items()}
        self.writes = int(state["writes"])
        self.rng.bit_generator.state = state["rng"]

    def obs_bytes(self) -> int:
        return sum(int(np.prod(s)) * self.obs_dtypes[k].itemsize for k, s in self.obs_shapes.items())

    def _alloc_obs(self) -> Obs:
        return {k: np.empty((self.capacity, *s), dtype=self.obs_dtypes[k]) for k, s in self.obs_shapes.items()}

    def _tensor(self, x: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(x)
        # Pinned memory + non_blocking overlaps the copy with compute on CUDA; on CPU it is a no-op view.
        return t.pin_memory().to(self.device, non_blocking=True) if self.device.type == "cuda" else t

    def _obs_tensors(self, store: Obs, idx: np.ndarray) -> dict[str, torch.Tensor]:
        return {k: self._tensor(v[idx]) for k, v in store.items()}

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self._arrays().values())

    def _arrays(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _successor(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(next transition of each idx, whether that link still holds)."""
        raise NotImplementedError

    def _n_step(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """n-step reward and discount of the transitions at idx, and the index whose next obs ends them."""
        reward, discount, end = self.reward[idx].astype(np.float32), self.discount[idx].astype(np.float32), idx.copy()
        for _ in range(self.n_step - 1):
            nxt, ok = self._successor(end)
            ok &= discount > 0
            if not ok.any():
                break
            reward[ok] += discount[ok] * self.reward[nxt[ok]]
            discount[ok] *= self.discount[nxt[ok]]
            end[ok] = nxt[ok]
        return reward, discount, end

    def __len__(self) -> int:
        return self.capacity if self.full else self.pos

    def state_dict(self) -> dict[str, np.ndarray]:
        """Filled part of every array plus the write position, for --save-pool."""
        n = len(self)
        out = {k: v[:n] for k, v in self._arrays().items()}
        out["_meta"] = np.array([self.pos, int(self.full)], dtype=np.int64)
        return out

    def load_state_dict(self, data: dict[str, np.ndarray]) -> None:
        missing = sorted(set(self._arrays()) - set(data))
        if missing:
            raise ValueError(f"saved pool lacks arrays {missing} (saved by an older version of this pool?); "
                             "resume without --save-pool to refill it")
        self.pos, full = (int(x) for x in data["_meta"])
        self.full = bool(full)
        for k, v in self._arrays().items():
            if data[k].shape[1:] != v.shape[1:] or len(data[k]) > self.capacity:
                raise ValueError(f"saved pool array {k!r} has shape {data[k].shape}, this pool holds {v.shape}")
            v[: len(data[k])] = data[k]


class StatePool(_Pool):
    """obs and next_obs stored side by side (an 18-float state is cheaper to copy than to index), plus
    each row's link to its stream's next row for n-step returns (`stamp` detects an overwritten one)."""

    def __init__(self, obs_shapes, obs_dtypes, act_dim, capacity=800_000, device="cpu", seed=None, n_step=1) -> None:
        super().__init__(obs_shapes, obs_dtypes, act_dim, capacity, device, seed, n_step)
        check_fits(capacity, 2 * self.obs_bytes() + 4 * (act_dim + 2) + 24, "state pool")
        self.obs, self.next_obs = self._alloc_obs(), self._alloc_obs()
        self.action = np.empty((capacity, act_dim), np.float32)
        self.reward = np.empty(capacity, np.float32)
        self.discount = np.empty(capacity, np.float32)
        self.next_row = np.full(capacity, -1, np.int64)  # -1: no successor (yet, or ever)
        self.next_stamp = np.full(capacity, -1, np.int64)
        self.stamp = np.full(capacity, -1, np.int64)
        self.writes = 0
        self.current: dict[int, tuple[int, int]] = {}  # stream -> (row, stamp) of its latest transition

    def _arrays(self) -> dict[str, np.ndarray]:
        return {**{f"obs/{k}": v for k, v in self.obs.items()}, **{f"next_obs/{k}": v for k, v in self.next_obs.items()},
                "action": self.action, "reward": self.reward, "discount": self.discount, "next_row": self.next_row,
                "next_stamp": self.next_stamp, "stamp": self.stamp}

    def add(self, obs: Obs, action: np.ndarray, reward: np.ndarray, next_obs: Obs, discount: np.ndarray,
            last: np.ndarray, stream: np.ndarray) -> None:
        i = (self.pos + np.arange(len(action))) % self.capacity
        for k in self.obs:
            self.obs[k][i] = obs[k]
            self.next_obs[k][i] = next_obs[k]
        self.action[i], self.reward[i], self.discount[i] = action, reward, discount
        self.stamp[i] = self.writes + np.arange(len(i))
        self.writes += len(i)
        self.next_row[i] = -1
        for row, s, end in zip(i.tolist(), np.asarray(stream).tolist(), np.asarray(last).tolist()):
            prev = self.current.pop(s, None)
            if prev is not None and self.stamp[prev[0]] == prev[1]:
                self.next_row[prev[0]], self.next_stamp[prev[0]] = row, self.stamp[row]
            if not end:
                self.current[s] = (row, int(self.stamp[row]))
        self.full = self.full or self.pos + len(action) >= self.capacity
        self.pos = (self.pos + len(action)) % self.capacity

    def _successor(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nxt = self.next_row[idx]
        ok = nxt >= 0
        ok[ok] = self.stamp[nxt[ok]] == self.next_stamp[idx[ok]]
        return nxt, ok

    def sample(self, batch_size: int) -> Batch:
        idx = self.rng.integers(0, len(self), batch_size)
        reward, discount, end = self._n_step(idx)
        return Batch(self._obs_tensors(self.obs, idx), self._tensor(self.action[idx]), self._tensor(reward),
                     self._obs_tensors(self.next_obs, end), self._tensor(discount))

    def load_state_dict(self, data: dict[str, np.ndarray]) -> None:
        super().load_state_dict(data)
        self.writes = int(self.stamp[: len(self)].max()) + 1 if len(self) else 0
        self.current.clear()


class FramePool(_Pool):
    """Each slot holds one frame and, once the stream has acted from it, that transition's action,
    reward, discount and the slot index of its next frame.

    - A stream's first frame is written on its first `add`; every `add` then writes only next_obs.
    - An episode's final next-frame occupies a slot whose `valid` flag stays 0: it is a next
      observation, never itself a transition (nothing was done from it).
    - Wrap-around: every write bumps a global counter kept per slot (`stamp`). A transition
      remembers the stamp its next frame had; if that slot was overwritten since, the stamps differ
      and the transition is no longer sampled.
    """

    def __init__(self, obs_shapes, obs_dtypes, act_dim, capacity=200_000, device="cpu", seed=None, n_step=1) -> None:
        super().__init__(obs_shapes, obs_dtypes, act_dim, capacity, device, seed, n_step)
        check_fits(capacity, self.obs_bytes() + 4 * (act_dim + 2) + 8 + 8 + 8 + 1, "pixel pool")
        self.frames = self._alloc_obs()
        self.action = np.empty((capacity, act_dim), np.float32)
        self.reward = np.empty(capacity, np.float32)
        self.discount = np.empty(capacity, np.float32)
        self.next_idx = np.empty(capacity, np.int64)
        self.next_stamp = np.empty(capacity, np.int64)
        self.stamp = np.full(capacity, -1, np.int64)  # -1: never written (np.full touches only 8 B/slot)
        self.valid = np.zeros(capacity, np.bool_)
        self.writes = 0
        self.current: dict[int, tuple[int, int]] = {}  # stream -> (slot, stamp) of the frame it acts from next

    def _arrays(self) -> dict[str, np.ndarray]:
        return {**{f"frames/{k}": v for k, v in self.frames.items()}, "action": self.action, "reward": self.reward,
                "discount": self.discount, "next_idx": self.next_idx, "next_stamp": self.next_stamp, "stamp": self.stamp,
                "valid": self.valid}

    def _write_frame(self, obs: Obs, row: int) -> int:
        i = self.pos
        for k in self.frames:
            self.frames[k][i] = obs[k][row]
        self.valid[i] = False  # whatever transition lived here is gone
        self.stamp[i] = self.writes
        self.writes += 1
        self.pos = (self.pos + 1) % self.capacity
        self.full = self.full or self.pos == 0
        return i

    def add(self, obs: Obs, action: np.ndarray, reward: np.ndarray, next_obs: Obs, discount: np.ndarray,
            last: np.ndarray, stream: np.ndarray) -> None:
        for row, s in enumerate(np.asarray(stream).tolist()):
            cur, stamp = self.current.get(s, (-1, -1))
            if cur < 0 or self.stamp[cur] != stamp:  # new episode, or its frame was overwritten meanwhile
                cur = self._write_frame(obs, row)
            nxt = self._write_frame(next_obs, row)
            self.action[cur], self.reward[cur], self.discount[cur] = action[row], reward[row], discount[row]
            self.next_idx[cur], self.next_stamp[cur] = nxt, self.stamp[nxt]
            self.valid[cur] = True
            if last[row]:
                self.current.pop(s, None)
            else:
                self.current[s] = (nxt, int(self.stamp[nxt]))

    def sampleable(self, idx: np.ndarray) -> np.ndarray:
        ok = self.valid[idx]  # fancy indexing copies
        linked = idx[ok]  # next_idx of an invalid slot is uninitialised memory: look only at valid ones
        ok[ok] = self.stamp[self.next_idx[linked]] == self.next_stamp[linked]
        return ok

    def _successor(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # The next transition lives in the next frame's slot, once the stream has acted from that frame.
        nxt = self.next_idx[idx]
        ok = self.valid[nxt] & (self.stamp[nxt] == self.next_stamp[idx])
        return nxt, ok

    def num_transitions(self) -> int:
        n = len(self)
        return int(self.sampleable(np.arange(n)).sum()) if n else 0

    def sample(self, batch_size: int) -> Batch:
        n = len(self)
        idx = self.rng.integers(0, n, batch_size)
        bad = ~self.sampleable(idx)
        for _ in range(100):  # rejection sampling: almost every slot is a transition (1 in ~episode length is not)
            if not bad.any():
                break
            idx[bad] = self.rng.integers(0, n, int(bad.sum()))
            bad = ~self.sampleable(idx)
        if bad.any():
            raise RuntimeError("the pool holds no sampleable transition yet")
        reward, discount, end = self._n_step(idx)
        return Batch(self._obs_tensors(self.frames, idx), self._tensor(self.action[idx]), self._tensor(reward),
                     self._obs_tensors(self.frames, self.next_idx[end]), self._tensor(discount))

    def load_state_dict(self, data: dict[str, np.ndarray]) -> None:
        super().load_state_dict(data)
        self.writes = int(self.stamp[: len(self)].max()) + 1 if len(self) else 0
        self.current.clear()


def make_pool(obs_space, act_space, capacity: int, device="cpu", seed: int | None = None,
              n_step: int = 1) -> StatePool | FramePool:
    """Pick the pool from the env's joint observation space (Dict of (N, ...) boxes): frames -> FramePool."""
    shapes = {k: tuple(s.shape[1:]) for k, s in obs_space.spaces.items()}
    dtypes = {k: s.dtype for k, s in obs_space.spaces.items()}
    cls = FramePool if "gray" in shapes else StatePool
    return cls(shapes, dtypes, int(act_space.shape[-1]), capacity, device, seed, n_step)
