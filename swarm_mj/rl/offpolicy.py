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
from typing import Annotated

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
import tyro

from swarm_mj.config import check_positive
from swarm_mj.rl.buffer import Batch
from swarm_mj.rl.networks import ENCODER_CHANNELS, Actor, Critic, squashed_sample
from swarm_mj.rl.symmetry import mirror_batch

ALGOS = ("sac", "ddpg")
# The learner's term weights (OffPolicyConfig), in the order decisions.learner_terms takes them.
TERM_WEIGHTS = ("avoid_weight", "formation_weight", "encircle_weight", "ring_weight")


@dataclass(frozen=True)
class OffPolicyConfig:
    """SAC or DDPG: the networks' learning rates and targets, and the schedule that feeds them (paper
    Tables 2 and 3 by default). Fields marked "not in the paper" were chosen from measured runs
    (BENCHMARKS.md); each says why."""

    # Chosen by TrainConfig.algo (sac or ddpg); not a flag of its own.
    algo: Annotated[str, tyro.conf.Suppress] = "sac"
    gamma: float = 0.98  # discount per env step
    tau: float = 0.005  # Polyak rate of the target networks
    actor_lr: float = 1e-4
    critic_lr: float = 2e-4
    alpha_lr: float = 1e-4  # SAC's temperature
    init_alpha: float = 1.0
    target_entropy: float | None = None  # None: -act_dim (= -2, the paper's value)
    exploration_noise: float = 0.1  # DDPG only: Gaussian noise on the deterministic action
    batch_size: int = 500
    pool_size: int | None = None
    """transitions the shared experience pool holds; None: 800,000 (state, the paper's) or 200,000
    (pixels: 200k x 8.3 KB = 1.7 GB at 64 x 64, where the paper's 800k would need 6.7 GB)."""
    learning_starts: int = 10_000  # transitions in the pool before the first update (uniform random actions until then)
    updates_per_step: float = 0.25
    """gradient updates per env step (fractions accumulate); 0.25 with action_repeat 4 is one update per
    decision. Measured: 1.0 (four per decision) learned no faster per env step, at 4x the time."""
    reward_scale: float = 0.1
    """scales what the learner stores, never the env's reward (not in the paper): Q near 500 instead of
    5,000 at the paper's +100 a step; 0.01 drowned the shaping terms (crashes stayed at 4.4 an episode)."""
    crash_penalty: float = -10_000.0
    """added on a drone's crash step, which is terminal for it (not in the paper). It must outweigh what
    rushing in earns: inside the ring a drone earns +100 a step, 5,000-10,000 ahead; at -1,000 the swarm
    reached the ring and crashed 3.6 times an episode, at -10,000 0.5-1 times and began to round up."""
    avoid_weight: float = 1.0
    """what the learner stores of the paper's obstacle term, eq. (15) (not in the paper; 1: as the env pays it)"""
    formation_weight: float = 1.0
    """what the learner stores of the paper's formation term, eq. (16) (not in the paper; 1: as the env pays it)"""
    encircle_weight: float = 0.0
    """not in the paper: each drone within 4 m of the target stores -encircle_weight x how far its nearest
    neighbour's bearing, seen from the target, is short of an even ring's 360/N degrees (0 at or beyond
    it, 1 on the same bearing), so arriving from one side costs and surrounding does not; 0: off"""
    encircle_radius: float = 4.0
    """m from the target within which encircle_weight counts bearings (not in the paper). At 4 m a late
    drone finds the ring's bearings taken and waits outside, where it loses less; at the paper's 2 m
    capture radius only drones already earning its +100 count, so an encircle_weight below 100 never
    makes staying out pay"""
    ring_weight: float = 0.0
    """not in the paper: each drone nearer the target than 1.7 m stores -ring_weight x how far inside
    it is, as a fraction of 1.7 m (an even ring of 5 at 1.7 m spaces neighbours 2.0 m apart), so the
    capture disc's +100 is earned on its rim rather than in a clump at its centre; 0: off"""
    action_repeat: int = 4
    """env steps each decision is held for (not in the paper): 5 Hz decisions over 20 Hz physics, cameras
    and rewards; one transition per decision with the discounted sum of its rewards. One 50 ms step of
    a 2 m/s^2 command moves the velocity by 0.1 m/s, and the critic could not tell actions apart."""
    n_step: int = 3  # decisions summed into each critic target before bootstrapping (not in the paper)
    feature_dim: int = 64  # pixel encoder output width
    encoder_channels: tuple[int, int, int] = ENCODER_CHANNELS
    """output channels of the pixel encoder's three convolutions (8x8 stride 4, 4x4 stride 2, 3x3 stride 1;
    Nature DQN's). Most of a pixel update is these convolutions' arithmetic: 16 32 32 made it 1.7-2.0x faster on
    a 2-core CPU"""
    augment: bool = True  # random-shift the actor's images in updates (pixel mode; DrQ)
    critic_layer_norm: bool = False
    """LayerNorm in the critic's hidden layers (not in the paper; RLPD's guard for many updates per env
    step). Measured: the ring's reward came sooner but crashes rose (3.3 against 1.4 an episode)."""
    mirror: bool = False
    """train on a random one of the 8 mirror images (x, y, diagonals) of each sampled transition (not in
    the paper): the square region, the reward and both dynamics are symmetric under them; camera images
    are flipped left-right for the reflections. With lr 1e-3 it took the state recipe to 100% at 150k."""
    aux_state_weight: float = 0.0
    """pixels (not in the paper): weight of an auxiliary loss in which a linear head on the actor's
    features predicts the privileged state (squared error summed over its entries); 0: off. At 1 the
    ring's camera-only SAC first rounded up at 55k env steps instead of 162k."""

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo={self.algo!r} is not allowed by the off-policy core; choose one of {list(ALGOS)}")
        for name in ("batch_size", "action_repeat", "n_step", "feature_dim"):
            check_positive(name, getattr(self, name), integer=True)
        if not isinstance(self.encoder_channels, tuple | list) or len(self.encoder_channels) != 3 or not all(
                isinstance(c, int) and not isinstance(c, bool) and c > 0 for c in self.encoder_channels):
            raise ValueError(f"encoder_channels={self.encoder_channels!r} is not allowed; "
                             "expected three positive integers (one per convolution)")
        for name in ("actor_lr", "critic_lr", "alpha_lr", "init_alpha", "updates_per_step", "reward_scale"):
            check_positive(name, getattr(self, name))
        if not isinstance(self.learning_starts, int) or isinstance(self.learning_starts, bool) or self.learning_starts < 0:
            raise ValueError(f"learning_starts={self.learning_starts!r} is not allowed; it must be a non-negative integer")
        if self.pool_size is not None and (not isinstance(self.pool_size, int) or self.pool_size < self.batch_size):
            raise ValueError(f"pool_size={self.pool_size!r} is not allowed; "
                             f"it must be an integer >= batch_size={self.batch_size}")
        if not 0 < self.gamma < 1:
            raise ValueError(f"gamma={self.gamma!r} is not allowed; it must be in (0, 1)")
        if not 0 < self.tau <= 1:
            raise ValueError(f"tau={self.tau!r} is not allowed; it must be in (0, 1]")
        check_positive("encircle_radius", self.encircle_radius)
        for name in TERM_WEIGHTS:
            w = getattr(self, name)
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0):
                raise ValueError(f"{name}={w!r} is not allowed; it must be a finite number >= 0")
        if not (math.isfinite(self.crash_penalty) and self.crash_penalty <= 0):
            raise ValueError(f"crash_penalty={self.crash_penalty!r} is not allowed; it must be a finite number <= 0")
        if not self.exploration_noise >= 0:
            raise ValueError(f"exploration_noise={self.exploration_noise!r} is not allowed; it must be >= 0")
        for name in ("augment", "critic_layer_norm", "mirror"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed; it must be true or false")
        w = self.aux_state_weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0):
            raise ValueError(f"aux_state_weight={w!r} is not allowed; it must be a finite number >= 0 (0: off)")


def per_agent_shapes(obs_space: gym.spaces.Dict) -> dict[str, tuple[int, ...]]:
    return {k: tuple(s.shape[1:]) for k, s in obs_space.spaces.items()}


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam over `params` (any iterable: it is read once into a list, so the fallback sees them too).
    Fused Adam (one kernel for all tensors) exists on CPU and CUDA in recent torch; foreach otherwise."""
    params = list(params)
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
                           augment=cfg.augment, encoder_channels=cfg.encoder_channels).to(dev)
        self.critic = Critic(self.obs_shapes["state"][-1], self.act_dim, n_q=2 if self.sac else 1,
                             layer_norm=cfg.critic_layer_norm).to(dev)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_target = None if self.sac else copy.deepcopy(self.actor).requires_grad_(False)
        self.state_head = self._state_head(cfg.aux_state_weight)
        head_params = [] if self.state_head is None else list(self.state_head.parameters())
        self.actor_opt = adam([*self.actor.parameters(), *head_params], cfg.actor_lr)
        self.critic_opt = adam(self.critic.parameters(), cfg.critic_lr)
        if self.sac:
            self.log_alpha = torch.tensor(float(np.log(cfg.init_alpha)), device=dev, requires_grad=True)
            self.alpha_opt = adam([self.log_alpha], cfg.alpha_lr)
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
