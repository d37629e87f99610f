"""Teacher-student distillation: a state-observation SAC policy (the teacher) taught to a pixel actor
(the student) by DAgger, written as a pixel-mode SAC checkpoint that `train.py --resume` continues.

Why this exists: pixel SAC from scratch needs as many env steps as state SAC (~1.6M for 80%) at a
tenth of the speed (53 env steps/s on a 2-core CPU, 8+ hours). In asymmetric SAC the critic already
reads the privileged `state`, so a trained state run's critic IS the pixel run's critic; only the actor
has to learn to see. Round 0 flies the teacher; every later round flies the student, and every
decision it visits is labelled with the teacher's action on the privileged state (DAgger, Ross et al.
2011), so the student learns to recover from its own mistakes: a plain behaviour clone of the APF
controller rounded up 0 of 5 probe episodes (BENCHMARKS.md, "Learning diagnostics").

The student is an ordinary OffPolicyAgent in pixel mode: its critic, target critic, temperature and
their optimisers are the teacher's, its actor (CNN encoder + the paper's MLP) is fitted to the
teacher's pre-tanh mean and log-std. Data flows one way: teacher checkpoint -> pixel env -> decision
set -> student actor -> checkpoint (+ distill.csv, TensorBoard).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from gymnasium.vector import AutoresetMode
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from swarm_mj.config import check_positive
from swarm_mj.training import dagger_state
from swarm_mj.training.checkpoint import (
    CheckpointError,
    atomic_write_text,
    load_actor,
    load_checkpoint,
    resolve_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
    spaces_from,
)
from swarm_mj.training.decision_set import DecisionSet
from swarm_mj.training.loop_parts import write_csv
from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig, adam, per_agent_shapes
from swarm_mj.training.train_config import DaggerConfig, TrainConfig

ROUND_FIELDS = ("round", "flown_by", "env_steps", "decisions", "episodes", "success", "crashes", "bc_loss",
                "wall_seconds")
LOG_STD_WEIGHT = 0.1  # the mean decides where the swarm flies; log-std only seeds SAC's exploration


@dataclass
class DistillConfig:
    """Distil a state-observation SAC run into a pixel (gray+depth+proprio) actor by DAgger. The student
    flies the teacher's env in pixel mode, so its cameras are the teacher's env section's (train the
    teacher with `--env.num-cameras 3 --env.camera-fovy-deg 120` for a ring, for instance)."""

    teacher: str
    """run directory or .pt of a state-observation (`--env.observation state`) SAC policy"""
    out: str | None = None  # student run directory; default <teacher>_pixels
    dagger: DaggerConfig = dataclasses.field(default_factory=DaggerConfig)  # its teacher_steps is unused here
    init_actor: str | None = None
    """a pixel run (or .pt) to start from, one whose actor read this env's observation per drone (of any
    swarm size): more DAgger rounds for a finished student, or a student taught by another teacher, every
    round flown by it; its env steps and wall time count in"""
    keep_decisions: bool = False
    """keep every decision the stage learnt from in <out>/decisions when it finishes (about 10 KB each for the
    ring of three 40 x 40 cameras), so that a later `--init-actor <out>` learns from them again beside its
    own rounds instead of refitting from one round's (they keep their teachers' labels)"""
    seed: int = 0
    device: Literal["auto", "cpu", "cuda"] = "auto"
    torch_threads: int = 2
    resume: bool = False
    """go on at the next round of a stage stopped in `out` (its rounds, student and generators are kept
    in <out>/dagger until the stage finishes); the settings must be the stopped stage's"""

    def __post_init__(self) -> None:
        check_positive("torch_threads", self.torch_threads, integer=True)
        if not isinstance(self.keep_decisions, bool):
            raise ValueError(f"keep_decisions={self.keep_decisions!r} is not allowed; it must be true or false")

    def out_dir(self) -> Path:
        return Path(self.out) if self.out else Path(str(Path(self.teacher)).rstrip("/") + "_pixels")


def load_teacher(path: str) -> dict:
    """The teacher's checkpoint, refused unless it is a shared-pool SAC policy on state observations."""
    ckpt = load_checkpoint(resolve_checkpoint(path))
    if ckpt["algo"] != "sac" or "drones" in ckpt["agent"]:
        raise CheckpointError(f"teacher {path} is algo={ckpt['algo']!r}"
                              f"{' with per-drone pools' if 'drones' in ckpt['agent'] else ''}; "
                              "distillation needs a shared-pool SAC policy")
    if ckpt["observation"] != "state":
        raise CheckpointError(f"teacher {path} reads {ckpt['observation']!r} observations; "
                              "distillation needs a state-observation policy (--env.observation state)")
    return ckpt


def student_config(teacher: dict, cfg: DistillConfig) -> TrainConfig:
    """The teacher's train config in pixel mode, pointing at the student's run directory."""
    saved = TrainConfig.from_dict(teacher["train_config"])
    return saved.replace(env=saved.env.replace(observation="pixels"), out=str(cfg.out_dir()), resume=None,
                         save_pool=False, device=cfg.device, torch_threads=cfg.torch_threads,
                         num_worlds=cfg.dagger.num_worlds or saved.num_worlds,
                         num_envs=saved.num_envs if cfg.dagger.num_worlds is None else 1)


# DaggerConfig fields that, set, replace the run's env keyword of the same name for the rounds alone (None: the run's).
ROUND_ENV = ("approach_range", "scenario_mix")


def flight_config(train_cfg: TrainConfig, dagger: DaggerConfig, worlds: int) -> TrainConfig:
    """What the rounds fly: the run's env on `worlds` batched worlds in this process, from dagger.approach_range
    and on dagger.scenario_mix's targets when given (the run's own config, saved with the student, keeps its own)."""
    flights = train_cfg.replace(num_envs=1, num_worlds=worlds)
    rounds = {name: getattr(dagger, name) for name in ROUND_ENV if getattr(dagger, name) is not None}
    return flights.replace(env=flights.env.replace(**rounds)) if rounds else flights


def build_student(teacher: dict, obs_space, act_space, device: torch.device) -> tuple[OffPolicyAgent, OffPolicyAgent]:
    """(teacher agent on state, student agent on pixels sharing the teacher's critic side)."""
    agent_cfg = OffPolicyConfig(**teacher["agent"]["config"])
    t_obs, t_act = spaces_from(teacher)
    teacher_agent = OffPolicyAgent(t_obs, t_act, agent_cfg, device)
    teacher_agent.load_state_dict(teacher["agent"])
    student = OffPolicyAgent(obs_space, act_space, agent_cfg, device)
    state = teacher["agent"]
    student.critic.load_state_dict(state["critic"])
    student.critic_target.load_state_dict(state["critic_target"])
    student.critic_opt.load_state_dict(state["critic_opt"])
    with torch.no_grad():
        student.log_alpha.copy_(state["log_alpha"])
    student.alpha_opt.load_state_dict(state["alpha_opt"])
    # Counted as trained: a resumed run acts with its policy at once instead of uniform random actions.
    student.num_updates = teacher_agent.num_updates
    return teacher_agent, student


@torch.no_grad()
def teacher_label(teacher: OffPolicyAgent, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The teacher's pre-tanh mean and log-std for each drone's privileged state (what `act` hides)."""
    teacher.actor.eval()
    mean, log_std = teacher.actor(teacher._obs_tensors({"state": state}, ("state",)))
    return mean.cpu().numpy(), log_std.cpu().numpy()


def collect(envs, teacher: OffPolicyAgent, student: OffPolicyAgent, data: DecisionSet, steps: int, repeat: int,
            fly_student: bool, rng: np.random.Generator, bar: tqdm) -> dict[str, float]:
    """Fly `steps` env steps over the vector env's B worlds (autoreset DISABLED: each episode starts from
    its own seed drawn from `rng`), the student or the teacher deciding every `repeat` steps of each
    world, deterministic, recording every flying drone's decision with the teacher's label. Worlds start
    episodes until `steps` are flown; every episode runs to its end."""
    b = envs.num_envs
    obs, info = envs.reset(seed=[int(rng.integers(2**31)) for _ in range(b)])
    flying = np.ones(b, bool)  # worlds whose episode counts
    out = ~info["present"]  # a drone absent this episode (swarm_size_mix) or crashed flies nothing to label
    age, done_steps, successes, crashes = np.zeros(b, np.int64), 0, [], []
    actions = np.zeros(envs.action_space.shape, np.float32)
    while flying.any():
        deciding = np.flatnonzero(flying & (age % repeat == 0))
        if len(deciding):
            actions[deciding] = decide(teacher, student, data, obs, out, deciding, fly_student)
        obs, _, terminated, truncated, info = envs.step(actions)
        out = info["crashed"] | ~info["present"]
        age += flying
        flown = int(flying.sum())
        done_steps += flown
        bar.update(flown)
        ended = flying & (terminated | truncated)
        for w in np.flatnonzero(ended):
            successes.append(float(info["rounded_up"][w]))
            crashes.append(float(info["crashed"][w].sum()))
        flying &= ~ended
        actions[ended] = 0.0  # an idle world hovers; a flying one decides afresh at its restart
        if ended.any() and (done_steps < steps or flying.any()):
            # Past the round's steps an ended world restarts uncounted, on its own generator: it idles
            # through a fresh episode (cameras every render_every steps) instead of drawing its last
            # frame again every step until the other worlds' episodes end.
            more = done_steps < steps
            seeds = [int(rng.integers(2**31)) if e and more else None for e in ended]
            obs, reset_info = envs.reset(seed=seeds, options={"reset_mask": ended})
            if more:
                out[ended], age[ended], flying[ended] = ~reset_info["present"][ended], 0, True
    return {"env_steps": done_steps, "episodes": len(successes), "success": float(np.mean(successes)),
            "crashes": float(np.mean(crashes))}


def decide(teacher: OffPolicyAgent, student: OffPolicyAgent, data: DecisionSet, obs: dict, out: np.ndarray,
           worlds: np.ndarray, fly_student: bool) -> np.ndarray:
    """The listed worlds' decisions, each flying drone's recorded with the teacher's label; returns the
    actions (len(worlds), N, act_dim) of the student or, if not fly_student, the teacher. World by
    world: a batch of other rows would change the networks' last bits, and so the flight, against one
    world alone; and the networks cost little beside the cameras and the physics."""
    actions = []
    for w in worlds:
        world_obs = {key: value[w] for key, value in obs.items()}
        t_mean, t_log_std = teacher_label(teacher, world_obs["state"])
        data.add(world_obs, np.flatnonzero(~out[w]), t_mean, t_log_std)
        actions.append(student.act(world_obs, eval_mode=True) if fly_student else np.tanh(t_mean))
    return np.stack(actions)


def imitation_loss(student: OffPolicyAgent, obs, mean, log_std) -> torch.Tensor:
    """Squared error of the executed (tanh) action plus a small pull of log-std toward the teacher's."""
    s_mean, s_log_std = student.actor(obs)
    return F.mse_loss(torch.tanh(s_mean), torch.tanh(mean)) + LOG_STD_WEIGHT * F.mse_loss(s_log_std, log_std)


def fit(student: OffPolicyAgent, optimiser: torch.optim.Optimizer, data: DecisionSet, updates: int,
        batch_size: int, rng: np.random.Generator) -> float:
    """`updates` Adam steps on minibatches of all decisions so far; returns the mean loss of the last 100."""
    student.actor.train()  # random-shift augmentation on, as in pixel SAC's own actor updates
    losses = []
    for _ in range(updates):
        obs, mean, log_std = data.sample(rng.integers(data.size, size=batch_size), student.device)
        loss = imitation_loss(student, obs, mean, log_std)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    return float(np.mean(losses[-100:]))


def save_student(path: Path, train_cfg: TrainConfig, spaces: tuple, student: OffPolicyAgent, counters: dict,
                 rng: np.random.Generator) -> None:
    """The student as a pixel-mode SAC checkpoint; `spaces`: one world's (observation, action) spaces."""
    save_checkpoint(path, algo="sac", env_kwargs=train_cfg.env_kwargs(), obs_space=spaces[0], act_space=spaces[1],
                    train_config=train_cfg.to_dict(),
                    agent=student.state_dict() | {"update_debt": 0.0}, counters=counters, rng=rng_state(rng))


def start_from(student: OffPolicyAgent, path: str, obs_space, widen: bool = False) -> dict:
    """Load a finished student's actor into `student`; returns its counters (what it was trained for). With
    `widen` (the env's mission order is on) a student without the order's proprio entries gets zero weights
    for them, as bench/apf_student.py widens a state student."""
    ckpt = load_checkpoint(resolve_checkpoint(path))
    if ckpt["observation"] != "pixels":
        raise CheckpointError(f"init_actor {path} is not a pixel run: a camera student goes on from a camera student")
    load_actor(student, ckpt, obs_space, f"init_actor {path}", widen=widen)
    counters = dict(ckpt["counters"])
    counters.setdefault("teacher_env_steps", counters["env_steps"])
    return counters


def distill(cfg: DistillConfig, train_cfg: TrainConfig | None = None) -> Path:
    """Run every round; the student is checkpointed after each (checkpoints/latest.pt), policy.pt at the end.
    `train_cfg`: the student run's own config (a staged train.py run passes its own), else the teacher's
    in pixel mode. With cfg.resume, a stage stopped in `out` goes on at its next round (dagger_state)."""
    from swarm_mj.train import make_envs, seed_everything  # swarm_mj.train imports the learners: only when run

    teacher_ckpt = load_teacher(cfg.teacher)
    train_cfg = train_cfg or student_config(teacher_ckpt, cfg)
    out = cfg.out_dir()
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.json", json.dumps(train_cfg.to_dict(), indent=2))
    torch.set_num_threads(cfg.torch_threads)
    rng = seed_everything(cfg.seed)
    # The rounds' worlds (dagger.num_worlds, else the run's, batched; or one env), restarted by collect itself.
    worlds = cfg.dagger.num_worlds or train_cfg.num_worlds
    envs = make_envs(flight_config(train_cfg, cfg.dagger, worlds), AutoresetMode.DISABLED)  # in this process
    spaces = obs_space, _ = envs.single_observation_space, envs.single_action_space
    teacher, student = build_student(teacher_ckpt, *spaces, train_cfg.torch_device())
    taught = teacher_ckpt["counters"]
    if cfg.init_actor:
        taught = start_from(student, cfg.init_actor, obs_space, widen=train_cfg.env.mission_slots)
    repeat, n = train_cfg.action_repeat, obs_space["state"].shape[0]
    # At most one decision per drone and env step, and a round runs each world's last episode to its end. The
    # arrays are np.zeros, whose pages are only touched as rows are written: the bound costs address
    # space, not memory (a round of 20,000 steps fills about 200 MB at 64 x 64).
    kept = dagger_state.kept_count(cfg.init_actor)  # the decisions an --init-actor run kept, if any
    bound = cfg.dagger.rounds * (cfg.dagger.steps_per_round + envs.num_envs * train_cfg.env.max_steps) * n
    data = DecisionSet(bound + kept, per_agent_shapes(obs_space), student.act_dim)
    if kept:
        for arrays in dagger_state.load_kept(cfg.init_actor):  # a file at a time: one copy in memory, not two
            data.extend(arrays)
        print(f"DAgger: learning again from the {data.size:,} decisions kept in {cfg.init_actor}")
    optimiser = adam(student.actor.parameters(), cfg.dagger.lr)
    # What the stage's rounds depend on: the policy it starts from (known by its counters, not its path,
    # which a resume may spell otherwise), the seed and the DAgger settings.
    # The worlds flown count as num_worlds, however they were asked for, and only when batched (a stage
    # saved before either field still resumes). Which teacher checkpoint was picked is in its counters.
    dagger = {k: v for k, v in dataclasses.asdict(cfg.dagger).items()
              if k != "num_worlds" and not k.startswith("pick_") and not (k in ROUND_ENV and v is None)}
    settings = {"start": dict(taught), "seed": cfg.seed, "dagger": dagger}
    if envs.num_envs > 1:  # batched flights fly other episodes
        settings["num_worlds"] = envs.num_envs
    rows, steps, elapsed = [], 0, 0.0
    progress = dagger_state.load_progress(out, settings) if cfg.resume else None
    if progress is None:
        dagger_state.clear(out)  # a fresh stage: no earlier stage's rounds
    else:
        student.actor.load_state_dict(progress["actor"])
        optimiser.load_state_dict(progress["optimiser"])
        set_rng_state(progress["rng"], rng)
        rows, steps, elapsed = list(progress["rows"]), int(progress["steps"]), float(progress["wall_seconds"])
        for arrays in dagger_state.load_rounds(out, len(rows)):
            data.extend(arrays)
        print(f"DAgger: going on after round {len(rows) - 1} ({data.size:,} decisions kept)")
    writer = SummaryWriter(str(out / "tb"))
    start = time.time() - elapsed
    bar = tqdm(total=cfg.dagger.rounds * cfg.dagger.steps_per_round, initial=steps, unit="step", dynamic_ncols=True)

    def counters() -> dict:
        return {"env_steps": int(taught["env_steps"]) + steps, "episodes": 0,
                "wall_seconds": float(taught.get("wall_seconds", 0.0)) + time.time() - start,
                "teacher_env_steps": int(taught.get("teacher_env_steps", taught["env_steps"])),
                "distill_env_steps": int(taught.get("distill_env_steps", 0)) + steps}

    try:
        for r in range(len(rows), cfg.dagger.rounds):
            flown = r > 0 or cfg.init_actor is not None
            first = data.size
            stats = collect(envs, teacher, student, data, cfg.dagger.steps_per_round, repeat, flown, rng, bar)
            dagger_state.save_round(out, r, data.rows(first, data.size))
            loss = fit(student, optimiser, data, cfg.dagger.updates_per_round, cfg.dagger.batch_size, rng)
            steps += stats["env_steps"]
            rows.append({"round": r, "flown_by": "student" if flown else "teacher", **stats, "decisions": data.size,
                         "bc_loss": loss, "wall_seconds": round(time.time() - start, 2)})
            for name in ("success", "crashes", "bc_loss"):
                writer.add_scalar(f"distill/{name}", rows[-1][name], steps)
            bar.set_postfix(round=r, flown=rows[-1]["flown_by"], success=f"{stats['success']:.2f}", loss=f"{loss:.4f}")
            save_student(out / "checkpoints" / "latest.pt", train_cfg, spaces, student, counters(), rng)
            dagger_state.save_progress(out, {"settings": settings, "actor": student.actor.state_dict(),
                                             "optimiser": optimiser.state_dict(), "rng": rng_state(rng), "rows": rows,
                                             "steps": steps, "wall_seconds": time.time() - start})
            write_csv(out / "distill.csv", rows, ROUND_FIELDS)
    finally:
        bar.close()
        writer.close()
        envs.close()
    write_csv(out / "distill.csv", rows, ROUND_FIELDS)  # also when a resumed stage had no round left
    save_student(out / "policy.pt", train_cfg, spaces, student, counters(), rng)
    if cfg.keep_decisions:
        dagger_state.keep(out, dagger_state.kept_files(cfg.init_actor))
    else:
        dagger_state.clear(out)
    return out
