"""Test shorthand: TrainConfig from one flat set of keywords, each sent to the section that declares it.

`flat_config(obs="state", actor_lr=1e-3, total_steps=100)` is TrainConfig(env=EnvConfig(observation=
"state"), agent=OffPolicyConfig(actor_lr=1e-3), total_steps=100); a keyword both the off-policy core and
PPO declare (gamma, the learning rates, ...) goes to both, as in the flat layout of older runs.
"""

from swarm_mj.training.legacy import nest_flat_config
from swarm_mj.training.train_config import TrainConfig


def flat_config(**kw) -> TrainConfig:
    return TrainConfig.from_dict(nest_flat_config(kw, defaults={}))
