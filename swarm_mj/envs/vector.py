"""B worlds in one process as a Gymnasium VectorEnv: one MjModel, B MjData, the task over (B, N, ...)
arrays (swarm_mj.envs.batch.RoundUpBatch). It is `swarm_mj/RoundUp-v0`'s vector entry point:

    gymnasium.make_vec("swarm_mj/RoundUp-v0", num_envs=16, vectorization_mode="vector_entry_point",
                       autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP, dynamics="quadrotor")

The physics steps on `physics_threads` threads (default 1: every world on the calling thread; 0: one per
available core), at most one per world. Threads change nothing in what the worlds compute; they pay
where a world-step's physics outweighs waking a thread each substep (many worlds, idle cores).

With `autoreset_mode=AutoresetMode.DISABLED` no world restarts by itself: the caller restarts the ones
it chooses with `reset(seed=..., options={"reset_mask": mask})`, as with SyncVectorEnv, and each
restarted world's episode is the single env's `reset(seed=...)` episode.

Seeds, autoreset and `info` follow SyncVectorEnv over B single envs: world w is seeded with seed + w,
resets on its own generator, and its episodes are the single env's for the same seed, step for step.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from swarm_mj.config import EnvConfig
from swarm_mj.envs.batch import RoundUpBatch

AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)


def with_masks(info: dict, mask: np.ndarray) -> dict:
    """A batched info in SyncVectorEnv's layout: beside each key, `_key` says which worlds hold it."""
    out = {}
    for key, value in info.items():
        out[key] = with_masks(value, mask) if isinstance(value, dict) else value
        out[f"_{key}"] = mask.copy()
    return out


def _only(info: dict, mask: np.ndarray) -> dict:
    """The info of the masked worlds, zeros elsewhere (as SyncVectorEnv's final_info holds it)."""
    out = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _only(value, mask)
        else:
            out[key] = np.where(mask.reshape(-1, *[1] * (value.ndim - 1)), value, np.zeros_like(value))
    return out


class RoundUpVectorEnv(gym.vector.VectorEnv):
    def __init__(self, num_envs: int = 1, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 physics_threads: int = 1, **kwargs):
        if not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} is not allowed; expected a positive integer (worlds)")
        modes = [m.value for m in AUTORESET_MODES]
        mode = autoreset_mode.value if isinstance(autoreset_mode, AutoresetMode) else autoreset_mode
        if mode not in modes:
            raise ValueError(f"autoreset_mode={autoreset_mode!r} is not allowed; choose one of {modes}")
        self.config = cfg = EnvConfig(**kwargs)
        self.num_envs = int(num_envs)
        self.autoreset_mode = AutoresetMode(mode)
        self.batch = RoundUpBatch(cfg, self.num_envs, threads=physics_threads)
        self.single_observation_space = self.batch.observation_space
        self.single_action_space = self.batch.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = cfg.render_mode
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1.0 / cfg.dt)),
                         "autoreset_mode": self.autoreset_mode}
        self._rngs = [seeding.np_random()[0] for _ in range(self.num_envs)]
        self._ended = np.zeros(self.num_envs, bool)
        self._obs: dict | None = None  # the last observation of every world (what a masked reset keeps)
        self._overview = None

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        options = dict(options or {})
        mask = self._reset_mask(options.pop("reset_mask", None))
        seeds = [None if seed is None else seed + w for w in range(self.num_envs)] \
            if seed is None or isinstance(seed, int) else list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"{len(seeds)} seeds given; expected one per world ({self.num_envs}) or a single int")
        worlds = np.flatnonzero(mask)
        for w in worlds:
            if seeds[w] is not None:
                self._rngs[w] = seeding.np_random(seeds[w])[0]
        self._ended[worlds] = False
        obs, info = self.batch.reset(worlds, self._rngs, options or None)
        if len(worlds) < self.num_envs:  # the other worlds keep their last observation; info is the reset ones'
            obs, info = _spread(self._obs, obs, worlds), _spread(None, info, worlds, self.num_envs)
        self._obs = obs
        return obs, with_masks(info, mask)

    def _reset_mask(self, mask) -> np.ndarray:
        """Which worlds a reset restarts: every one, or (Gymnasium's `reset_mask` option) those marked."""
        if mask is None:
            return np.ones(self.num_envs, bool)
        if not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_envs,)
                and mask.any()):
            raise ValueError(f"reset_mask={mask!r} is not allowed; expected a bool numpy array of shape "
                             f"({self.num_envs},) with at least one True")
        if self._obs is None and not mask.all():
            raise ValueError("reset_mask before the first reset is not allowed; reset every world first")
        return mask

    def step(self, actions):
        obs, rewards, terminated, truncated, info = self.batch.step(actions)
        self._obs = obs
        every = np.ones(self.num_envs, bool)
        if self.autoreset_mode == AutoresetMode.DISABLED:  # the caller restarts worlds (reset_mask)
            return obs, rewards, terminated, truncated, with_masks(info, every)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            # Worlds that ended last step return their reset instead; the step they flew is discarded.
            restart = self._ended
            self._ended = terminated | truncated
            if restart.any():
                self._ended &= ~restart
                rewards = np.where(restart, 0.0, rewards)
                terminated, truncated = terminated & ~restart, truncated & ~restart
                obs, info = self._reset_into(obs, info, np.flatnonzero(restart))
            return obs, rewards, terminated, truncated, with_masks(info, every)
        ended = terminated | truncated
        if not ended.any():
            return obs, rewards, terminated, truncated, with_masks(info, every)
        final = np.full(self.num_envs, None, dtype=object)
        for w in np.flatnonzero(ended):
            final[w] = {key: value[w].copy() for key, value in obs.items()}
        final_info = with_masks(_only(info, ended), ended)
        obs, info = self._reset_into(obs, info, np.flatnonzero(ended))
        info = with_masks(info, every)
        info.update({"final_obs": final, "_final_obs": ended.copy(), "final_info": final_info,
                     "_final_info": ended.copy()})
        return obs, rewards, terminated, truncated, info

    def _reset_into(self, obs: dict, info: dict, worlds: np.ndarray) -> tuple[dict, dict]:
        """Reset the listed worlds on their own generators (without options, as SyncVectorEnv's autoreset)
        and write their first obs and info over their rows. The step's arrays are fresh ones (final_obs
        and final_info hold copies), so they are written in place."""
        new_obs, new_info = self.batch.reset(worlds, self._rngs)
        _write_rows(obs, new_obs, worlds)
        _write_rows(info, new_info, worlds)
        return obs, info

    def get_state(self) -> dict:
        """Every world's state (RoundUpBatch.get_state), generator and last observation, and which worlds
        a NEXT_STEP autoreset restarts next: a vector env of the same keywords given it by set_state()
        flies on exactly as this one would."""
        if self._obs is None:
            raise RuntimeError("get_state() before the first reset() is not allowed: there is no episode yet")
        return {"batch": self.batch.get_state(), "rngs": [r.bit_generator.state for r in self._rngs],
                "ended": self._ended.copy(), "obs": {k: v.copy() for k, v in self._obs.items()}}

    def set_state(self, state: dict) -> None:
        if len(state["rngs"]) != self.num_envs:
            raise ValueError(f"a saved state of {len(state['rngs'])} worlds is not allowed here; this env has "
                             f"{self.num_envs}")
        self.batch.set_state(state["batch"])
        for rng, saved in zip(self._rngs, state["rngs"]):
            rng.bit_generator.state = saved
        self._ended = np.array(state["ended"], bool)
        self._obs = {k: np.array(v) for k, v in state["obs"].items()}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._overview is None:
            from swarm_mj.sim.cameras import OverviewRenderer

            self._overview = OverviewRenderer(self.batch.sim.model)
        return tuple(self._overview.render(data) for data in self.batch.sim.worlds.datas)

    def close_extras(self, **kwargs):
        self.batch.close()
        if self._overview is not None:
            self._overview.close()
        self._overview = None


def _spread(base: dict | None, rows: dict, worlds: np.ndarray, num_worlds: int = 0) -> dict:
    """`rows` (of the listed worlds) written over a copy of `base`, or over zeros of num_worlds rows."""
    out = {}
    for key, value in rows.items():
        if isinstance(value, dict):
            out[key] = _spread(None if base is None else base[key], value, worlds, num_worlds)
        else:
            out[key] = base[key].copy() if base is not None else np.zeros((num_worlds, *value.shape[1:]), value.dtype)
            out[key][worlds] = value
    return out


def _write_rows(batched: dict, rows: dict, worlds: np.ndarray) -> None:
    for key, value in batched.items():
        if isinstance(value, dict):
            _write_rows(value, rows[key], worlds)
        else:
            value[worlds] = rows[key]
