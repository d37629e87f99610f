"""swarm_mj: a MuJoCo swarm of quadrotors that avoids obstacles and rounds up a target.

`import swarm_mj` registers the Gymnasium env `swarm_mj/RoundUp-v0`, whose vector entry point steps B
worlds in one process (`gymnasium.make_vec(ENV_ID, num_envs=B, vectorization_mode="vector_entry_point")`);
`swarm_mj.parallel_env(**kw)` is the PettingZoo ParallelEnv over the same keywords.
"""

import gymnasium

from swarm_mj.config import EnvConfig

ENV_ID = "swarm_mj/RoundUp-v0"

if ENV_ID not in gymnasium.registry:
    # max_episode_steps stays None: the env truncates itself at its own max_steps keyword.
    gymnasium.register(id=ENV_ID, entry_point="swarm_mj.envs.roundup:RoundUpEnv",
                       vector_entry_point="swarm_mj.envs.vector:RoundUpVectorEnv")


def parallel_env(**kwargs):
    """The PettingZoo ParallelEnv over the joint env; same keywords as `swarm_mj/RoundUp-v0`."""
    from swarm_mj.envs.parallel import RoundUpParallelEnv

    return RoundUpParallelEnv(**kwargs)


__all__ = ["ENV_ID", "EnvConfig", "parallel_env"]
