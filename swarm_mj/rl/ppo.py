"""PPO with one policy and one value function shared by every drone (paper Table 4), CleanRL-style.

Policy: tanh-squashed Gaussian. The actor (swarm_mj.rl.networks.Actor, the paper's MLP or the pixel
CNN) gives the pre-tanh mean; the std is one state-independent parameter per action dim, as in
CleanRL's continuous PPO. The executed action is a = tanh(u), u ~ N(mean, std), so it lies in [-1, 1]
with nothing clipped away, and the stored log-prob is the density of exactly that a (Gaussian term
minus log|d tanh/du|). The buffer keeps u, so the ratio never needs atanh(a) (unstable at |a| -> 1);
the Jacobian term is the same for old and new policy and cancels in the ratio.

Value: an MLP on the privileged `state` (18 -> 128 -> 128 -> 64 -> 32 -> 1, LeakyReLU); in pixel mode
the actor sees gray+depth+proprio and the value still reads `state` (asymmetric actor-critic).

Driving it from a train loop (joint env, or a gymnasium vector env of them), one call pair per step:

    agent = PPOAgent(env.observation_space, env.action_space, PPOConfig())   # single-env spaces
    learner = PPOLearner(agent, num_envs=E)          # E = 1 for a raw env
    obs, info = env.reset(seed=0)
    while training:
        action = learner.act(obs)                    # (N, 2) raw env, (E, N, 2) vector env; in [-1, 1]
        obs, _, terminated, truncated, info = env.step(action)
        metrics = learner.observe(obs, info, terminated, truncated)
        if metrics is not None: log(metrics)         # an update ran: every rollout_steps env steps
        # a raw env is reset here, after observe; a SAME_STEP vector env (swarm_mj.train) resets itself

Each update consumes rollout_steps env steps x (E x N) drone-streams (600 x 5 = 3000 transitions by
default, fewer when drones crash), 10 epochs of ~500-transition minibatches.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from swarm_mj.config import check_positive
from swarm_mj.rl.networks import CRITIC_HIDDEN, LOG_STD_MAX, LOG_STD_MIN, Actor, mlp, tanh_log_abs_det
from swarm_mj.rl.offpolicy import per_agent_shapes
from swarm_mj.rl.rollout import Rollout


@dataclass(frozen=True)
class PPOConfig:
    # Paper Table 4.
    gamma: float = 0.98
    gae_lambda: float = 0.99  # the paper's "attenuation coefficient"
    clip: float = 0.2
    epochs: int = 10  # "update times"
    minibatch_size: int = 500  # "batch size"
    actor_lr: float = 1e-4
    critic_lr: float = 2e-4
    # Not in the paper: CleanRL's defaults unless said otherwise.
    rollout_steps: int = 600  # env steps per update: one full-length episode per env
    vf_coef: float = 0.5  # actor and value nets are separate, so this only weighs the value grad before its clip
    ent_coef: float = 1e-3  # small: the std is learned and the paper's reward already drives exploration
    max_grad_norm: float = 0.5  # per network, so large value gradients never shrink the policy step
    norm_adv: bool = True
    target_kl: float | None = None  # stop an update's epochs early once approx KL exceeds this
    init_log_std: float = 0.0
    # Returns reach ~100 / (1 - 0.98) = 5000 near the target; scaled by 0.01 the value net's targets are
    # O(10), which lr 2e-4 can track. Normalised advantages make the policy step independent of it.
    reward_scale: float = 0.01
    # Added to a drone's reward on its crash step, before reward_scale (swarm_mj.train passes its own
    # knob, so PPO and the off-policy learners store the same shaped reward). 0: the env's reward.
    crash_penalty: float = 0.0
    feature_dim: int = 64  # pixel encoder output

    def __post_init__(self) -> None:
        for name in ("epochs", "minibatch_size", "rollout_steps", "feature_dim"):
            check_positive(name, getattr(self, name), integer=True)
        for name in ("actor_lr", "critic_lr", "clip", "max_grad_norm", "reward_scale"):
            check_positive(name, getattr(self, name))
        for name in ("gamma", "gae_lambda"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed; it must be in (0, 1]")
        for name in ("vf_coef", "ent_coef"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed; it must be >= 0")
        if not (math.isfinite(self.crash_penalty) and self.crash_penalty <= 0):
            raise ValueError(f"crash_penalty={self.crash_penalty!r} is not allowed; it must be a finite number <= 0")
        if self.target_kl is not None and not self.target_kl > 0:
            raise ValueError(f"target_kl={self.target_kl!r} is not allowed; it must be positive or None")


def squashed_log_prob(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log-density of a = tanh(u) under tanh(N(mean, exp(log_std))), summed over action dims."""
    z = (u - mean) * torch.exp(-log_std)
    log_normal = -0.5 * z.pow(2) - log_std - 0.5 * math.log(2.0 * math.pi)
    return (log_normal - tanh_log_abs_det(u)).sum(-1)


def clipped_surrogate(ratio: torch.Tensor, advantage: torch.Tensor, clip: float) -> torch.Tensor:
    """PPO's clipped policy loss (to minimise): -E[min(r A, clip(r, 1 - eps, 1 + eps) A)]."""
    unclipped = ratio * advantage
    clipped = ratio.clamp(1.0 - clip, 1.0 + clip) * advantage
    return -torch.min(unclipped, clipped).mean()


class PPOAgent:
    def __init__(self, obs_space: gym.spaces.Dict, act_space: gym.spaces.Box, cfg: PPOConfig = PPOConfig(),
                 device: str | torch.device = "cpu") -> None:
        if not (np.all(act_space.low == -1.0) and np.all(act_space.high == 1.0)):
            raise ValueError(f"action space must be Box(-1, 1); got low={act_space.low.min()} high={act_space.high.max()}")
        self.cfg = cfg
        self.device = dev = torch.device(device)
        self.obs_shapes = per_agent_shapes(obs_space)
        self.obs_dtypes = {k: s.dtype for k, s in obs_space.spaces.items()}
        self.num_drones = int(act_space.shape[0])
        self.act_dim = int(act_space.shape[-1])
        # No random-shift augmentation: the ratio compares new and old log-probs of the SAME input.
        self.actor = Actor(self.obs_shapes, self.act_dim, stochastic=False, feature_dim=cfg.feature_dim,
                           augment=False).to(dev)
        self.log_std = nn.Parameter(torch.full((self.act_dim,), cfg.init_log_std, device=dev))
        self.critic = nn.Sequential(mlp(self.obs_shapes["state"][-1], CRITIC_HIDDEN), nn.Linear(CRITIC_HIDDEN[-1], 1)).to(dev)
        self.actor_params = [*self.actor.parameters(), self.log_std]
        self.optimizer = torch.optim.Adam([{"params": self.actor_params, "lr": cfg.actor_lr},
                                           {"params": self.critic.parameters(), "lr": cfg.critic_lr}], eps=1e-5)
        self.num_updates = 0

    # ---- acting ---------------------------------------------------------------------------------
    def _tensors(self, obs: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return {k: torch.as_tensor(np.asarray(obs[k]), device=self.device) for k in self.obs_shapes}

    def _dist(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        mean, _ = self.actor(obs)
        return mean, self.log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).expand_as(mean)

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], eval_mode: bool = False) -> np.ndarray:
        """obs: one row per drone, e.g. state (N, 18). Returns actions (N, act_dim) in [-1, 1]."""
        mean, log_std = self._dist(self._tensors(obs))
        u = mean if eval_mode else mean + log_std.exp() * torch.randn_like(mean)
        return torch.tanh(u).cpu().numpy()

    @torch.no_grad()
    def explore(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Sample for collection: (action = tanh(u), u, log-prob of action, value), one row per drone."""
        o = self._tensors(obs)
        mean, log_std = self._dist(o)
        u = mean + log_std.exp() * torch.randn_like(mean)
        logp = squashed_log_prob(u, mean, log_std)
        value = self.critic(o["state"]).squeeze(-1)
        return tuple(x.cpu().numpy() for x in (torch.tanh(u), u, logp, value))

    @torch.no_grad()
    def value(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.critic(torch.as_tensor(np.asarray(obs["state"]), device=self.device)).squeeze(-1).cpu().numpy()

    # ---- learning -------------------------------------------------------------------------------
    def update(self, rollout: Rollout) -> dict[str, float]:
        cfg = self.cfg
        data = rollout.compute(cfg.gamma, cfg.gae_lambda, cfg.reward_scale, self.device)
        n = len(data["logp"])
        if n == 0:
            raise RuntimeError("the rollout holds no transition: every row is invalid")
        adv = data["advantage"]
        if cfg.norm_adv and n > 1:
            # Over the whole rollout, not per minibatch: the minibatch count follows the (varying)
            # number of live-drone transitions, and a small last minibatch would normalise noisily.
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        num_mb = max(1, round(n / cfg.minibatch_size))
        stats: dict[str, list[float]] = {k: [] for k in ("pg_loss", "v_loss", "entropy", "approx_kl", "clipfrac")}
        for _epoch in range(cfg.epochs):
            for idx in torch.tensor_split(torch.randperm(n, device=self.device), num_mb):
                obs = {k: v[idx] for k, v in data["obs"].items()}
                mean, log_std = self._dist(obs)
                log_ratio = squashed_log_prob(data["pre_tanh"][idx], mean, log_std) - data["logp"][idx]
                ratio = log_ratio.exp()
                pg_loss = clipped_surrogate(ratio, adv[idx], cfg.clip)
                v_loss = 0.5 * (self.critic(obs["state"]).squeeze(-1) - data["return"][idx]).pow(2).mean()
                # Entropy of the pre-tanh Gaussian (closed form; the squashed one has none).
                entropy = (log_std + 0.5 * (1.0 + math.log(2.0 * math.pi))).sum(-1).mean()
                loss = pg_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss

                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(self.actor_params, cfg.max_grad_norm)
                nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.max_grad_norm)
                self.optimizer.step()

                with torch.no_grad():  # k3 estimator of KL(old || new): unbiased and >= 0
                    stats["approx_kl"].append(((ratio - 1.0) - log_ratio).mean().item())
                    stats["clipfrac"].append(((ratio - 1.0).abs() > cfg.clip).float().mean().item())
                for k, v in (("pg_loss", pg_loss), ("v_loss", v_loss), ("entropy", entropy)):
                    stats[k].append(v.item())
            if cfg.target_kl is not None and np.mean(stats["approx_kl"][-num_mb:]) > cfg.target_kl:
                break
        self.num_updates += 1
        ret, val = data["return"], data["value"]
        var = ret.var().item() if n > 1 else 0.0
        metrics = {k: float(np.mean(v)) for k, v in stats.items()}
        metrics.update(explained_variance=float("nan") if var == 0 else 1.0 - (ret - val).var().item() / var,
                       std=self.log_std.detach().exp().mean().item(), transitions=float(n),
                       value=val.mean().item(), epochs=float(len(stats["pg_loss"]) // num_mb))
        return metrics

    # ---- persistence (tensors, numbers and dicts only: loadable with weights_only=True) -----------
    def state_dict(self) -> dict:
        return {"config": dataclasses.asdict(self.cfg), "num_updates": self.num_updates,
                "actor": self.actor.state_dict(), "log_std": self.log_std.detach().cpu(),
                "critic": self.critic.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.num_updates = int(state["num_updates"])
        self.actor.load_state_dict(state["actor"])
        with torch.no_grad():
            self.log_std.copy_(state["log_std"])
        self.critic.load_state_dict(state["critic"])
        self.optimizer.load_state_dict(state["optimizer"])


class PPOLearner:
    """Per-step bookkeeping between the env and PPO: which drones act, which transitions are terminal
    or truncated, bootstrap values, and an update whenever the rollout fills.

    Works with one raw joint env (arrays (N, ...); the loop resets it after an episode end) or a
    gymnasium vector env in SAME_STEP autoreset mode, as swarm_mj.train builds it (arrays (E, N, ...);
    an ended env's last obs and info arrive in info["final_obs"] / info["final_info"]). Streams are
    drones of envs, env-major (stream = e * N + i); a crashed drone is inactive until its env's
    episode ends. `in_flight()` is the partly filled rollout and who acts next, for a resumed run.
    """

    def __init__(self, agent: PPOAgent, num_envs: int = 1) -> None:
        self.agent = agent
        self.num_envs, self.n = num_envs, agent.num_drones
        self.streams = num_envs * self.n
        self.rollout = Rollout(agent.cfg.rollout_steps, self.streams, agent.obs_shapes, agent.obs_dtypes, agent.act_dim)
        self.active = np.ones(self.streams, bool)
        self._pending: tuple | None = None

    def _flat(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: np.asarray(obs[k]).reshape(self.streams, *s) for k, s in self.agent.obs_shapes.items()}

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        flat = self._flat(obs)
        action, u, logp, value = self.agent.explore(flat)
        self._pending = (flat, u, logp, value)
        # Same leading dims as the obs: (N, 2) for a raw env, (E, N, 2) for a vector env (E = 1 too).
        return action.reshape(*np.shape(obs["state"])[:-1], self.agent.act_dim)

    def _last_step(self, next_obs: dict, info: dict, ended: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(E, N) rewards, crashed flags and states of the step just taken; for an env that SAME_STEP
        autoreset has already reset, they come from its final info and final obs (when every env
        ended, the top-level info is the reset info and may hold none of these keys)."""
        E, N = self.num_envs, self.n

        def per_env(key: str, dtype) -> np.ndarray:
            out = np.zeros((E, N), dtype) if key not in info else np.array(info[key], dtype).reshape(E, N)
            if "final_info" in info:
                for e in np.flatnonzero(ended):
                    out[e] = info["final_info"][key][e]
            return out

        reward, crashed = per_env("agent_rewards", np.float64), per_env("crashed", bool)
        state = np.array(next_obs["state"], np.float32).reshape(E, N, -1)
        if "final_obs" in info:
            for e in np.flatnonzero(ended):
                state[e] = info["final_obs"][e]["state"]
        return reward.reshape(-1), crashed.reshape(-1), state.reshape(self.streams, -1)

    def observe(self, next_obs: dict[str, np.ndarray], info: dict, terminated, truncated) -> dict[str, float] | None:
        """Record the step that `act` chose; returns update metrics when the rollout filled, else None.
        With a raw env, call it BEFORE reset (next_obs and info must be the episode's last)."""
        if self._pending is None:
            raise RuntimeError("observe() needs a preceding act() for the same step")
        obs, u, logp, value = self._pending
        self._pending = None
        term_env, trunc_env = (np.asarray(x, bool).reshape(self.num_envs) for x in (terminated, truncated))
        reward, crashed, final_state = self._last_step(next_obs, info, term_env | trunc_env)
        valid = self.active
        reward = reward + self.agent.cfg.crash_penalty * crashed  # only valid rows (the crash step) count
        # Only a crash is terminal. A round-up ends the episode but bootstraps like a truncation, as in
        # the off-policy pool: the captured swarm would go on earning +100 a step.
        term = valid & crashed
        trunc = valid & ~term & np.repeat(term_env | trunc_env, self.n)
        t = self.rollout.add(obs, u, logp, value, reward, term, trunc, valid)
        if trunc.any() or self.rollout.full:
            v_next = self.agent.value({"state": final_state})  # V(final obs) at an episode end
            self.rollout.bootstrap[t] = np.where(trunc | self.rollout.full, v_next, 0.0)
        # Who acts next step: survivors, plus every drone of an env whose episode just ended (reset).
        self.active = ~crashed | np.repeat(term_env | trunc_env, self.n)
        if not self.rollout.full:
            return None
        metrics = self.agent.update(self.rollout)
        self.rollout.clear()
        return metrics

    def state_dict(self) -> dict:
        return self.agent.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.agent.load_state_dict(state)

    def in_flight(self) -> dict:
        """Copies of the rollout's filled rows and of who acts next (between two steps nothing is pending)."""
        return {"rollout": self.rollout.filled(), "active": self.active.copy()}

    def load_in_flight(self, state: dict) -> None:
        self.rollout.refill(state["rollout"])
        self.active = np.array(state["active"], bool)
