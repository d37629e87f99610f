"""Can a policy that reads only its own observation fly the scripted ring? DAgger from the privileged APF (or, with
--teacher planner, from swarm_mj/baselines/planner.py's path planner).

The APF (swarm_mj.baselines.apf) assigns every drone a slot on a ring before anyone arrives, reading all
drones, the target and the obstacles from the simulator; with `ring_radius=1.85,v_cap=1.95,drone_range=2.1`
it surrounds the target with a largest bearing gap of 80° and 1.95 m between neighbours (BENCHMARKS.md,
"What a scripted ring with perfect knowledge reaches"), where SAC on the paper's reward arrives in a
clump. This teaches the ring to the SAC actor of the `state` preset, which reads one drone's 24 entries
(itself, the target, 2 obstacles, 3 neighbours): round 0 flies the APF, every later round flies the
student, and every decision it visits is labelled with the APF's action (DAgger, Ross et al. 2011). The
student deciding every `action_repeat` steps as SAC does, it is saved as a state SAC checkpoint
(`checkpoints/latest.pt` after each round, `policy.pt` at the end: evaluate.py reads either, distill.py
can teach it to the cameras). Its critic is untrained.
Prints JSON (one row per round).

    MUJOCO_GL=egl python bench/apf_student.py --reassign --rounds 16 --updates-per-round 12000 --out runs/apf_student
    MUJOCO_GL=egl python bench/apf_student.py --reassign --scenarios static dynamic --out runs/apf_student_mix
    MUJOCO_GL=egl python bench/apf_student.py --reassign --swarm-size-mix 3 4 5 6 8 --out runs/apf_student_sizes
    MUJOCO_GL=egl python bench/apf_student.py --reassign --swarm-size-mix 3 4 5 6 8 8 --obstacle-count-mix 0 2 4 6 8 \
        --init runs/apf_student_sizes --out runs/apf_student_fields
    MUJOCO_GL=egl python bench/apf_student.py --teacher planner --preset pixels --reassign --scenarios static dynamic \
        --approach-range 16 21 --init results/state_ring_targets_student.pt --rounds 8 --out runs/planner_student
    MUJOCO_GL=egl python bench/apf_student.py --teacher planner --mission-slots --mission-route --teacher-share 0.6 \
        --preset pixels --scenarios static dynamic --steps-per-round 15000 --approach-range 16 21 \
        --init results/state_ring_targets_student.pt --rounds 20 --updates-per-round 8000 --seed 31 --out runs/route_seed31
    MUJOCO_GL=egl python bench/apf_student.py --teacher planner --mission-slots --mission-route --teacher-share 0.6 \
        --preset pixels --scenarios static dynamic --steps-per-round 15000 --approach-range 16 21 \
        --init runs/route_seed31 --rounds 8 --updates-per-round 8000 --action-repeat 2 --seed 47 --out runs/route_10hz31
    MUJOCO_GL=egl python evaluate.py runs/apf_student --episodes 100 --seed 160000 --scenario static
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
import tyro  # noqa: E402
from common import emit  # noqa: E402
from planner_bars import Planner, PlannerGains  # noqa: E402

from swarm_mj.baselines.apf import APFController  # noqa: E402
from swarm_mj.config import fresh_frame_every  # noqa: E402
from swarm_mj.rl.offpolicy import OffPolicyAgent, adam, per_agent_shapes  # noqa: E402
from swarm_mj.training import presets  # noqa: E402
from swarm_mj.training.checkpoint import CheckpointError, load_actor, load_checkpoint, resolve_checkpoint  # noqa: E402
from swarm_mj.training.decision_set import DecisionSet  # noqa: E402
from swarm_mj.training.distill import save_student  # noqa: E402
from swarm_mj.training.loop_parts import load_arrays, save_arrays  # noqa: E402
from swarm_mj.training.train_config import TrainConfig  # noqa: E402

RING = "ring_radius=1.85,v_cap=1.95,drone_range=2.1"
LOG_STD = -1.5  # what the student's log-std is pulled to: it only seeds exploration if SAC goes on from it
LOG_STD_WEIGHT = 0.1
PLAN_ROTATIONS = 12  # ring rotations the planner searches per decision: half its default, for the labels' cost
DECISIONS = "decisions.npz"  # every labelled decision so far, beside policy.pt: what --init RUN learns from again


@dataclass
class Args:
    teacher: Literal["apf", "planner"] = "apf"
    """who labels: the APF (swarm_mj.baselines.apf), or swarm_mj.baselines.planner's path planner, replanned from the
    present state at every decision (clear paths kept `clearance` from the obstacles into a ring of slots)"""
    assign: Literal["latest", "total"] = "latest"
    """the planner's ring: the soonest latest arrival, or the least total clear path (planner_bars.ASSIGN)"""
    nearest: int = 0
    """the planner's paths go round each drone's `nearest` obstacles only (2: those its observation lists); 0: all"""
    keep_slots: bool = False
    """the planner without --reassign: its paths planned afresh at every decision from the present state into the
    episode's first ring of slots (moving with the target), instead of flown as planned at the episode's start"""
    mission_slots: bool = False
    """the env's mission order gives each drone its ring slot at reset (EnvConfig.mission_slots, 2 more entries of
    state): the planner flies to those slots, its paths planned afresh at every decision; an --init student
    without the entries is widened by zero weights for them"""
    mission_route: bool = False
    """with --mission-slots, the order is a route too (EnvConfig.mission_route, 2 more entries of state): the
    offset to the next corner of the drone's path to its slot, the corner of the planner's own plan"""
    gains: str | None = None
    """the teacher's gains as evaluate.py's apf:FIELD=VALUE,... without the prefix (APFGains or PlannerGains
    fields); None: RING for the APF, PlannerGains' defaults for the planner"""
    preset: str = "state"  # whose env and actor the student gets
    rounds: int = 6
    steps_per_round: int = 20_000
    updates_per_round: int = 3_000
    batch_size: int = 256
    lr: float = 1e-3
    scenarios: tuple[str, ...] = ("static",)
    """the targets the rounds fly: one scenario, or several for each episode to draw one of them
    (EnvConfig.scenario_mix), e.g. static dynamic; the APF's slots move with a moving target"""
    swarm_size_mix: tuple[int, ...] = ()
    """swarm sizes for each episode to draw one of (EnvConfig.swarm_size_mix), e.g. 3 4 5 6 8: the env then
    holds the largest, the others sit out; the APF rings the drones that fly. Empty: the preset's swarm"""
    obstacle_count_mix: tuple[int, ...] = ()
    """obstacle counts for each episode to draw one of (EnvConfig.obstacle_count_mix), e.g. 0 2 4 6 8: the env
    then holds the largest, the rest parked outside the field. Empty: the preset's obstacles"""
    approach_range: tuple[float, float] | None = None
    """m from the swarm's centre to the target in the rounds' episodes, e.g. 16 21 (evaluation's); None: the
    preset's (4 21 for the recipe's env, whose near starts teach the ring's last metres sooner)"""
    init: str | None = None
    """a student (its run directory or .pt) to start from: every round is then flown by it, none by the APF.
    A run directory's decisions.npz (the decisions it learnt from, labelled with its gains) is learnt from
    again, beside the new rounds'"""
    reassign: bool = False
    """label with slots assigned afresh at every decision, from where the drones are then, instead of once
    at the episode's start: the labels become a function of the present state, which is all a memoryless
    student knows (the APF flying round 0 reassigns too)"""
    teacher_share: float = 0.0
    """DAgger's mixing (Ross et al. 2011): in the k-th round the student flies, each drone's decision is the
    teacher's with probability teacher_share**k (the labels are the teacher's either way), so the states flown stay
    near the teacher's while the student takes over; 0: the student's alone"""
    action_repeat: int | None = None
    """the student decides every K env steps and holds its action in between, as its rounds are flown and labelled
    (its saved config's agent.action_repeat, which a camera student distilled from it inherits; the env's
    render_every becomes gcd(K, render_every), so such a student's cameras render for every decision); None: the
    preset's (4)"""
    seed: int = 0
    out: str = "runs/apf_student"


def earlier_decisions(init: str | None) -> dict[str, np.ndarray] | None:
    """The decisions an --init run directory learnt from (its DECISIONS file), to learn from again; None for
    a bare .pt, a run without the file, or no --init."""
    path = Path(init) / DECISIONS if init else None
    return load_arrays(path) if path is not None and path.is_file() else None


def fly(env, apf: APFController, student: OffPolicyAgent, data: DecisionSet, steps: int, repeat: int,
        by_student: bool, reassign: bool, rng: np.random.Generator, teacher_share: float = 0.0) -> dict:
    """Whole episodes until `steps` env steps: every `repeat` steps each flying drone's state is stored
    with the APF's action, and the APF's (round 0) or the student's action is held until the next; with
    `teacher_share` each drone's decision in a student's round is the APF's with that probability."""
    done, success, crashes = 0, [], []
    while done < steps:
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        apf.reset()
        flying, age, over = info["present"], 0, False
        while not over:
            if age % repeat == 0:
                if reassign:
                    apf.reset()
                label = np.clip(apf.act(), -1.0, 1.0)
                data.add(obs, np.flatnonzero(flying), label)
                action = student.act(obs, eval_mode=True) if by_student else label
                if by_student and teacher_share > 0:
                    taught = rng.random(len(label)) < teacher_share
                    action = np.where(taught[:, None], label, action)
            obs, _, terminated, truncated, info = env.step(action)
            flying = ~info["crashed"] & info["present"]
            age, done, over = age + 1, done + 1, terminated or truncated
        success.append(float(info["rounded_up"]))
        crashes.append(float(info["crashed"].sum()))
    return {"env_steps": done, "episodes": len(success), "success": float(np.mean(success)),
            "crashes": float(np.mean(crashes))}


def bc_loss(student: OffPolicyAgent, obs: dict[str, torch.Tensor], target: torch.Tensor) -> torch.Tensor:
    """The executed (tanh) action against the APF's, plus the log-std's pull toward LOG_STD."""
    mean, log_std = student.actor(obs)
    return F.mse_loss(torch.tanh(mean), target) + LOG_STD_WEIGHT * (log_std - LOG_STD).pow(2).mean()


def fit(student: OffPolicyAgent, optimiser, data: DecisionSet, updates: int, batch_size: int,
        rng: np.random.Generator) -> float:
    """Adam steps of bc_loss on minibatches of every decision so far; returns the mean loss of the last 100."""
    student.actor.train()
    losses = []
    for _ in range(updates):
        loss = bc_loss(student, *data.sample(rng.integers(data.size, size=batch_size), student.device))
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    return float(np.mean(losses[-100:]))


def make_teacher(env, teacher: str, gains: str | None, assign: str = "latest", nearest: int = 0,
                 keep_slots: bool = False) -> APFController:
    """The labelling controller on the env's state (bad gains: one EvalError naming the field). It is asked once a
    decision, so the planner keeping its slots replans its paths at every call."""
    from swarm_mj.evaluate import parse_gains

    if teacher == "planner":
        fixed = keep_slots or env.unwrapped.config.mission_slots  # slots fixed for the episode: paths planned anew
        return Planner(env.unwrapped, parse_gains(f"planner:{gains or ''}", PlannerGains), rotations=PLAN_ROTATIONS,
                       assign=assign, nearest=nearest, replan_every=int(fixed), keep_slots=keep_slots)
    return APFController(env.unwrapped, parse_gains(f"apf:{RING if gains is None else gains}"))


def teach(args: Args) -> dict:
    from swarm_mj.train import make_env, seed_everything

    if args.teacher == "planner" and (args.swarm_size_mix or "evasive" in args.scenarios):
        raise SystemExit(f"apf_student.py: --teacher planner plans a ring of every drone round a target that does not "
                         f"flee: --swarm-size-mix {list(args.swarm_size_mix)} and --scenarios {list(args.scenarios)} "
                         "must then hold no size mix and no evasive; use --teacher apf for those")
    if not 0.0 <= args.teacher_share < 1.0:
        raise SystemExit(f"apf_student.py: --teacher-share {args.teacher_share!r} is not allowed; it must be in [0, 1)")
    if args.keep_slots and (args.teacher != "planner" or args.reassign):
        raise SystemExit(f"apf_student.py: --keep-slots keeps the planner's first ring while it replans its paths: it "
                         f"needs --teacher planner (not {args.teacher!r}) and no --reassign (which plans the ring afresh "
                         "at every decision)")
    if args.mission_slots and (args.teacher != "planner" or args.reassign):
        raise SystemExit(f"apf_student.py: --mission-slots gives the planner the order's slots for the episode: it "
                         f"needs --teacher planner (not {args.teacher!r}) and no --reassign")
    if args.mission_route and not args.mission_slots:
        raise SystemExit("apf_student.py: --mission-route tells each drone its route to the mission order's slot: it "
                         "needs --mission-slots")
    if args.action_repeat is not None and (isinstance(args.action_repeat, bool) or args.action_repeat < 1):
        raise SystemExit(f"apf_student.py: --action-repeat {args.action_repeat!r} is not allowed; it must be an integer >= 1")
    cfg: TrainConfig = presets.preset(args.preset)
    if args.action_repeat is not None:
        cfg = cfg.replace(agent=dataclasses.replace(cfg.agent, action_repeat=args.action_repeat),
                          env=cfg.env.replace(render_every=fresh_frame_every(args.action_repeat, cfg.env.render_every)))
    mix = tuple(args.scenarios) if len(args.scenarios) > 1 else ()
    # The student is a state policy on the preset's env (the pixels preset's hides what its cameras
    # cannot see): a camera preset's teacher stage does not apply to it.
    sizes = tuple(args.swarm_size_mix)
    swarm = dict(num_drones=max(sizes), swarm_size_mix=sizes) if sizes else {}
    counts = tuple(args.obstacle_count_mix)
    if counts:
        swarm |= dict(num_obstacles=max(counts), obstacle_count_mix=counts)
    if args.approach_range is not None:
        swarm |= dict(approach_range=tuple(args.approach_range))
    if args.mission_slots:
        swarm |= dict(mission_slots=True, mission_route=args.mission_route)
    cfg = cfg.replace(env=cfg.env.replace(observation="state", scenario=args.scenarios[0], scenario_mix=mix, **swarm),
                      dagger=dataclasses.replace(cfg.dagger, teacher_steps=0), total_steps=args.rounds * args.steps_per_round,
                      out=args.out, seed=args.seed)
    out = Path(args.out)
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    rng = seed_everything(args.seed)
    env = make_env(cfg.env_id, cfg.env_kwargs())
    apf = make_teacher(env, args.teacher, args.gains, args.assign, args.nearest, args.keep_slots)
    student = OffPolicyAgent(env.observation_space, env.action_space, cfg.agent, cfg.torch_device())
    student.num_updates = 1  # counted as trained: evaluate.py and a resumed run act with the actor at once
    if args.init:
        try:
            load_actor(student, load_checkpoint(resolve_checkpoint(args.init)), env.observation_space, f"--init {args.init}",
                       widen=args.mission_slots)
        except CheckpointError as err:
            raise SystemExit(str(err)) from err
    optimiser = adam(student.actor.parameters(), args.lr)
    # At most one decision per flying drone and env step; a round runs its last episode to the end. The
    # rows are np.zeros, whose pages are only touched as they are written.
    earlier = earlier_decisions(args.init)
    kept = 0 if earlier is None else len(earlier["action"])
    bound = args.rounds * (args.steps_per_round + cfg.env.max_steps) * env.unwrapped.num_drones + kept
    data = DecisionSet(bound, per_agent_shapes(env.observation_space), env.action_space.shape[-1],
                       keys=("state",), labels=("action",))
    if earlier is not None:
        data.extend(earlier)
    rows, steps, start = [], 0, time.time()
    for r in range(args.rounds):
        by_student, first = r > 0 or args.init is not None, data.size
        flown = r + (args.init is not None)  # the rounds the student has flown, this one included
        share = args.teacher_share ** flown if by_student else 0.0
        stats = fly(env, apf, student, data, args.steps_per_round, cfg.action_repeat, by_student, args.reassign, rng, share)
        if share > 0:
            stats["teacher_share"] = round(share, 4)
        if r == 0:  # the yardstick for what fitting gained: the untrained (or --init) actor on the first labels
            with torch.no_grad():
                key = "untrained_loss" if args.init is None else "init_loss"
                stats[key] = round(bc_loss(student, *data.sample(np.arange(first, data.size), student.device)).item(), 5)
        loss = fit(student, optimiser, data, args.updates_per_round, args.batch_size, rng)
        steps += stats["env_steps"]
        rows.append({"round": r, "flown_by": "student" if by_student else args.teacher, **stats, "decisions": data.size,
                     "bc_loss": round(loss, 5), "wall_seconds": round(time.time() - start, 1)})
        print(json.dumps(rows[-1]), flush=True)
        counters = {"env_steps": steps, "episodes": 0, "wall_seconds": time.time() - start}
        save_student(out / "checkpoints" / "latest.pt", cfg, (env.observation_space, env.action_space), student, counters, rng)
        save_arrays(out / DECISIONS, data.rows(0, data.size))
    save_student(out / "policy.pt", cfg, (env.observation_space, env.action_space), student, counters, rng)
    env.close()
    planner = args.teacher == "planner"
    return {"teacher": f"{args.teacher}:{args.gains or ''}", "assign": args.assign if planner else None,
            "nearest": args.nearest if planner else None, "keep_slots": args.keep_slots,
            "mission_slots": args.mission_slots, "mission_route": args.mission_route,
            "teacher_share": args.teacher_share,
            "scenarios": list(args.scenarios), "swarm_size_mix": list(sizes),
            "obstacle_count_mix": list(counts), "approach_range": list(cfg.env.approach_range),
            "init": args.init, "init_decisions": kept,
            "reassign": args.reassign, "action_repeat": cfg.action_repeat,
            "preset": args.preset, "seed": args.seed,
            "updates_per_round": args.updates_per_round, "rounds": rows,
            "policy": str(out / "policy.pt")}


if __name__ == "__main__":
    emit(teach(tyro.cli(Args)))
