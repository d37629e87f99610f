"""Training configuration: one typed dataclass, turned into the CLI by tyro (flags are kebab-case).

Defaults are the paper's (Table 2 for SAC, Table 3 for DDPG, which uses the same numbers, Table 4 for
PPO). Invalid values raise ValueError naming the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Literal

import torch

from swarm_mj.config import DYNAMICS, OBSERVATIONS, SCENARIOS, EnvConfig, check_positive
from swarm_mj.rl.offpolicy import OffPolicyConfig
from swarm_mj.rl.ppo import PPOConfig

# swarm_mj.rl.learners.build_learner is the matching dispatch point.
ALGOS = ("sac", "ddpg", "ppo")
POOLS = ("shared", "independent")
DEVICES = ("auto", "cpu", "cuda")
# Chosen from measured runs (BENCHMARKS.md, "Learning diagnostics"); not in the paper.
OFF_POLICY_DEFAULTS = {"action_repeat": 4, "n_step": 3}
# Fields added after the first release: a saved config without them is an older run, which acted every
# step with one-step targets; resuming it must not silently change that.
LEGACY_DEFAULTS = {"action_repeat": 1, "n_step": 1}
Algo = Literal["sac", "ddpg", "ppo"]
Pool = Literal["shared", "independent"]
Scenario = Literal["static", "dynamic", "evasive"]
Observation = Literal["pixels", "state"]
Dynamics = Literal["quadrotor", "point_mass"]
Device = Literal["auto", "cpu", "cuda"]
DEFAULT_POOL = {"state": 800_000, "pixels": 200_000}  # pixels: 200k x 8.3 KB = 1.7 GB (paper's 800k: 6.6 GB)


@dataclass
class TrainConfig:
    """Train a swarm policy on swarm_mj/RoundUp-v0: SAC, DDPG or PPO, on a shared or per-drone experience pool."""

    algo: Algo = "sac"
    pool: Pool = "shared"
    """shared: one actor/critic and one experience pool for the whole swarm (the paper); independent:
    each drone its own networks and pool (or PPO rollout), the ablation (swarm_mj.rl.independent)."""
    scenario: Scenario = "static"
    obs: Observation = "pixels"  # pixels: CNN actor on gray+depth+proprio, critic on privileged state
    dynamics: Dynamics = "quadrotor"
    num_drones: int = 5
    num_obstacles: int = 4
    camera_size: tuple[int, int] = (64, 64)  # (height, width)
    camera_fovy_deg: float = 90.0
    """vertical field of view of each of a drone's cameras, degrees (the paper does not say), in (0, 180)."""
    num_cameras: int = 1
    """cameras per drone, yawed 360/K apart, images side by side: 1 (the paper's forward camera), 3, 5 or 7."""
    render_every: int = 1
    """pixels: render the cameras every k env steps only, repeating the last frame in between (not in the
    paper); a divisor of action_repeat, so every frame a decision reads is fresh. 4 with the default
    action repeat renders a quarter as often."""
    max_steps: int = 600  # episode limit (Table 2)
    approach_range: tuple[float, float] = (16.0, 21.0)
    """m from swarm centre to target in training's random layouts (evaluation always uses the env's
    default, 16-21 m). A nearer lower end lets early training find the capture ring: (4, 21) needed
    about 0.6 of the env steps to the same success with point-mass dynamics (BENCHMARKS.md)."""
    neighbour_velocities: bool = False
    """append the 3 nearest neighbours' relative velocities to the state (18 -> 24; not in the paper)."""
    neighbour_scale: float = 5.0
    """m per input unit of the neighbours' relative positions in the state (the other offsets use 5 m)."""
    proprio_neighbours: bool = False
    """pixels: the actor's proprio also gets the neighbours' state entries, as shared GPS (not in the paper)."""
    visible_neighbours: bool = False
    """the state lists only neighbours the depth camera could see, for a teacher of camera-only students (not in the paper)."""
    total_steps: int = 300_000  # env steps (each gives num_drones transitions); the paper ran 2000 x 600
    seed: int = 0
    device: Device = "auto"
    out: str | None = None  # run directory; default runs/<timestamp>
    resume: str | None = None  # run directory to continue
    num_envs: int = 1  # parallel envs (AsyncVectorEnv when > 1)
    save_pool: bool = False  # also checkpoint the experience pool (so a resume need not refill it)
    env_id: str = "swarm_mj/RoundUp-v0"

    # Paper Table 2 / 3 (and Table 4 where PPO shares the name).
    batch_size: int = 500  # PPO: the minibatch size
    pool_size: int | None = None  # None: 800,000 (state) or 200,000 (pixels, to fit a 24 GB machine)
    actor_lr: float = 1e-4
    critic_lr: float = 2e-4
    alpha_lr: float = 1e-4
    init_alpha: float = 1.0
    target_entropy: float = -2.0
    gamma: float = 0.98
    tau: float = 0.005
    learning_starts: int = 10_000  # transitions in the pool before the first update
    # Gradient updates per env step (fractions accumulate); 0.25 with the default action_repeat 4 is one
    # update per decision. Measured: 1.0 (four per decision) learned no faster per env step at 4x the time.
    updates_per_step: float = 0.25
    action_repeat: int | None = None
    """env steps each decision of the policy is held for (None: 4 for sac/ddpg, 1 for ppo); not in the
    paper. A checkpoint's policy holds its actions the same way when evaluated."""
    n_step: int | None = None
    """decisions summed into each critic target (None: 3 for sac/ddpg; ppo uses GAE and needs 1)."""
    exploration_noise: float = 0.1  # DDPG
    # PPO, paper Table 4 (gamma, actor_lr, critic_lr and batch_size above are shared with it).
    ppo_epochs: int = 10  # "update times": passes over each rollout
    clip_coef: float = 0.2
    gae_lambda: float = 0.99  # the paper's "attenuation coefficient"
    rollout_steps: int = 600  # env steps per PPO update (not in the paper: one full episode per env)
    ent_coef: float = 1e-3
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    # Not in the paper; applied to what every learner (PPO too) stores, never to the env's reward.
    # Chosen from measured runs (BENCHMARKS.md): 0.01 drowned the shaping terms.
    reward_scale: float = 0.1  # Q near 500 instead of 5,000 (the paper's +100 a step)
    # Added on the crash step. It must outweigh what rushing in earns: a drone inside the ring earns +100
    # a step, worth 100 / (1 - gamma) = 5,000-10,000 ahead; at -1,000 the swarm reached the ring and
    # crashed 3.6 times an episode, at -10,000 0.5-1 times and began to round up (BENCHMARKS.md).
    crash_penalty: float = -10000.0
    feature_dim: int = 64  # pixel encoder output width
    augment: bool = True  # random-shift augmentation of the actor's images
    critic_layer_norm: bool = False
    """LayerNorm before each hidden activation of the critic (not in the paper; RLPD's guard for many
    updates per env step). Off by default: the paper's critic."""
    mirror: bool = False
    """Train on a random one of the 8 mirror images (x, y, diagonal) of each sampled transition (not in
    the paper): the square region and the reward are symmetric under them; camera images are flipped
    left-right for the reflections."""

    aux_state_weight: float = 0.0
    """Pixels, SAC or DDPG (not in the paper): weight of an auxiliary loss in which a linear head on the
    actor's features predicts the privileged state (squared error summed over its entries). 0: off."""

    # Bookkeeping.
    checkpoint_every: int = 10_000  # env steps
    eval_every: int = 0  # env steps between deterministic evaluations; 0: none
    eval_episodes: int = 5
    log_every: int = 1_000  # env steps between TensorBoard scalars of the learner
    torch_threads: int = 2

    def __post_init__(self) -> None:
        off_policy = self.algo != "ppo"
        for name in ("action_repeat", "n_step"):
            if getattr(self, name) is None:
                setattr(self, name, OFF_POLICY_DEFAULTS[name] if off_policy else 1)
        self.validate()

    def validate(self) -> None:
        for name, allowed in (("algo", ALGOS), ("pool", POOLS), ("scenario", SCENARIOS), ("obs", OBSERVATIONS),
                              ("dynamics", DYNAMICS), ("device", DEVICES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed; choose one of {list(allowed)}")
        for name in ("total_steps", "num_envs", "batch_size", "checkpoint_every", "eval_episodes", "log_every",
                     "torch_threads", "feature_dim", "action_repeat", "n_step"):
            check_positive(name, getattr(self, name), integer=True)
        for name in ("action_repeat", "n_step"):
            value = getattr(self, name)
            if self.algo == "ppo" and value != 1:
                raise ValueError(f"{name}={value!r} is not allowed with algo='ppo'; PPO acts every step and uses GAE (use 1)")
        for name in ("learning_starts", "eval_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}={value!r} is not allowed; it must be a non-negative integer")
        if self.pool_size is not None and (not isinstance(self.pool_size, int) or self.pool_size < self.batch_size):
            raise ValueError(f"pool_size={self.pool_size!r} is not allowed; it must be an integer >= batch_size={self.batch_size}")
        for name in ("actor_lr", "critic_lr", "alpha_lr", "init_alpha", "updates_per_step", "reward_scale"):
            check_positive(name, getattr(self, name))
        if not 0 < self.gamma < 1:
            raise ValueError(f"gamma={self.gamma!r} is not allowed; it must be in (0, 1)")
        if not 0 < self.tau <= 1:
            raise ValueError(f"tau={self.tau!r} is not allowed; it must be in (0, 1]")
        if not (math.isfinite(self.crash_penalty) and self.crash_penalty <= 0):
            raise ValueError(f"crash_penalty={self.crash_penalty!r} is not allowed; it must be a finite number <= 0")
        if self.exploration_noise < 0:
            raise ValueError(f"exploration_noise={self.exploration_noise!r} is not allowed; it must be >= 0")
        for name in ("save_pool", "augment", "critic_layer_norm", "mirror"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed; it must be true or false")
        if self.mirror and self.algo == "ppo":
            raise ValueError("mirror=True is not allowed with algo='ppo'; it needs an off-policy algo (sac or ddpg): "
                             "PPO learns from its own rollouts only")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ValueError("device='cuda' is not allowed here: torch sees no CUDA device; use auto or cpu")
        if self.algo != "ppo":
            self.agent_config()  # aux_state_weight is validated by OffPolicyConfig
        if self.aux_state_weight != 0 and (self.algo == "ppo" or self.obs != "pixels"):
            raise ValueError(f"aux_state_weight={self.aux_state_weight!r} is not allowed with algo={self.algo!r}, "
                             f"obs={self.obs!r}; it needs obs='pixels' and sac or ddpg (use 0)")
        self.env_config()  # the env fields are validated by EnvConfig itself (render_every >= 1 among them)
        if self.action_repeat % self.render_every:
            raise ValueError(f"render_every={self.render_every!r} is not allowed with action_repeat={self.action_repeat}; "
                             "it must divide the action repeat, or decisions would read stale frames")
        self.ppo_config()  # and the PPO ones by PPOConfig

    # ---- derived ---------------------------------------------------------------------------------
    def env_config(self) -> EnvConfig:
        return EnvConfig(scenario=self.scenario, observation=self.obs, dynamics=self.dynamics,
                         num_drones=self.num_drones, num_obstacles=self.num_obstacles,
                         camera_size=tuple(self.camera_size), camera_fovy_deg=self.camera_fovy_deg,
                         num_cameras=self.num_cameras, max_steps=self.max_steps,
                         approach_range=tuple(self.approach_range),
                         neighbour_velocities=self.neighbour_velocities, neighbour_scale=self.neighbour_scale,
                         proprio_neighbours=self.proprio_neighbours, visible_neighbours=self.visible_neighbours,
                         render_every=self.render_every)

    def env_kwargs(self) -> dict:
        kwargs = self.env_config().to_kwargs()
        return {k: list(v) if isinstance(v, tuple) else v for k, v in kwargs.items()}  # JSON-able

    def agent_config(self) -> OffPolicyConfig:
        return OffPolicyConfig(algo=self.algo, gamma=self.gamma, tau=self.tau, actor_lr=self.actor_lr,
                               critic_lr=self.critic_lr, alpha_lr=self.alpha_lr, init_alpha=self.init_alpha,
                               target_entropy=self.target_entropy, exploration_noise=self.exploration_noise,
                               feature_dim=self.feature_dim, augment=self.augment,
                               critic_layer_norm=self.critic_layer_norm, mirror=self.mirror,
                               aux_state_weight=self.aux_state_weight)

    def ppo_config(self) -> PPOConfig:
        return PPOConfig(gamma=self.gamma, gae_lambda=self.gae_lambda, clip=self.clip_coef, epochs=self.ppo_epochs,
                         minibatch_size=self.batch_size, actor_lr=self.actor_lr, critic_lr=self.critic_lr,
                         rollout_steps=self.rollout_steps, vf_coef=self.vf_coef, ent_coef=self.ent_coef,
                         max_grad_norm=self.max_grad_norm, reward_scale=self.reward_scale,
                         crash_penalty=self.crash_penalty, feature_dim=self.feature_dim)

    @property
    def pool_capacity(self) -> int:
        return self.pool_size if self.pool_size is not None else DEFAULT_POOL[self.obs]

    def torch_device(self) -> torch.device:
        if self.device == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        return torch.device(self.device)

    def default_out(self) -> str:
        return self.out or f"runs/{time.strftime('%Y%m%d-%H%M%S')}"

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown train config keys {unknown}; known: {sorted(known)}")
        data = LEGACY_DEFAULTS | dict(data)
        for key in ("camera_size", "approach_range"):
            if key in data:
                data[key] = tuple(data[key])
        return cls(**data)
