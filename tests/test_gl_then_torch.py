"""A GL context made before the learner must not crash the learner.

Mesa's llvmpipe loads its LLVM with global symbols; triton's libtriton.so carries an LLVM of its own,
and loaded after Mesa's its static initialisers bind to Mesa's copy and crash the process
(segmentation fault). torch.optim imports torch._dynamo, which imports triton, so with a CUDA torch
wheel any learner built after the cameras' first frame died. Each case runs in a fresh interpreter:
the crash is a signal, not an exception, and the order of imports is the point.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(importlib.util.find_spec("triton") is None,
                                reason="triton is not installed (a CPU-only torch wheel); nothing to clash with")


def run_fresh(code: str) -> subprocess.CompletedProcess:
    env = os.environ | {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=300, env=env)


def test_pixel_env_first_then_sac_update():
    """The README's main job in miniature: pixel env rendered, then a learner built and updated."""
    result = run_fresh("""
        import gymnasium as gym, numpy as np, swarm_mj
        env = gym.make("swarm_mj/RoundUp-v0", observation="pixels", camera_size=(40, 40))
        obs, _ = env.reset(seed=0)
        from swarm_mj.rl.buffer import make_pool
        from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig
        agent = OffPolicyAgent(env.observation_space, env.action_space, OffPolicyConfig())
        pool = make_pool(env.observation_space, env.action_space, 64, "cpu", seed=0)
        for _ in range(8):
            action = env.action_space.sample()
            next_obs, r, term, trunc, info = env.step(action)
            pool.add(obs, action, info["agent_rewards"], next_obs, np.full(5, 0.98, np.float32),
                     np.full(5, term or trunc), np.arange(5))
            obs = next_obs
        metrics = agent.update(pool.sample(4))
        print("updated", sorted(metrics))
    """)
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stderr[-2000:]}"
    assert "updated" in result.stdout


def test_user_gl_context_first_then_torch_optimiser():
    """The env from user code, then the user's own torch learner: the env's first frame, then Adam."""
    result = run_fresh("""
        import gymnasium as gym, swarm_mj
        env = gym.make("swarm_mj/RoundUp-v0", observation="pixels", camera_size=(40, 40))
        env.reset(seed=0)
        import torch
        net = torch.nn.Linear(4, 2)
        opt = torch.optim.Adam(net.parameters())
        net(torch.ones(1, 4)).sum().backward()
        opt.step()
        print("stepped")
    """)
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stderr[-2000:]}"
    assert "stepped" in result.stdout
