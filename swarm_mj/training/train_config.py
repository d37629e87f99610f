"""Training configuration: the env's and the algorithms' own configs as nested sections, read by tyro.

`TrainConfig.env` is the EnvConfig the env is built from (`--env.num-cameras 3`), `TrainConfig.agent`
the OffPolicyConfig of SAC and DDPG (`--agent.actor-lr 1e-3`), `TrainConfig.ppo` the PPOConfig
(`--ppo.clip 0.2`), `TrainConfig.dagger` the optional state-teacher stage of a pixel run. Every field is
declared once, in the config of the part that uses it, with the reason for its default beside it.
Top-level fields are the run's own (budget, seed, output, resume). Named presets are in
swarm_mj.training.presets. Invalid values raise ValueError naming the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Literal, get_args

import torch

from swarm_mj.config import EnvConfig, Scenario, check_non_negative_int, check_positive
from swarm_mj.rl.offpolicy import TERM_WEIGHTS, OffPolicyConfig
from swarm_mj.rl.ppo import PPOConfig

Algo = Literal["sac", "ddpg", "ppo"]  # swarm_mj.training.learners.build_learner is the matching dispatch point
Pool = Literal["shared", "independent"]
Device = Literal["auto", "cpu", "cuda"]
ALGOS: tuple[str, ...] = get_args(Algo)
POOLS: tuple[str, ...] = get_args(Pool)
DEVICES: tuple[str, ...] = get_args(Device)
DEFAULT_POOL = {"state": 800_000, "pixels": 200_000}  # OffPolicyConfig.pool_size=None, by observation


@dataclass(frozen=True)
class DaggerConfig:
    """A pixel run's state-teacher stage (not in the paper): with teacher_steps > 0, the run first trains
    a state SAC teacher on the same env for teacher_steps env steps (in <out>/teacher), then teaches its
    actor to the camera actor by DAgger (swarm_mj.training.distill), then goes on with asymmetric SAC until
    total_steps. In asymmetric SAC the critic reads the privileged state anyway, so the teacher's critic
    is the pixel run's critic; only the actor has to learn to see."""

    teacher_steps: int = 0  # 0: off (camera-only SAC from scratch)
    rounds: int = 5  # round 0 flies the teacher, rounds 1.. fly the student
    steps_per_round: int = 20_000  # env steps of data per round
    updates_per_round: int = 3_000  # actor gradient steps on all data so far, after each round
    batch_size: int = 256
    lr: float = 3e-4
    teacher_threads: int = 1  # torch threads of the state teacher (its small MLPs are faster on one)
    num_worlds: int | None = None
    """batched worlds the rounds fly in one process (each world's episodes are a single env's); None: the
    run's --num-worlds (distill.py: the teacher run's). The teacher keeps the run's own."""
    pick_from: int = 1
    """the teacher's last checkpoints DAgger may learn from, each flown pick_episodes episodes from seed pick_seed;
    the one that rounds up most often is taught (swarm_mj.training.teacher_pick). 1: the last, unflown"""
    pick_episodes: int = 100
    pick_seed: int = 700_000  # a block no held-out evaluation in BENCHMARKS.md or RESULTS.md uses
    approach_range: tuple[float, float] | None = None
    """the rounds' start distances (m, as env.approach_range); None: the run's env's (the teacher's)"""
    scenario_mix: tuple[Scenario, ...] | None = None
    """the targets the rounds fly, each episode drawing one (as env.scenario_mix; a scenario named twice is drawn
    twice as often, e.g. static dynamic dynamic); None: the run's env's (the teacher's)"""

    def __post_init__(self) -> None:
        for name in ("teacher_steps", "pick_seed"):
            check_non_negative_int(name, getattr(self, name))
        for name in ("rounds", "steps_per_round", "updates_per_round", "batch_size", "teacher_threads", "pick_from",
                     "pick_episodes"):
            check_positive(name, getattr(self, name), integer=True)
        if self.num_worlds is not None:
            check_positive("num_worlds", self.num_worlds, integer=True)
        check_positive("lr", self.lr)
        if self.approach_range is not None:
            starts = EnvConfig(approach_range=self.approach_range).approach_range  # the env's check, by name
            object.__setattr__(self, "approach_range", starts)
        if self.scenario_mix is not None:
            if not self.scenario_mix:
                raise ValueError("scenario_mix=() is not allowed; name at least one scenario, or None for the run's own")
            mix = EnvConfig(scenario_mix=self.scenario_mix).scenario_mix  # the env's check, by name
            object.__setattr__(self, "scenario_mix", mix)

    @property
    def env_steps(self) -> int:
        """Env steps of the teacher and the DAgger rounds together (each round ends its last episode)."""
        return self.teacher_steps + (self.rounds * self.steps_per_round if self.teacher_steps else 0)


def _ppo_default() -> PPOConfig:
    # The same shaped reward as the off-policy learners store, so the algorithms differ only in learning.
    return PPOConfig(reward_scale=0.1, crash_penalty=-10_000.0)


@dataclass
class TrainConfig:
    """Train a swarm policy on swarm_mj/RoundUp-v0: SAC, DDPG or PPO, on a shared or per-drone experience pool."""

    env: EnvConfig = field(default_factory=lambda: EnvConfig(observation="pixels"))
    algo: Algo = "sac"
    pool: Pool = "shared"
    """shared: one actor/critic and one experience pool for the whole swarm (the paper); independent:
    each drone its own networks and pool (or PPO rollout), the ablation (swarm_mj.training.independent)."""
    agent: OffPolicyConfig = field(default_factory=OffPolicyConfig)  # sac and ddpg
    ppo: PPOConfig = field(default_factory=_ppo_default)  # algo=ppo
    dagger: DaggerConfig = field(default_factory=DaggerConfig)  # pixels with sac
    total_steps: int = 300_000  # env steps (each gives num_drones transitions); the paper ran 2000 x 600
    seed: int = 0
    device: Device = "auto"
    out: str | None = None  # run directory; default runs/<timestamp>
    resume: str | None = None  # run directory to continue (its saved config rules; runtime flags may change)
    num_envs: int = 1  # parallel env processes (AsyncVectorEnv when > 1)
    num_worlds: int = 1
    """worlds stepped together in this process by the batched vector env (swarm_mj.envs.vector), arrays
    over all of them at once: the cheap way to fly many episodes on one core. With workers, each has its own."""
    save_pool: bool = False  # also checkpoint the experience pool (so a resume need not refill it)
    keep_checkpoints: bool = False
    """also keep every checkpoint as checkpoints/step_<env steps>.pt (latest.pt is overwritten), so each
    can be evaluated on held-out episodes afterwards (bench/checkpoint_curve.py)"""
    env_id: str = "swarm_mj/RoundUp-v0"
    checkpoint_every: int = 10_000  # env steps
    eval_every: int = 0  # env steps between deterministic evaluations; 0: none
    eval_episodes: int = 5
    log_every: int = 1_000  # env steps between TensorBoard scalars of the learner
    torch_threads: int = 2
    workers: int = 0
    """Ray rollout workers, each flying its own num_envs worlds (swarm_mj.training.ray_loop); 0: the envs step
    in this process. SAC and DDPG with the shared pool."""
    ray_address: str | None = None  # with workers: the cluster to join ("auto": `ray start`'s); None: Ray starts here
    push_every: int = 10  # with workers: learner updates between publications of the actor's weights
    worker_steps: int = 50  # with workers: env steps per world in each chunk a worker sends

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        for name, allowed in (("algo", ALGOS), ("pool", POOLS), ("device", DEVICES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed; choose one of {list(allowed)}")
        for name, section in (("env", EnvConfig), ("agent", OffPolicyConfig), ("ppo", PPOConfig),
                              ("dagger", DaggerConfig)):
            if not isinstance(getattr(self, name), section):
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed; it must be a {section.__name__}")
        for name in ("total_steps", "num_envs", "num_worlds", "checkpoint_every", "eval_episodes", "log_every", "torch_threads",
                     "push_every", "worker_steps"):
            check_positive(name, getattr(self, name), integer=True)
        if self.num_envs > 1 and self.num_worlds > 1:
            raise ValueError(f"num_envs={self.num_envs!r} with num_worlds={self.num_worlds!r} is not allowed; choose "
                             "one: num_worlds batches worlds in one process, num_envs runs one per process")
        if not isinstance(self.eval_every, int) or self.eval_every < 0:
            raise ValueError(f"eval_every={self.eval_every!r} is not allowed; it must be a non-negative integer")
        if not isinstance(self.workers, int) or isinstance(self.workers, bool) or self.workers < 0:
            raise ValueError(f"workers={self.workers!r} is not allowed; it must be a non-negative integer (0: no Ray)")
        if self.workers and (self.algo == "ppo" or self.pool != "shared"):
            raise ValueError(f"workers={self.workers!r} is not allowed with algo={self.algo!r}, pool={self.pool!r}; "
                             "rollout workers feed the shared pool of sac or ddpg (use 0: PPO and per-drone pools "
                             "train in-process)")
        for name in ("save_pool", "keep_checkpoints"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed; it must be true or false")
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ValueError("device='cuda' is not allowed here: torch sees no CUDA device; use auto or cpu")
        if self.algo == "ppo":
            for name in ("mirror", "aux_state_weight"):
                if getattr(self.agent, name):
                    raise ValueError(f"agent.{name}={getattr(self.agent, name)!r} is not allowed with algo='ppo'; "
                                     "it needs an off-policy algo (sac or ddpg): PPO learns from its own rollouts only")
        for name in TERM_WEIGHTS:
            value, plain = getattr(self.agent, name), getattr(OffPolicyConfig(), name)
            if value != plain and (self.algo == "ppo" or self.pool != "shared"):
                raise ValueError(f"agent.{name}={value!r} is not allowed with algo={self.algo!r}, pool={self.pool!r}; "
                                 f"the learner's term weights are the shared off-policy pool's (use {plain})")
        if self.env.swarm_size_mix and (self.algo == "ppo" or self.pool != "shared"):
            raise ValueError(f"env.swarm_size_mix={list(self.env.swarm_size_mix)!r} is not allowed with algo={self.algo!r}, "
                             f"pool={self.pool!r}; a mix of swarm sizes trains the shared off-policy pool (sac or ddpg), "
                             "whose one actor flies any drone (use an empty mix)")
        if self.agent.aux_state_weight and self.obs != "pixels":
            raise ValueError(f"agent.aux_state_weight={self.agent.aux_state_weight!r} is not allowed with "
                             f"env.observation={self.obs!r}; it needs pixels (use 0)")
        if self.action_repeat % self.env.render_every:
            raise ValueError(f"env.render_every={self.env.render_every!r} is not allowed with action_repeat="
                             f"{self.action_repeat}; it must divide the action repeat, or decisions would read stale frames")
        if self.dagger.teacher_steps and (self.obs != "pixels" or self.algo != "sac" or self.pool != "shared"):
            raise ValueError(f"dagger.teacher_steps={self.dagger.teacher_steps!r} is not allowed with env.observation="
                             f"{self.obs!r}, algo={self.algo!r}, pool={self.pool!r}; a teacher stage needs pixels "
                             "with shared-pool sac (use 0)")

    # ---- derived ---------------------------------------------------------------------------------
    @property
    def obs(self) -> str:
        return self.env.observation

    @property
    def worlds(self) -> int:
        """The vector env's width: worlds flown side by side in one loop (or one worker)."""
        return self.num_envs * self.num_worlds

    @property
    def off_policy(self) -> bool:
        return self.algo != "ppo"

    @property
    def action_repeat(self) -> int:
        return self.agent.action_repeat if self.off_policy else 1  # PPO acts every step and uses GAE

    @property
    def n_step(self) -> int:
        return self.agent.n_step if self.off_policy else 1

    def agent_config(self) -> OffPolicyConfig:
        """The off-policy core's config, with the algorithm TrainConfig.algo names."""
        return dataclasses.replace(self.agent, algo=self.algo)

    def env_kwargs(self) -> dict:
        kwargs = self.env.to_kwargs()
        return {k: list(v) if isinstance(v, tuple) else v for k, v in kwargs.items()}  # JSON-able

    @property
    def pool_capacity(self) -> int:
        return self.agent.pool_size if self.agent.pool_size is not None else DEFAULT_POOL[self.obs]

    def torch_device(self) -> torch.device:
        if self.device == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        return torch.device(self.device)

    def default_out(self) -> str:
        return self.out or f"runs/{time.strftime('%Y%m%d-%H%M%S')}"

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        top = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in SECTIONS}
        return {**top, "env": self.env_kwargs(), "agent": dataclasses.asdict(self.agent),
                "ppo": dataclasses.asdict(self.ppo), "dagger": dataclasses.asdict(self.dagger)}

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """A saved config: this nested layout, or the flat one of runs made before it (swarm_mj.training.legacy)."""
        if not isinstance(data.get("env"), dict):
            from swarm_mj.training.legacy import nest_flat_config

            data = nest_flat_config(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown train config keys {unknown}; known: {sorted(known)}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        # A section's missing keys take TrainConfig's defaults for it (e.g. env.observation="pixels").
        sections = {name: dataclasses.replace(fields[name].default_factory(), **_tuples(data.get(name, {})))
                    for name in SECTIONS}
        return cls(**{**data, **sections})


SECTIONS = {"env": EnvConfig, "agent": OffPolicyConfig, "ppo": PPOConfig, "dagger": DaggerConfig}


def _tuples(values: dict) -> dict:
    """JSON turned the tuples into lists; the configs want tuples back."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}


def saved_action_repeat(train_config: dict) -> int:
    """The action repeat a saved run acted with, from either config layout (1 before it existed)."""
    if isinstance(train_config.get("env"), dict):
        return int(train_config.get("agent", {}).get("action_repeat", 4)) if train_config.get("algo") != "ppo" else 1
    return int(train_config.get("action_repeat", 1))
