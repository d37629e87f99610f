"""The PPO rollout buffer: ONE buffer that every drone (of every env) writes its own transitions to.

Layout is (T, S): T env steps by S streams, a stream being one drone in one env (S = num_envs x N).
Keeping the stream axis explicit is what keeps the drones apart in GAE: they act in lockstep, so a
flat list would interleave them in time, while column s of every array is drone s's own sequence.

Per row (t, s): the observation the drone acted from, the pre-tanh Gaussian sample `u` (the executed
action is tanh(u)), its log-prob, the value estimate, the reward, and three flags:
- `valid`: the drone acted (a crashed drone writes nothing after its crash, and the reset step of a
  NEXT_STEP-autoreset vector env is no transition either);
- `terminated`: true terminal for this drone (its crash): nothing to bootstrap;
- `truncated`: the episode ended otherwise (max_steps, or the round-up, which bootstraps as in the
  off-policy pool); the target bootstraps from `bootstrap[t, s]` = V(final obs).
`bootstrap` also holds V(next obs) of the rollout's last row, whose successor is not in the buffer.
"""

from __future__ import annotations

import numpy as np
import torch


def gae(reward: np.ndarray, value: np.ndarray, bootstrap: np.ndarray, terminated: np.ndarray,
        truncated: np.ndarray, valid: np.ndarray, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimation over (T, S) arrays, every column on its own.

    The successor value of row t is value[t + 1] of the same column, except at a truncation or on the
    last row, where it is bootstrap[t]; a terminal multiplies it by zero. The GAE carry is cut at every
    episode end (terminal or truncation) and at rows without a transition. Returns (advantages,
    returns), both zero where not valid.
    """
    T = reward.shape[0]
    term = terminated.astype(np.float64)
    ended = (terminated | truncated).astype(np.float64)
    adv = np.zeros(reward.shape, np.float64)
    carry = np.zeros(reward.shape[1:], np.float64)
    for t in reversed(range(T)):
        if t == T - 1:
            next_value = bootstrap[t]
        else:
            next_value = np.where(truncated[t], bootstrap[t], value[t + 1])
        delta = reward[t] + gamma * (1.0 - term[t]) * next_value - value[t]
        carry = delta + gamma * lam * (1.0 - ended[t]) * carry
        carry = np.where(valid[t], carry, 0.0)
        adv[t] = carry
    ret = np.where(valid, adv + value, 0.0)
    return adv, ret


class Rollout:
    """Fixed-size (steps, streams) storage; `add` one row per env step, `compute` once full."""

    def __init__(self, steps: int, streams: int, obs_shapes: dict[str, tuple[int, ...]],
                 obs_dtypes: dict[str, np.dtype], act_dim: int) -> None:
        if steps < 1 or streams < 1:
            raise ValueError(f"rollout steps={steps!r} and streams={streams!r} must be positive integers")
        self.steps, self.streams, self.act_dim = steps, streams, act_dim
        shape = (steps, streams)
        # zeros, not empty: invalid rows are read (then masked) by gae, so they must hold finite numbers.
        self.obs = {k: np.zeros((*shape, *s), dtype=obs_dtypes[k]) for k, s in obs_shapes.items()}
        self.pre_tanh = np.zeros((*shape, act_dim), np.float32)
        self.logp = np.zeros(shape, np.float32)
        self.value = np.zeros(shape, np.float32)
        self.reward = np.zeros(shape, np.float32)
        self.bootstrap = np.zeros(shape, np.float32)
        self.terminated = np.zeros(shape, bool)
        self.truncated = np.zeros(shape, bool)
        self.valid = np.zeros(shape, bool)
        self.pos = 0

    @property
    def full(self) -> bool:
        return self.pos == self.steps

    def clear(self) -> None:
        self.pos = 0
        self.bootstrap[:] = 0.0

    def add(self, obs: dict[str, np.ndarray], pre_tanh: np.ndarray, logp: np.ndarray, value: np.ndarray,
            reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, valid: np.ndarray) -> int:
        """Write one env step: every argument has one row per stream. Returns the row index."""
        if self.full:
            raise RuntimeError(f"rollout is full ({self.steps} steps); update and clear() it first")
        t = self.pos
        for k, store in self.obs.items():
            store[t] = obs[k]
        self.pre_tanh[t], self.logp[t], self.value[t], self.reward[t] = pre_tanh, logp, value, reward
        valid = np.asarray(valid, bool)
        # Flags only on rows that are transitions, so an invalid row can never cut or bootstrap anything.
        self.terminated[t] = np.asarray(terminated, bool) & valid
        self.truncated[t] = np.asarray(truncated, bool) & valid & ~self.terminated[t]
        self.valid[t] = valid
        self.pos += 1
        return t

    ROWS = ("pre_tanh", "logp", "value", "reward", "bootstrap", "terminated", "truncated", "valid")

    def filled(self) -> dict:
        """Copies of the rows written so far (every row is rewritten before the next update reads it)."""
        n = self.pos
        return {"obs": {k: v[:n].copy() for k, v in self.obs.items()}, **{k: getattr(self, k)[:n].copy() for k in self.ROWS}}

    def refill(self, rows: dict) -> None:
        """Write back what filled() returned, into a rollout of the same shapes."""
        n = len(rows["valid"])
        if n > self.steps or rows["valid"].shape[1:] != (self.streams,):
            raise ValueError(f"a saved rollout of shape {rows['valid'].shape} is not allowed here; this rollout holds "
                             f"({self.steps}, {self.streams})")
        self.clear()
        for k, v in rows["obs"].items():
            self.obs[k][:n] = v
        for k in self.ROWS:
            getattr(self, k)[:n] = rows[k]
        self.pos = n

    def num_transitions(self) -> int:
        return int(self.valid[: self.pos].sum())

    def compute(self, gamma: float, lam: float, reward_scale: float = 1.0,
                device: torch.device | str = "cpu") -> dict:
        """GAE over the filled rows, then flatten the valid transitions into tensors for minibatches.
        Values (and bootstraps) are in scaled-reward units, so the rewards are scaled to match here."""
        n = self.pos
        adv, ret = gae(self.reward[:n] * reward_scale, self.value[:n], self.bootstrap[:n], self.terminated[:n],
                       self.truncated[:n], self.valid[:n], gamma, lam)
        mask = self.valid[:n]

        def flat(x: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(x[:n][mask], device=device)

        return {"obs": {k: flat(v) for k, v in self.obs.items()}, "pre_tanh": flat(self.pre_tanh),
                "logp": flat(self.logp), "value": flat(self.value),
                "advantage": flat(adv.astype(np.float32)), "return": flat(ret.astype(np.float32))}
