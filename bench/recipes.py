"""One command for each shipped DAgger policy: the stages that made it, each started from the ones before, with
the flags BENCHMARKS.md records for them.

    MUJOCO_GL=egl python bench/recipes.py pixels_targets --out runs/recipes
    MUJOCO_GL=egl python evaluate.py runs/recipes/targets_cams --scenario dynamic --depth-shield 0.3

The policies share their first stages. State students learn the scripted ring by DAgger (bench/apf_student.py):
a mix of swarm sizes, then of fields, then the three targets. Camera stages (distill.py) teach a teacher's
actions to the camera-only actor, each going on from the last. A policy is its last stage's run directory:

    results/state_ring_sizes_student.pt   ring_sizes30       1 stage
    results/pixels_sizes_fields.pt        fields_cams        4 stages
    results/state_ring_fields_student.pt  fields3            3 stages (state only)
    results/state_ring_targets_student.pt ev6_evasive        9 stages (state only)
    results/pixels_targets.pt             targets_cams       12 stages, about 4 hours on a 2-core CPU
    results/state_route_student.pt        route_seed31       10 stages (state only)
    results/pixels_route.pt               route_cams31b      18 stages, about 5.6 hours
    results/state_route_10hz_student.pt   route_10hz31       11 stages (state only)
    results/pixels_route_10hz.pt          route_10hz_cams31  20 stages, about 6.2 hours
    results/state_route_ff_student.pt     route_ff31         12 stages (state only)
    results/pixels_route_ff.pt            route_ff_cams31    22 stages, about 6.7 hours

A finished stage is recorded in <out>/recipe.json and skipped, so the same command resumes a stopped recipe (a
camera stage at its next round, distill.py --resume; a state stage from its first), and another policy into the
same --out (or named beside it) reuses the stages they share. Each stage's output goes to <out>/logs/<stage>.log.
`--jobs 2` runs two stages at once where the chain allows (2.9 h of the 4 on 2 cores); `--seed-offset K` is another
training seed. `--smoke` flies every stage one short round, to check a whole chain on a new install in minutes (its
policy is untrained).
"""

from __future__ import annotations

import json
import os
import string
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swarm_mj.config import check_non_negative_int, check_positive  # noqa: E402
from swarm_mj.training.checkpoint import atomic_write_text  # noqa: E402

RING = "ring_radius=1.85,v_cap=1.95,drone_range=2.1,chord_range=0.92"  # the scripted ring for 3-8 drones
STATE = ("--preset", "pixels", "--reassign", "--gains", RING)  # every state stage: what the cameras see of others
# The torch threads the camera stages were recorded with (a sum over other threads may round otherwise).
ONE = ("--torch-threads", "1")
FAR = ("--approach-range", "16", "21")  # evaluation's starts
# The route stages' state student: the path planner labels, each drone told its mission slot and route corner.
ROUTE = ("--preset", "pixels", "--teacher", "planner", "--mission-slots", "--mission-route", "--teacher-share", "0.6")
TOOLS = {"apf_student": "bench/apf_student.py", "distill": "distill.py"}
UPDATES = {"apf_student": 12_000, "distill": 4_000}  # actor updates a round, unless a stage names its own
RECORD = "recipe.json"


@dataclass(frozen=True)
class Stage:
    name: str  # its run directory under --out; "{name}" in a later stage's flags is that directory
    tool: Literal["apf_student", "distill"]
    rounds: int
    flags: tuple[str, ...]
    seconds: int  # its wall time in BENCHMARKS.md (2-core AMD EPYC VM, mostly beside another job)
    seed: int = 0
    steps: int = 20_000  # env steps a round
    updates: int | None = None  # actor updates a round; None: the tool's (UPDATES)
    worlds: int = 8  # a camera stage's batched worlds (distill.py --dagger.num-worlds)


def sizes(*n: int) -> tuple[str, ...]:
    return tuple(str(k) for k in n)


FIELDS = ("--obstacle-count-mix", *sizes(0, 2, 4, 6, 8))
STAGES = (
    Stage("ring_sizes30", "apf_student", 30, (*STATE, "--swarm-size-mix", *sizes(3, 4, 5, 6, 8)), 2299),
    Stage("ring_sizes_cams", "distill", 6, ("--teacher", "{ring_sizes30}"), 998),
    # A bare .pt: the students' decisions were not kept between these stages when the policy was made.
    Stage("fields", "apf_student", 10, (*STATE, "--swarm-size-mix", *sizes(3, 4, 5, 6, 8, 8), *FIELDS,
                                        "--init", "{ring_sizes30}/policy.pt"), 780, seed=1),
    Stage("fields_cams", "distill", 6, ("--teacher", "{fields}", "--init-actor", "{ring_sizes_cams}", *ONE), 1706),
    Stage("fields3", "apf_student", 15, (*STATE, "--swarm-size-mix", *sizes(3, 3, 4, 5, 6, 8, 8, 8), *FIELDS,
                                         "--init", "{fields}/policy.pt"), 1032, seed=3),
    Stage("fields3_cams", "distill", 4, ("--teacher", "{fields3}", "--init-actor", "{fields_cams}", *ONE), 933),
    Stage("cams8", "distill", 6, ("--teacher", "{fields3}", "--init-actor", "{fields3_cams}", *ONE), 1278, seed=4),
    Stage("evasive", "apf_student", 14, (*STATE, "--scenarios", "static", "dynamic", "evasive", "evasive",
                                         "--init", "{fields3}/policy.pt"), 906, seed=5),
    Stage("evasive2", "apf_student", 10, (*STATE, "--scenarios", "dynamic", "evasive", "evasive", "evasive",
                                          "--init", "{evasive}"), 660, seed=6),
    Stage("evasive3", "apf_student", 10, (*STATE, "--scenarios", "dynamic", "evasive", "evasive", "evasive", *FAR,
                                          "--init", "{evasive2}"), 952, seed=8),
    Stage("evasive_cams", "distill", 6, ("--teacher", "{evasive2}", "--init-actor", "{cams8}", *ONE), 1622, seed=7),
    Stage("ev4_control", "apf_student", 10, (*STATE, *FAR, "--scenarios", "static", "dynamic", "evasive", "evasive",
                                             "--init", "{evasive3}/policy.pt"), 660, seed=10),
    Stage("ev5_evasive", "apf_student", 10, (*STATE, *FAR, "--scenarios", "evasive", "--init", "{ev4_control}"), 632,
          seed=12),
    Stage("ev6_evasive", "apf_student", 10, (*STATE, *FAR, "--scenarios", "evasive", "--init", "{ev5_evasive}"), 813,
          seed=13),
    # Taught by stage 3 (evasive3), the teacher of the time, not by the shipped state student (ev6_evasive).
    Stage("targets_cams", "distill", 6, ("--teacher", "{evasive3}", "--init-actor", "{evasive_cams}", "--keep-decisions",
                                         *ONE), 1462, seed=9),
    # The path planner told as a mission order (BENCHMARKS.md, "The route as a mission order"): from the shipped
    # state and camera students as bare .pt files, their decisions not learnt again; the camera stages on one world.
    Stage("route_seed31", "apf_student", 20, (*ROUTE, "--scenarios", "static", "dynamic", *FAR,
                                              "--init", "{ev6_evasive}/policy.pt"), 1186, seed=31, steps=15_000,
          updates=8_000),
    Stage("route_cams31", "distill", 6, ("--teacher", "{route_seed31}", "--init-actor", "{targets_cams}/policy.pt",
                                         "--keep-decisions", *ONE), 1040, seed=41, updates=3_000, worlds=1),
    Stage("route_cams31b", "distill", 6, ("--teacher", "{route_seed31}", "--init-actor", "{route_cams31}",
                                          "--keep-decisions", *ONE), 1083, seed=43, updates=3_000, worlds=1),
    # Both route students again, deciding every 2 steps (BENCHMARKS.md, "Trained to decide every 2 steps"): 8 state
    # rounds labelled at that rate from the 20-round student, then 6 camera rounds from the 12-round camera student.
    Stage("route_10hz31", "apf_student", 8, (*ROUTE, "--scenarios", "static", "dynamic", *FAR, "--action-repeat", "2",
                                             "--init", "{route_seed31}"), 496, seed=47, steps=15_000, updates=8_000),
    Stage("route_10hz_cams31", "distill", 6, ("--teacher", "{route_10hz31}", "--init-actor", "{route_cams31b}",
                                              "--keep-decisions", *ONE), 1925, seed=49, updates=3_000, worlds=1),
    # The planner feeding a moving target's velocity forward only near the slot (BENCHMARKS.md, "The moving target's
    # velocity fed forward near the slot only"): 8 state rounds from the 10 Hz state student, its labels alone, then 6
    # camera rounds from the 10 Hz camera student, the new labels alone.
    Stage("route_ff31", "apf_student", 8, (*ROUTE, "--gains", "feed_within=2", "--scenarios", "static", "dynamic", *FAR,
                                           "--action-repeat", "2", "--init", "{route_10hz31}/policy.pt"), 462, seed=57,
          steps=15_000, updates=8_000),
    Stage("route_ff_cams31", "distill", 6, ("--teacher", "{route_ff31}", "--init-actor", "{route_10hz_cams31}/policy.pt",
                                            *ONE), 1222, seed=59, updates=3_000, worlds=1),
)
POLICIES = {"pixels_targets": "targets_cams", "pixels_sizes_fields": "fields_cams", "state_ring_sizes_student": "ring_sizes30",
            "state_ring_fields_student": "fields3", "state_ring_targets_student": "ev6_evasive",
            "state_route_student": "route_seed31", "pixels_route": "route_cams31b",
            "state_route_10hz_student": "route_10hz31", "pixels_route_10hz": "route_10hz_cams31",
            "state_route_ff_student": "route_ff31", "pixels_route_ff": "route_ff_cams31"}  # results/<key>.pt


@dataclass
class Args:
    policies: tyro.conf.Positional[tuple[Literal[tuple(POLICIES)], ...]] = ("pixels_targets",)
    """the results/<policy>.pt to make, one or several: their stages run once each"""
    out: str = "runs/recipes"  # the recipes' folder: a run directory per stage, logs/, recipe.json
    seed_offset: int = 0
    """added to every stage's seed: another training seed of the same recipe (0: the recorded one, whose last
    stages are compared with the shipped policies)"""
    smoke: bool = False
    """every stage one round of 100 env steps and 2 updates (distill.py on 2 worlds): the chain end to end in
    minutes, to check an install; the policy it leaves is untrained"""
    jobs: int = 1
    """stages run at once, each as soon as the stages it starts from are done (the chain's longest path is
    2.9 of its 4.1 recorded hours); each stage keeps about one core busy"""
    dry_run: bool = False  # print the stages' commands and stop

    def __post_init__(self) -> None:
        check_positive("jobs", self.jobs, integer=True)
        check_non_negative_int("seed_offset", self.seed_offset)


def chain(*policies: str) -> list[Stage]:
    """The stages the policies need, in the order they run: their last stages and every stage those start from."""
    by_name = {s.name: s for s in STAGES}
    needed, todo = set(), [POLICIES[p] for p in policies]
    while todo:
        name = todo.pop()
        if name not in needed:
            needed.add(name)
            todo += reads(by_name[name])
    return [s for s in STAGES if s.name in needed]


def placeholders(flag: str) -> list[str]:
    return [name for _, name, _, _ in string.Formatter().parse(flag) if name]


def reads(stage: Stage) -> set[str]:
    """The earlier stages a stage starts from."""
    return {name for flag in stage.flags for name in placeholders(flag)}


@dataclass(frozen=True)
class Folder:
    """A recipes folder and how its stages run: the seeds' offset, and the recorded budgets or --smoke's."""

    out: Path
    smoke: bool = False
    seed_offset: int = 0

    def budget(self, stage: Stage) -> tuple[str, ...]:
        rounds, steps = (1, 100) if self.smoke else (stage.rounds, stage.steps)
        updates = 2 if self.smoke else stage.updates or UPDATES[stage.tool]
        if stage.tool == "apf_student":
            return "--rounds", str(rounds), "--steps-per-round", str(steps), "--updates-per-round", str(updates)
        return ("--dagger.num-worlds", "2" if self.smoke else str(stage.worlds), "--dagger.rounds", str(rounds),
                "--dagger.steps-per-round", str(steps), "--dagger.updates-per-round", str(updates))

    def command(self, stage: Stage) -> list[str]:
        """The stage's command line, run from the repository root; a camera stage resumes a stopped run of itself."""
        dirs = {s.name: str(self.out / s.name) for s in STAGES}
        flags = [flag.format(**dirs) for flag in stage.flags]
        resume = ("--resume",) if stage.tool == "distill" else ()
        return [sys.executable, TOOLS[stage.tool], *flags, "--seed", str(stage.seed + self.seed_offset),
                *self.budget(stage), *resume, "--out", dirs[stage.name]]

    def load_record(self) -> dict:
        """<out>/recipe.json: the finished stages. A folder of a smoke recipe, or of another seed offset, is refused."""
        path, kind = self.out / RECORD, {"smoke": self.smoke, "seed_offset": self.seed_offset}
        record = json.loads(path.read_text()) if path.is_file() else {**kind, "stages": {}}
        held = {"smoke": record["smoke"], "seed_offset": record.get("seed_offset", 0)}
        if held != kind:
            raise SystemExit(f"recipes.py: {self.out} holds a recipe with {held}; {kind} needs another --out")
        return record

    def start(self, stage: Stage) -> subprocess.Popen:
        """Starts one stage, its output appended to <out>/logs/<name>.log."""
        log = self.out / "logs" / f"{stage.name}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        argv = self.command(stage)
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        if stage.tool == "apf_student":  # it leaves torch its default threads; the recorded runs had one
            env["OMP_NUM_THREADS"] = "1"
        with log.open("a") as f:
            f.write(f"$ {' '.join(argv[1:])}\n")
            f.flush()
            return subprocess.Popen(argv, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, env=env)

    def finish(self, stage: Stage, seconds: float, record: dict) -> None:
        """Records a finished stage (atomically), with its distance from the shipped policy it makes, if any."""
        entry = record["stages"][stage.name] = {"command": self.command(stage)[1:], "wall_seconds": round(seconds, 1)}
        recorded = not self.smoke and self.seed_offset == 0
        for policy in (p for p, last in POLICIES.items() if last == stage.name and recorded):
            entry |= against_shipped(self.out / stage.name, policy)
            print(f"  {stage.name} against results/{policy}.pt: largest weight difference "
                  f"{entry['max_abs_weight_difference']}", flush=True)
        atomic_write_text(self.out / RECORD, json.dumps(record, indent=2))


Running = dict[str, tuple[Stage, subprocess.Popen, float]]  # by name: the stage, its process, when it started


def first_to_end(running: Running) -> str:
    while True:
        for name, (_, proc, _) in running.items():
            if proc.poll() is not None:
                return name
        time.sleep(1.0)


def against_shipped(run: Path, policy: str) -> dict:
    """How far the run's actor is from results/<policy>.pt's: the largest difference of any weight, 0.0 when the
    recipe made the shipped policy again (the stages are seeded; the machine's float sums may differ)."""
    import torch

    from swarm_mj.training.checkpoint import load_checkpoint, resolve_checkpoint

    shipped = ROOT / "results" / f"{policy}.pt"
    mine, theirs = (load_checkpoint(resolve_checkpoint(p))["agent"]["actor"] for p in (run, shipped))
    if mine.keys() != theirs.keys() or any(mine[k].shape != theirs[k].shape for k in mine):
        return {"shipped": str(shipped.relative_to(ROOT)), "max_abs_weight_difference": None}
    gap = max(float((mine[k].double() - theirs[k].double()).abs().max()) for k in mine if torch.is_floating_point(mine[k]))
    return {"shipped": str(shipped.relative_to(ROOT)), "max_abs_weight_difference": gap}


def main(args: Args) -> Path:
    folder, stages = Folder(Path(args.out).resolve(), args.smoke, args.seed_offset), chain(*args.policies)
    finals = [folder.out / POLICIES[p] for p in args.policies]
    if args.dry_run:
        for stage in stages:
            print(" ".join(folder.command(stage)[1:]))
        return finals[-1]
    folder.out.mkdir(parents=True, exist_ok=True)
    record = folder.load_record()
    todo = [s for s in stages if s.name not in record["stages"]]
    hours = sum(s.seconds for s in todo) / 3600
    print(f"{' '.join(args.policies)}: {len(stages) - len(todo)} of {len(stages)} stages done; {len(todo)} to run"
          + ("" if args.smoke else f", about {hours:.1f} h on a 2-core CPU one at a time"), flush=True)
    running: Running = {}
    try:
        run_all(folder, todo, record, running, args)
    except KeyboardInterrupt:  # Ctrl-C reaches the stages too: each stops at its own pace
        for _, proc, _ in running.values():
            proc.wait()
        raise SystemExit(f"recipes.py: interrupted; the stages done are in {folder.out / RECORD}, and the same command "
                         "goes on from them") from None
    for policy, final in zip(args.policies, finals):
        print(f"{policy}: {final} (python evaluate.py {final})")
    return finals[-1]


def run_all(folder: Folder, todo: list[Stage], record: dict, running: Running, args: Args) -> None:
    """Runs the stages to do, up to args.jobs at once, each once the stages it starts from are recorded done."""
    failed: list[str] = []
    while (todo and not failed) or running:
        ready = [s for s in todo if reads(s) <= set(record["stages"])] if not failed else []
        for stage in ready[:args.jobs - len(running)]:
            todo.remove(stage)
            running[stage.name] = stage, folder.start(stage), time.time()
            print(f"{stage.name}: {stage.tool} {1 if args.smoke else stage.rounds} rounds started"
                  + ("" if args.smoke else f" (recorded {stage.seconds / 60:.0f} min)"), flush=True)
        name = first_to_end(running)
        stage, proc, start = running.pop(name)
        if proc.returncode != 0:
            failed.append(f"stage {name} exited {proc.returncode}; see {folder.out / 'logs' / (name + '.log')}")
            continue
        folder.finish(stage, time.time() - start, record)
        print(f"{name}: done in {record['stages'][name]['wall_seconds'] / 60:.1f} min", flush=True)
    if failed:  # the stages running beside a failed one are let finish: nothing done is lost
        raise SystemExit(f"recipes.py: {'; '.join(failed)}. The same command goes on from it")


if __name__ == "__main__":
    main(tyro.cli(Args))
