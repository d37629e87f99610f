from swarm_mj.envs.parallel import RoundUpParallelEnv
from swarm_mj.envs.roundup import RoundUpEnv

__all__ = ["RoundUpEnv", "RoundUpParallelEnv"]
