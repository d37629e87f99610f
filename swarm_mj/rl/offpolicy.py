"""One off-policy actor-critic core; SAC and DDPG are settings of it (paper Tables 2 and 3).

SAC: tanh-squashed Gaussian actor, twin critic (min of the two), automatic temperature.
DDPG: deterministic tanh actor with Gaussian exploration noise, one critic, a target actor.
Both: Polyak-averaged target critic, one shared actor/critic for every drone (parameter sharing).

Pixel mode is asymmetric: the actor sees gray+depth+proprio, the critic sees the privileged `state`
(only ever needed in simulation). The learner knows the env only through its spaces: a joint
observation Dict of (N, ...) boxes and a Box(-1, 1, (N, act_dim)) action space.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from swarm_mj.rl.buffer import Batch
from swarm_mj.rl.networks import Actor, Critic, squashed_sample
from swarm_mj.rl.symmetry import mirror_batch

ALGOS = ("sac", "ddpg")


@dataclass(frozen=True)
class OffPolicyConfig:
    algo: str = "sac"
    gamma: float = 0.98
    tau: float = 0.005
    actor_lr: float = 1e-4
    critic_lr: float = 2e-4
    alpha_lr: float = 1e-4
    init_alpha: float = 1.0
    target_entropy: float | None = None  # None: -act_dim (= -2, the paper's value)
    exploration_noise: float = 0.1  # DDPG only
    feature_dim: int = 64  # pixel encoder output
    augment: bool = True  # random-shift the actor's images in updates (pixel mode)
    critic_layer_norm: bool = False  # LayerNorm in the critic's hidden layers (not in the paper)
    mirror: bool = False  # train on random mirror images of each sampled transition (symmetry.py)
    # Pixel mode, not in the paper: a linear head on the actor's features regresses the privileged
    # state (the critic's input), weighted by this in the actor's loss. 0: off (the paper's actor).
    aux_state_weight: float = 0.0

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo={self.algo!r} is not allowed by the off-policy core; choose one of {list(ALGOS)}")
        w = self.aux_state_weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0):
            raise ValueError(f"aux_state_weight={w!r} is not allowed; it must be a finite number >= 0 (0: off)")


def per_agent_shapes(obs_space: gym.spaces.Dict) -> dict[str, tuple[int, ...]]:
    return {k: tuple(s.shape[1:]) for k, s in obs_space.spaces.items()}


def _adam(params, lr: float) -> torch.optim.Adam:
    # Fused Adam (one kernel for all tensors) exists on CPU and CUDA in recent torch; foreach otherwise.
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=lr, foreach=True)


class OffPolicyAgent:
    def __init__(self, obs_space: gym.spaces.Dict, act_space: gym.spaces.Box, cfg: OffPolicyConfig,
                 device: str | torch.device = "cpu") -> None:
        if not (np.all(act_space.low == -1.0) and np.all(act_space.high == 1.0)):
            raise ValueError(f"action space must be Box(-1, 1); got low={act_space.low.min()} high={act_space.high.max()}")
        self.cfg = cfg
        self.device = torch.device(device)
        self.obs_shapes = per_agent_shapes(obs_space)
        self.act_dim = int(act_space.shape[-1])
        self.sac = cfg.algo == "sac"
        dev = self.device

        self.actor = Actor(self.obs_shapes, self.act_dim, stochastic=self.sac, feature_dim=cfg.feature_dim,
                           augment=cfg.augment).to(dev)
        self.critic = Critic(self.obs_shapes["state"][-1], self.act_dim, n_q=2 if self.sac else 1,
                             layer_norm=cfg.critic_layer_norm).to(dev)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_target = None if self.sac else copy.deepcopy(self.actor).requires_grad_(False)
        self.state_head = self._state_head(cfg.aux_state_weight)
        head_params = [] if self.state_head is None else list(self.state_head.parameters())
        self.actor_opt = _adam([*self.actor.parameters(), *head_params], cfg.actor_lr)
        self.critic_opt = _adam(self.critic.parameters(), cfg.critic_lr)
        if self.sac:
            self.log_alpha = torch.tensor(float(np.log(cfg.init_alpha)), device=dev, requires_grad=True)
            self.alpha_opt = _adam([self.log_alpha], cfg.alpha_lr)
            self.target_entropy = -float(self.act_dim) if cfg.target_entropy is None else cfg.target_entropy
        else:
            self.log_alpha, self.alpha_opt = None, None
        self.num_updates = 0

    def _state_head(self, weight: float) -> torch.nn.Linear | None:
        if weight == 0:
            return None
        if not self.actor.pixels:
            raise ValueError(f"aux_state_weight={weight!r} is not allowed with state observations: the actor "
                             "already reads the state (use 0, or obs='pixels')")
        return torch.nn.Linear(self.actor.feature_width, self.obs_shapes["state"][-1]).to(self.device)

    # ---- acting ---------------------------------------------------------------------------------
    def _obs_tensors(self, obs: dict[str, np.ndarray], keys) -> dict[str, torch.Tensor]:
        return {k: torch.as_tensor(np.asarray(obs[k]), device=self.device) for k in keys}

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], eval_mode: bool = False) -> np.ndarray:
        """obs: one row per drone, e.g. state (N, 18). Returns actions (N, act_dim) in [-1, 1]."""
        self.actor.eval()
        mean, log_std = self.actor(self._obs_tensors(obs, self.actor.obs_keys))
        if eval_mode:
            action = torch.tanh(mean)
        elif self.sac:
            action, _ = squashed_sample(mean, log_std)
        else:
            action = (torch.tanh(mean) + self.cfg.exploration_noise * torch.randn_like(mean)).clamp(-1.0, 1.0)
        return action.cpu().numpy()

    # ---- learning -------------------------------------------------------------------------------
    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp()) if self.sac else 0.0

    def _policy(self, actor: Actor, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Action and log-prob (None for the deterministic setting)."""
        return self._squash(*actor(obs))

    def _squash(self, mean: torch.Tensor, log_std: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        if self.sac:
            return squashed_sample(mean, log_std)
        return torch.tanh(mean), None

    def _critic_loss(self, batch: Batch, alpha: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            next_action, next_logp = self._policy(self.actor if self.sac else self.actor_target, batch.next_obs)
            next_q = self.critic_target(batch.next_obs["state"], next_action).min(dim=0).values
            if self.sac:
                next_q = next_q - alpha * next_logp
            # The pool's discount is gamma^(env steps to next_obs), 0 after a crash (see buffer.py).
            target = batch.reward + batch.discount * next_q
        q = self.critic(batch.obs["state"], batch.action)
        # Sum over the ensemble of per-Q MSEs: the twin losses of CleanRL in one expression.
        return F.mse_loss(q, target.expand_as(q), reduction="none").mean(dim=1).sum()

    def update(self, batch: Batch) -> dict[str, float]:
        self.actor.train()
        if self.cfg.mirror:
            batch = mirror_batch(batch)
        alpha = self.log_alpha.detach().exp() if self.sac else torch.zeros((), device=self.device)

        critic_loss = self._critic_loss(batch, alpha)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        # The actor's gradient flows through the critic's input, not into its weights.
        self.critic.requires_grad_(False)
        features = self.actor.features(batch.obs)
        action, logp = self._squash(*self.actor.head(features))
        q = self.critic(batch.obs["state"], action).min(dim=0).values
        actor_loss = (alpha * logp - q).mean() if self.sac else -q.mean()
        metrics = {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item(), "q": q.mean().item()}
        if self.state_head is not None:
            state_loss = self._state_loss(features, batch.obs["state"])
            actor_loss = actor_loss + self.cfg.aux_state_weight * state_loss
            metrics["state_loss"] = state_loss.item()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.critic.requires_grad_(True)

        if self.sac:
            alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
            self.alpha_opt.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_opt.step()
            metrics.update(alpha=self.alpha, alpha_loss=alpha_loss.item(), entropy=-logp.mean().item())

        polyak(self.critic, self.critic_target, self.cfg.tau)
        if self.actor_target is not None:
            polyak(self.actor, self.actor_target, self.cfg.tau)
        self.num_updates += 1
        return metrics

    def _state_loss(self, features: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Squared error of the predicted state, summed over its entries and averaged over the batch: the
        images must carry what the critic knows (obstacles, neighbours in view), so the encoder learns
        it from a dense supervised signal instead of the actor's gradient alone."""
        return (self.state_head(features) - state).pow(2).sum(-1).mean()

    # ---- persistence (tensors, numbers and dicts only: loadable with weights_only=True) -----------
    def state_dict(self) -> dict:
        out = {"config": dataclasses.asdict(self.cfg), "num_updates": self.num_updates,
               "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
               "critic_target": self.critic_target.state_dict(), "actor_opt": self.actor_opt.state_dict(),
               "critic_opt": self.critic_opt.state_dict()}
        if self.sac:
            out.update(log_alpha=self.log_alpha.detach().cpu(), alpha_opt=self.alpha_opt.state_dict())
        if self.actor_target is not None:
            out["actor_target"] = self.actor_target.state_dict()
        if self.state_head is not None:
            out["state_head"] = self.state_head.state_dict()
        return out

    def load_state_dict(self, state: dict) -> None:
        self.num_updates = int(state["num_updates"])
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        if self.sac:
            with torch.no_grad():
                self.log_alpha.copy_(state["log_alpha"])
            self.alpha_opt.load_state_dict(state["alpha_opt"])
        if self.actor_target is not None:
            self.actor_target.load_state_dict(state["actor_target"])
        if self.state_head is not None:
            self.state_head.load_state_dict(state["state_head"])


@torch.no_grad()
def polyak(net: torch.nn.Module, target: torch.nn.Module, tau: float) -> None:
    """target <- (1 - tau) target + tau net, for all parameters at once (foreach kernel)."""
    t_params, params = list(target.parameters()), list(net.parameters())
    torch._foreach_lerp_(t_params, params, tau)
