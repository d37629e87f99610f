"""Compare SAC, DDPG and PPO as in the paper's Table 5, and the shared experience pool against per-drone
pools, at a stated budget; write RESULTS.md.

For every seed it trains (state observations, point_mass dynamics unless --dynamics quadrotor):
SAC, DDPG and PPO on `static` and on `dynamic`, SAC with --pool independent on both, and with
--obs pixels also SAC on pixels on `static`; each run in its own directory under --out. Then it
evaluates every run with evaluate.py's code (--episodes random layouts per scenario, plus the four
fixed layouts on static) next to the scripted references (--references: the APF controller unless told, the
path planners on request), and writes --results: the Table 5 layout with our
numbers (mean ± std over seeds of each seed's episode means) beside the paper's, learning curves (mean
over seeds), shared vs independent curves, trajectory figures, and a reading generated from the numbers.

--recipe trains each method with the `state` preset's knobs that apply to it (recipe_sections);
--policies NAME=PATH[,PATH...] evaluates policy files (the camera-only preset's runs) beside the runs, a row
each NAME, its files that row's seeds; evaluate.py's guards may follow for that row alone
('NAME=PATH --depth-shield 0.3 --geofence 0.5'), which is then evaluated in its own call, under the group's folder.

Resumable: a run directory whose policy.pt reached --total-steps is not retrained, any other holding
checkpoints/latest.pt is resumed (a larger --total-steps continues finished runs, their pools
refilled), and an evaluation whose report.json is newer than all its policies is not rerun.
--skip-train only re-evaluates and re-reports whatever run directories exist.

    MUJOCO_GL=egl python bench/compare.py --total-steps 100000 --seeds 0 1 2
    MUJOCO_GL=egl python bench/compare.py --total-steps 3000 --seeds 0 --max-steps 100 \\
        --eval-max-steps 100 --episodes 3 --learning-starts 2500 --out /tmp/cmp --results /tmp/cmp/RESULTS.md
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # idle OpenMP threads must not spin on 2 cores
os.environ.setdefault("MUJOCO_GL", "egl")

import tyro  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from compare_report import REFERENCES, guarded_dir, write_results  # noqa: E402

from swarm_mj import eval_cli  # noqa: E402
from swarm_mj.config import LAYOUTS, EnvConfig, check_positive  # noqa: E402
from swarm_mj.geofence import check_margin  # noqa: E402
from swarm_mj.training import presets  # noqa: E402
from swarm_mj.training.legacy import nest_flat_config  # noqa: E402
from swarm_mj.rl.offpolicy import OffPolicyConfig  # noqa: E402
from swarm_mj.training.sweep import pending, run_on_ray, train_on_ray, trained_steps  # noqa: E402
from swarm_mj.training.train_config import TrainConfig  # noqa: E402
from swarm_mj.train import train  # noqa: E402


GUARDS = ("depth-shield", "obstacle-berth", "geofence")  # evaluate.py's flags that a --policies row may carry


@dataclass
class CompareConfig:
    """Train and evaluate SAC, DDPG, PPO (and SAC with per-drone pools); write RESULTS.md."""

    total_steps: int = 100_000  # env steps per run (each gives 5 transitions)
    seeds: tuple[int, ...] = (0, 1, 2)
    dynamics: Literal["point_mass", "quadrotor"] = "point_mass"
    obs: Literal["state", "pixels"] = "state"  # pixels: also a SAC-on-pixels row (static)
    out: str = "runs/compare"  # one run directory per method, scenario and seed; evaluations in OUT/eval
    results: str = "RESULTS.md"
    figures: str = "results"  # PNGs that RESULTS.md links to (relative links when under its folder)
    episodes: int = 20  # evaluation episodes per policy and scenario (paper: 20)
    eval_seed: int = 1_000  # first evaluation episode seed: never a training seed's first layout
    max_steps: int = 600  # training episode limit
    eval_max_steps: int | None = None  # evaluation episode limit; None: the env's 600
    num_envs: int = 1
    jobs: int = 1
    """training runs (then evaluation groups) at once on this machine, each a Ray task with one CPU and one
    torch thread; 1: all in this process"""
    ray_address: str | None = None  # a Ray cluster to run the training runs on ("auto": the one `ray start` made)
    learning_starts: int | None = None  # None: TrainConfig's 10,000 transitions
    checkpoint_every: int = 10_000
    save_pool: bool = False
    """checkpoint each run's experience pool too (train.py --save-pool; about 30 MB a state run at 150,000 env
    steps): a comparison stopped and resumed then trains the same networks as one never stopped"""
    skip_train: bool = False
    # Overrides of the paper's hyperparameters, applied to every method alike (None: the paper's).
    gamma: float | None = None
    lr: float | None = None  # actor, critic and (SAC) alpha learning rates
    batch_size: int | None = None  # SAC/DDPG batch, PPO minibatch
    policies: tuple[str, ...] = ()
    """policy files evaluated beside the runs, a row each: NAME=PATH[,PATH...] (the row's seeds, one file
    each), or PATH (named by its file), e.g. 'SAC camera-only (pixels preset)=seed0/policy.pt,seed1/policy.pt';
    evaluate.py's guards may follow, for that row alone (evaluated apart from the others, without the references):
    'SAC camera-only, shielded=results/pixels_targets.pt --depth-shield 0.3 --geofence 0.5'."""
    methods: tuple[str, ...] = ()
    """only these rows, trained and evaluated (names as in RESULTS.md: SAC, DDPG, PPO, 'SAC independent',
    'SAC pixels'); empty: all. Two commands with disjoint --methods can share one --out on two machines."""
    references: tuple[str, ...] = ("apf",)
    """scripted controllers flown beside the rows, a row each, by their evaluate.py names: apf (the potential field),
    planner (the privileged path planner), planner-depth (the same round the obstacles the depth cameras map)"""
    recipe: bool = False
    """the `state` preset's knobs where they apply (recipe_sections) instead of the paper's: its env (near
    starts, neighbour velocities) for every method, its learner for SAC and DDPG, its discount for PPO."""

    def __post_init__(self) -> None:
        check_positive("jobs", self.jobs, integer=True)
        unknown = [r for r in self.references if r not in REFERENCES]
        if unknown:
            raise ValueError(f"references={unknown!r} are not scripted references; choose from {list(REFERENCES)}")
        allowed = [m.name for m in full_plan(self)]
        unknown = [m for m in self.methods if m not in allowed]
        if unknown:
            raise ValueError(f"methods={unknown!r} are not rows of this comparison; choose from {sorted(set(allowed))}")
        for name, paths in self.extra_policies().items():
            for path in paths:
                if not Path(path).is_file():
                    raise ValueError(f"policies: {name}={path!r} is not a policy file")
        self.policy_guards()  # each row's guards, checked by name

    def _rows(self) -> list[tuple[str, list[str], list[str]]]:
        """--policies as (row name, its files, the words after them)."""
        rows = []
        for entry in self.policies:
            files, *guards = entry.split(" --")
            name, paths = files.split("=", 1) if "=" in files else (Path(files.strip()).stem, files)
            rows.append((name.strip(), [path.strip() for path in paths.split(",")], guards))
        return rows

    def extra_policies(self) -> dict[str, list[str]]:
        """--policies as {row name: its files, one a seed}."""
        return {name: paths for name, paths, _ in self._rows()}

    def policy_guards(self) -> dict[str, list[str]]:
        """{row name: its evaluate.py guard flags, e.g. ['--depth-shield', '0.3']} for the rows that name any."""
        out = {}
        for name, _, guards in self._rows():
            argv = []
            for guard in guards:
                flag, _, value = guard.strip().partition(" ")
                try:
                    check_margin(float(value), flag)
                except ValueError:
                    flag = None
                if flag not in GUARDS:
                    raise ValueError(f"policies: {name}: {'--' + guard.strip()!r} is not allowed; a row's guards are "
                                     f"{[f'--{g} M' for g in GUARDS]}, M a positive number of metres")
                argv += [f"--{flag}", value.strip()]
            if argv:
                out[name] = argv
        return out


@dataclass(frozen=True)
class Method:
    algo: str
    scenario: str
    pool: str = "shared"
    obs: str = "state"

    @property
    def name(self) -> str:
        extra = [x for x in (self.pool if self.pool != "shared" else "", self.obs if self.obs != "state" else "") if x]
        return " ".join([self.algo.upper(), *extra])

    def run_dir(self, out: Path, seed: int) -> Path:
        return out / f"{self.name.lower().replace(' ', '_')}_{self.scenario}_seed{seed}"


@dataclass
class Group:
    """One evaluate.py call: these methods' runs plus the references, on one scenario (random or fixed layouts)."""
    name: str
    scenario: str
    layouts: bool
    methods: list[Method] = field(default_factory=list)


def full_plan(cfg: CompareConfig) -> list[Method]:
    methods = [Method(algo, sc) for sc in ("static", "dynamic") for algo in ("sac", "ddpg", "ppo")]
    methods += [Method("sac", sc, pool="independent") for sc in ("static", "dynamic")]
    if cfg.obs == "pixels":
        methods.append(Method("sac", "static", obs="pixels"))
    return methods


def plan(cfg: CompareConfig) -> list[Method]:
    """The comparison's methods, or the --methods among them."""
    return [m for m in full_plan(cfg) if not cfg.methods or m.name in cfg.methods]


def changed(config, default) -> dict:
    """The fields of a config dataclass that differ from its defaults."""
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)
            if getattr(config, f.name) != getattr(default, f.name)}


def recipe_sections(algo: str) -> dict:
    """The state preset's knobs, by the section they apply to. PPO takes its discount only: the learning
    rates and batch were tuned for the off-policy critic, and warm-up and mirrored replay are replay-pool
    knobs (a mirrored sample would be off-policy for PPO's ratio)."""
    recipe = presets.state()
    learner = {"ppo": {"gamma": recipe.agent.gamma}} if algo == "ppo" else {"agent": changed(recipe.agent, OffPolicyConfig())}
    return {"env": changed(recipe.env, EnvConfig()), **learner, "torch_threads": recipe.torch_threads}


def recipe_line(cfg: CompareConfig) -> str:
    """With --recipe, RESULTS.md's words for the state preset's knobs each method was trained with."""
    if not cfg.recipe:
        return ""
    sac, ppo = recipe_sections("sac"), recipe_sections("ppo")
    return (f"the `state` preset's recipe where it applies (env {sac['env']} for all; SAC and DDPG {sac['agent']}; "
            f"PPO {ppo['ppo']}: its learning rates and batch are its own, warm-up and mirrored replay are replay-pool "
            "knobs); otherwise ")


def train_config(cfg: CompareConfig, m: Method, seed: int) -> TrainConfig:
    extra = {} if cfg.learning_starts is None else {"learning_starts": cfg.learning_starts}
    if cfg.gamma is not None:
        extra["gamma"] = cfg.gamma
    if cfg.lr is not None:
        extra.update(actor_lr=cfg.lr, critic_lr=cfg.lr, alpha_lr=cfg.lr)
    if cfg.batch_size is not None:
        extra["batch_size"] = cfg.batch_size
    # Each flag goes to the sections that declare it: --gamma, --lr and --batch-size to SAC/DDPG and PPO alike.
    flat = dict(algo=m.algo, pool=m.pool, scenario=m.scenario, obs=m.obs, dynamics=cfg.dynamics,
                total_steps=cfg.total_steps, seed=seed, max_steps=cfg.max_steps, num_envs=cfg.num_envs,
                checkpoint_every=cfg.checkpoint_every, save_pool=cfg.save_pool, out=str(m.run_dir(Path(cfg.out), seed)),
                **extra)
    nested = nest_flat_config(flat, defaults={})
    if cfg.recipe:  # the recipe under the flags: --gamma, --lr and --batch-size still override it
        recipe = recipe_sections(m.algo)
        nested = recipe | {k: recipe[k] | v if isinstance(v, dict) and k in recipe else v for k, v in nested.items()}
    return TrainConfig.from_dict(nested)


def pending_runs(cfg: CompareConfig, methods: list[Method]) -> list[TrainConfig]:
    """The runs still to train (swarm_mj.training.sweep.pending: one whose policy.pt has the budget is done, one
    holding a checkpoint resumes, so a larger --total-steps continues finished runs), per-drone pools
    first: five learners update five times as often, so they are the longest."""
    ordered = sorted(methods, key=lambda m: m.pool == "shared")
    return pending([train_config(cfg, m, seed) for m in ordered for seed in cfg.seeds])


def train_all(cfg: CompareConfig, methods: list[Method]) -> None:
    todo = pending_runs(cfg, methods)
    if cfg.jobs == 1 and cfg.ray_address is None:
        for tc in todo:
            out = train(tc)
            if trained_steps(out) < tc.total_steps:  # Ctrl-C or SIGTERM stopped it (checkpointed): stop here too
                raise SystemExit(f"compare: {out} stopped before its {tc.total_steps:,} env steps; "
                                 "the same command resumes it and the runs after it")
        return
    # Ray tasks with one CPU and one torch thread each: `jobs` at once here, or the cluster's CPUs.
    try:
        for out in train_on_ray(todo, cfg.jobs, cfg.ray_address):
            print(f"[compare] {out}: done", flush=True)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the running runs have checkpointed (train_on_ray)
        raise SystemExit("compare: stopped; the same command resumes every unfinished run") from None


def policy_file(run: Path) -> Path | None:
    for p in (run / "policy.pt", run / "checkpoints" / "latest.pt"):
        if p.is_file():
            return p
    return None


def run_of(checkpoint: Path) -> Path:
    """The run directory of RUN/policy.pt or RUN/checkpoints/latest.pt."""
    return checkpoint.parent.parent if checkpoint.parent.name == "checkpoints" else checkpoint.parent


def groups(methods: list[Method]) -> list[Group]:
    static = [m for m in methods if m.scenario == "static"]
    return [Group("static", "static", False, static), Group("static_layouts", "static", True, static),
            Group("dynamic", "dynamic", False, [m for m in methods if m.scenario == "dynamic"])]


def up_to_date(out: Path, files: list[Path], builtins: tuple[str, ...] | list[str] = ()) -> bool:
    """Whether out/report.json has evaluated every one of `files` (policies or run directories) since they
    last changed, and every one of the `builtins` (the references)."""
    report = out / "report.json"
    if not report.is_file():
        return False
    results = json.loads(report.read_text())["results"]
    if not {e["policy"] for e in results} >= set(builtins):
        return False
    sources = [Path(e["source"]) for e in results]
    done = {str(run_of(p).resolve()) for p in sources} | {str(p.resolve()) for p in sources}
    newest = max([(policy_file(f) or f).stat().st_mtime for f in files], default=0.0)
    return {str(f.resolve()) for f in files} <= done and report.stat().st_mtime > newest


def group_jobs(cfg: CompareConfig, g: Group) -> list[tuple[Path, list[str] | None]]:
    """The group's evaluate.py calls, each (its report folder, its argv; None when that report is newer than all
    it flies): the existing runs, the --policies without guards and the references; then each guarded row on its own."""
    runs = [r for m in g.methods for s in cfg.seeds if policy_file(r := m.run_dir(Path(cfg.out), s))]
    guards = cfg.policy_guards()
    plain = [Path(p) for name, paths in cfg.extra_policies().items() if name not in guards for p in paths]
    out = Path(cfg.out) / "eval" / g.name
    # Every policy is flown on the compared dynamics (a shipped policy keeps its own observations).
    # Absolute paths: a Ray task's working directory is Ray's, not this shell's.
    tail = ["--scenario", g.scenario, "--dynamics", cfg.dynamics, "--seed", str(cfg.eval_seed), "--no-progress"]
    tail += ["--layouts", ",".join(LAYOUTS)] if g.layouts else ["--episodes", str(cfg.episodes)]
    if cfg.eval_max_steps is not None:
        tail += ["--max-steps", str(cfg.eval_max_steps)]
    calls = [(out, [*runs, *plain], list(cfg.references), [])]
    calls += [(out / guarded_dir(name, flags), [Path(p) for p in cfg.extra_policies()[name]], [], flags)
              for name, flags in guards.items()]
    jobs = []
    for folder, files, also, flags in calls:
        if up_to_date(folder, files, also):
            print(f"[compare] eval {g.name} ({folder.name}): up to date, skipped", flush=True)
            jobs.append((folder, None))
            continue
        argv = [*(str(f.resolve()) for f in files), *also, *tail, *flags, "--out", str(folder.resolve())]
        print(f"[compare] eval {g.name} ({folder.name}): {len(files)} policies{''.join(' + ' + r for r in also)} "
              f"{' '.join(flags)}".rstrip(), flush=True)
        jobs.append((folder, argv))
    return jobs


def evaluate_groups(cfg: CompareConfig, gs: list[Group]) -> dict[str, Path]:
    """Each group's evaluate.py call where its report is out of date: in turn here, or with --jobs /
    --ray-address as Ray tasks of one CPU each (static and dynamic take about as long, so 2 jobs halve it)."""
    jobs = {g.name: group_jobs(cfg, g) for g in gs}
    todo = [argv for calls in jobs.values() for _, argv in calls if argv]
    if todo:
        local = cfg.jobs == 1 and cfg.ray_address is None
        codes = map(eval_cli.main, todo) if local else run_on_ray(eval_cli.main, todo, cfg.jobs, cfg.ray_address, retries=0)
        if any(code != 0 for code in codes):
            raise SystemExit("compare: evaluate.py failed on a group (its error is printed above)")
    return {name: calls[0][0] for name, calls in jobs.items()}  # the guarded rows' reports lie under it


def main(cfg: CompareConfig) -> Path:
    t0 = time.time()
    methods = plan(cfg)
    if not cfg.skip_train:
        train_all(cfg, methods)
    evals = evaluate_groups(cfg, groups(methods))
    path = write_results(cfg, methods, evals, wall_seconds=time.time() - t0, recipe=recipe_line(cfg))
    print(f"[compare] wrote {path}", flush=True)
    return path


if __name__ == "__main__":
    main(tyro.cli(CompareConfig))
