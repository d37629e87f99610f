"""Saved configs of runs made before TrainConfig had sections: one flat dict of 58 fields.

Run directories and checkpoints (the shipped policies among them) keep that layout; `nest_flat_config`
turns it into the nested one so they load, resume and evaluate as before. Fields those runs lacked
take the values those runs actually used (they acted every step with one-step targets before
action_repeat and n_step existed).
"""

from __future__ import annotations

import dataclasses

from swarm_mj.config import EnvConfig
from swarm_mj.rl.offpolicy import OffPolicyConfig
from swarm_mj.rl.ppo import PPOConfig

FLAT_DEFAULTS = {"action_repeat": 1, "n_step": 1}
RENAMED_ENV = {"obs": "observation"}
RENAMED_PPO = {"ppo_epochs": "epochs", "clip_coef": "clip", "batch_size": "minibatch_size"}


def _names(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls) if f.init}


def nest_flat_config(flat: dict, defaults: dict = FLAT_DEFAULTS) -> dict:
    """{"obs": "pixels", "actor_lr": 1e-3, ...} -> {"env": {...}, "agent": {...}, "ppo": {...}, ...}.
    A flat field that fed both the off-policy core and PPO (gamma, the learning rates, batch size,
    reward scale, crash penalty, feature width) goes to both sections."""
    flat = defaults | dict(flat)
    env_names, agent_names, ppo_names = _names(EnvConfig), _names(OffPolicyConfig) - {"algo"}, _names(PPOConfig)
    nested: dict = {"env": {}, "agent": {}, "ppo": {}}
    for key, value in flat.items():
        env_key, ppo_key = RENAMED_ENV.get(key, key), RENAMED_PPO.get(key, key)
        homes = [("env", env_key)] * (env_key in env_names) + [("agent", key)] * (key in agent_names) \
            + [("ppo", ppo_key)] * (ppo_key in ppo_names)
        for section, name in homes:
            nested[section][name] = value
        if not homes:
            nested[key] = value  # a run field (total_steps, seed, out, ...) or unknown: from_dict says which
    return nested
