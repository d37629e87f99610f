"""The algorithms of swarm_mj: shared-experience off-policy actor-critic (SAC, DDPG), PPO, their pools and networks."""

from swarm_mj.rl.buffer import Batch, FramePool, StatePool, make_pool
from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig

__all__ = ["Batch", "FramePool", "StatePool", "make_pool", "OffPolicyAgent", "OffPolicyConfig"]
