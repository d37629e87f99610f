"""Versioned, self-describing checkpoints and the evaluation hook `load_policy`.

A checkpoint is a dict of tensors, numbers, strings, lists and dicts only, so it loads with
torch.load(weights_only=True) (no pickled code). It records the format version, the algorithm, the env
keywords, the observation mode, the observation/action space shapes, the train config, the learner
(networks, optimisers, alpha), the counters and the RNG states. Files are written atomically: a temp
file in the same directory, then os.replace, so a crash mid-write never leaves a torn checkpoint.
"""

from __future__ import annotations

import os
import pickle
import random
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

FORMAT_VERSION = 1
REQUIRED = ("format_version", "algo", "env_kwargs", "observation", "obs_shapes", "action_shape", "train_config",
            "agent", "counters")


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, unreadable, of another format version or for other spaces."""


# ---- atomic writes ---------------------------------------------------------------------------------
def atomic_write(path: str | Path, write: Callable[[Path], None]) -> None:
    """Call write(tmp) on a temp file next to `path`, then rename it over `path` (atomic on POSIX)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text))


# ---- RNG state (as tensors and plain numbers, for weights_only loading) -----------------------------
def rng_state(np_rng: np.random.Generator) -> dict:
    version, mt, gauss = random.getstate()
    return {"torch": torch.get_rng_state(), "numpy": np_rng.bit_generator.state,
            "python": {"version": version, "state": list(mt), "gauss": gauss},
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else []}


def set_rng_state(state: dict, np_rng: np.random.Generator) -> None:
    torch.set_rng_state(state["torch"])
    cuda = state.get("cuda", [])  # a run saved on as many GPUs as this machine has
    if cuda and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(cuda)
    np_rng.bit_generator.state = state["numpy"]
    py = state["python"]
    random.setstate((py["version"], tuple(py["state"]), py["gauss"]))


# ---- save / load -----------------------------------------------------------------------------------
def space_shapes(obs_space: gym.spaces.Dict, act_space: gym.spaces.Box) -> tuple[dict[str, list[int]], list[int]]:
    return {k: list(s.shape) for k, s in obs_space.spaces.items()}, list(act_space.shape)


def save_checkpoint(path: str | Path, *, algo: str, env_kwargs: dict, obs_space: gym.spaces.Dict,
                    act_space: gym.spaces.Box, train_config: dict, agent: dict, counters: dict,
                    rng: dict | None = None, obs_dtypes: dict[str, str] | None = None) -> None:
    obs_shapes, action_shape = space_shapes(obs_space, act_space)
    payload = {"format_version": FORMAT_VERSION, "algo": algo, "env_kwargs": env_kwargs,
               "observation": env_kwargs.get("observation", "state"), "dynamics": env_kwargs.get("dynamics", ""),
               "obs_shapes": obs_shapes, "obs_dtypes": {k: str(s.dtype) for k, s in obs_space.spaces.items()},
               "action_shape": action_shape, "train_config": train_config, "agent": agent,
               "counters": counters, "rng": rng or {}}
    atomic_write(path, lambda tmp: torch.save(payload, tmp))


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read and validate a checkpoint file; every failure is a one-line CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except (pickle.UnpicklingError, zipfile.BadZipFile, RuntimeError, EOFError, ValueError, OSError) as err:
        # The exception's class says enough; torch's own text would advise loading with weights_only=False.
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file ({type(err).__name__})") from err
    if not isinstance(ckpt, dict) or "format_version" not in ckpt:
        raise CheckpointError(f"checkpoint {path} is not a swarm_mj checkpoint (no format_version)")
    if ckpt["format_version"] != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {path} has format version {ckpt['format_version']}; "
                              f"this code reads version {FORMAT_VERSION}")
    missing = [k for k in REQUIRED if k not in ckpt]
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks fields {missing}")
    return ckpt


def check_compatible(ckpt: dict, obs_space: gym.spaces.Dict, act_space: gym.spaces.Box, algo: str,
                     where: str = "checkpoint") -> None:
    """Refuse to load a learner into an env with other spaces (or another algorithm)."""
    obs_shapes, action_shape = space_shapes(obs_space, act_space)
    if ckpt["algo"] != algo:
        raise CheckpointError(f"{where} was trained with algo={ckpt['algo']!r}, not {algo!r}")
    if ckpt["obs_shapes"] != obs_shapes or ckpt["action_shape"] != action_shape:
        raise CheckpointError(f"{where} spaces do not match the env: checkpoint obs {ckpt['obs_shapes']} action "
                              f"{ckpt['action_shape']}, env obs {obs_shapes} action {action_shape}")


def load_actor(agent, ckpt: dict, obs_space: gym.spaces.Dict, where: str, widen: bool = False) -> None:
    """Load a checkpoint's actor into `agent`; refused, naming `where`, unless it read the same observations
    per drone. The swarm's size may differ (the actor is one drone's), so a student of a mix of up to 8
    drones can go on flying 5. With `widen`, the actor's vector input (`state`, or a pixel actor's `proprio`)
    may have grown by entries appended at its end (EnvConfig.mission_slots): the first layer's weights
    for them start at 0, so the widened actor acts exactly as the checkpoint's did until it learns them."""
    from swarm_mj.rl.offpolicy import per_agent_shapes

    theirs = {k: list(s[1:]) for k, s in ckpt["obs_shapes"].items()}
    ours = {k: list(s) for k, s in per_agent_shapes(obs_space).items()}
    weights = ckpt["agent"]["actor"]
    if widen and theirs != ours:
        weights = _widened(weights, theirs, ours, agent.actor.vector_key, agent.actor.obs_keys, where)
    elif theirs != ours:
        raise CheckpointError(f"{where}: its observation shapes per drone {theirs} are not this env's {ours}")
    _load_weights(agent.actor, weights)


def _widened(weights: dict, theirs: dict, ours: dict, key: str, read: tuple[str, ...], where: str) -> dict:
    """The actor's weights with zero columns in its first layer for the entries `ours[key]` has beyond `theirs`.
    Only what the actor reads (`read`) must otherwise match: a pixel actor's critic-only `state` may grow too."""
    others_match = all(theirs.get(k) == ours.get(k) for k in read if k != key)
    if key not in theirs or not others_match or theirs[key][:-1] != ours[key][:-1] or theirs[key][-1] > ours[key][-1]:
        raise CheckpointError(f"{where}: its observation shapes per drone {theirs} are not this env's {ours}, nor "
                              f"this env's with entries appended to {key!r} alone")
    first = weights["trunk.0.weight"]
    extra = first.new_zeros(first.shape[0], ours[key][-1] - theirs[key][-1])
    return {**weights, "trunk.0.weight": torch.cat([first, extra], dim=1)}


def spaces_from(ckpt: dict) -> tuple[gym.spaces.Dict, gym.spaces.Box]:
    """Rebuild the spaces a checkpoint was trained on (bounds do not matter to the actor)."""
    def box(shape: list[int], dtype: str) -> gym.spaces.Box:
        if dtype == "uint8":
            return gym.spaces.Box(0, 255, tuple(shape), np.uint8)
        return gym.spaces.Box(-np.inf, np.inf, tuple(shape), np.dtype(dtype))

    dtypes = ckpt.get("obs_dtypes", {})
    obs_space = gym.spaces.Dict({k: box(s, dtypes.get(k, "float32")) for k, s in ckpt["obs_shapes"].items()})
    return obs_space, gym.spaces.Box(-1.0, 1.0, tuple(ckpt["action_shape"]), np.float32)


# ---- evaluation hook -------------------------------------------------------------------------------
class ActionHold:
    """A policy's `act` that decides every `repeat` calls and repeats its action in between: the
    evaluation side of TrainConfig.action_repeat. `reset()` at each episode start."""

    def __init__(self, act: Callable[..., np.ndarray], repeat: int) -> None:
        self._act, self.repeat = act, repeat
        self._held: np.ndarray | None = None
        self._age = 0

    def reset(self) -> None:
        self._held = None

    def __call__(self, obs: dict[str, np.ndarray], eval_mode: bool = True) -> np.ndarray:
        if self._held is None or self._age >= self.repeat:
            self._held, self._age = np.asarray(self._act(obs, eval_mode=eval_mode)), 0
        self._age += 1
        return self._held.copy()


class Policy:
    """A trained swarm policy: joint env observation dict in, (N, act_dim) actions in [-1, 1] out.

    It decides every `action_repeat` calls, as it did in training, and repeats its action in between;
    call `reset()` at each episode start (the evaluator does)."""

    def __init__(self, ckpt: dict, device: str | torch.device = "cpu") -> None:
        self.algo: str = ckpt["algo"]
        self.env_kwargs: dict = dict(ckpt["env_kwargs"])
        self.observation: str = ckpt["observation"]
        self.dynamics: str = ckpt.get("dynamics") or self.env_kwargs.get("dynamics", "")
        self.counters: dict = dict(ckpt["counters"])
        from swarm_mj.training.train_config import saved_action_repeat  # the config imports the learners

        self._hold = ActionHold(build_policy(ckpt, torch.device(device)).act, saved_action_repeat(ckpt["train_config"]))

    def reset(self) -> None:
        self._hold.reset()

    @property
    def action_repeat(self) -> int:
        """The calls each decision is held for: its training's, unless set_action_repeat changed it."""
        return self._hold.repeat

    def set_action_repeat(self, repeat: int) -> None:
        """Decide every `repeat` calls from the next decision on: a deployment's choice (evaluate.py
        --action-repeat); the checkpoint keeps its training's."""
        self._hold.repeat = repeat

    def act(self, obs: dict[str, np.ndarray], eval_mode: bool = True) -> np.ndarray:
        return self._hold(obs, eval_mode=eval_mode)


def build_policy(ckpt: dict, device: torch.device):
    """The acting part of a checkpoint's learner. An --pool independent checkpoint holds one learner per
    drone (agent["drones"]): each is rebuilt for a one-drone swarm and gets its drone's row."""
    builder = _POLICY_BUILDERS.get(ckpt["algo"])
    if builder is None:
        raise CheckpointError(f"no policy loader for algo={ckpt['algo']!r}; known: {sorted(_POLICY_BUILDERS)}")
    if "drones" not in ckpt["agent"]:
        return builder(ckpt, device)
    from swarm_mj.training.independent import RowRouter

    drones = ckpt["agent"]["drones"]
    if len(drones) != ckpt["action_shape"][0]:
        raise CheckpointError(f"checkpoint holds {len(drones)} per-drone learners for {ckpt['action_shape'][0]} drones")
    one = {"obs_shapes": {k: [1, *s[1:]] for k, s in ckpt["obs_shapes"].items()},
           "action_shape": [1, *ckpt["action_shape"][1:]]}
    return RowRouter([builder(ckpt | one | {"agent": state}, device) for state in drones])


def _load_weights(module: torch.nn.Module, state: dict) -> None:
    try:
        module.load_state_dict(state)
    except RuntimeError as err:
        raise CheckpointError(f"actor weights do not fit the recorded spaces: {str(err).splitlines()[0]}") from err


def _offpolicy_learner(ckpt: dict, device: torch.device):
    from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig

    obs_space, act_space = spaces_from(ckpt)
    agent = OffPolicyAgent(obs_space, act_space, OffPolicyConfig(**ckpt["agent"]["config"]), device)
    _load_weights(agent.actor, ckpt["agent"]["actor"])
    agent.actor.eval()
    return agent


def _ppo_learner(ckpt: dict, device: torch.device):
    from swarm_mj.rl.ppo import PPOAgent, PPOConfig

    obs_space, act_space = spaces_from(ckpt)
    agent = PPOAgent(obs_space, act_space, PPOConfig(**ckpt["agent"]["config"]), device)
    _load_weights(agent.actor, ckpt["agent"]["actor"])
    with torch.no_grad():
        agent.log_std.copy_(ckpt["agent"]["log_std"])
    agent.actor.eval()
    return agent


# One entry per algorithm family.
_POLICY_BUILDERS: dict[str, Callable[[dict, torch.device], Any]] = {"sac": _offpolicy_learner,
                                                                     "ddpg": _offpolicy_learner, "ppo": _ppo_learner}


def resolve_checkpoint(path: str | Path) -> Path:
    """A .pt file as given; a run directory -> DIR/policy.pt, else DIR/checkpoints/latest.pt."""
    path = Path(path)
    if path.is_dir():
        for candidate in (path / "policy.pt", path / "checkpoints" / "latest.pt"):
            if candidate.is_file():
                return candidate
        raise CheckpointError(f"run directory {path} holds neither policy.pt nor checkpoints/latest.pt")
    return path


def load_policy(path: str | Path, device: str = "cpu") -> Policy:
    return Policy(load_checkpoint(resolve_checkpoint(path), map_location=device), device)
