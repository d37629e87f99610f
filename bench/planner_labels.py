"""Which part of the planner's label can a student not learn from its own observation? Fits on decisions the
planner flew.

bench/planner_bars.py's planner rounds up every held-out episode at issue 17's static bars, but its DAgger students
(`apf_student.py --teacher planner`) plateau at 50-70% with a fit loss that grows round by round. This flies the
planner (replanned every decision, its action held between, as a DAgger round flies it) on the `pixels` preset's env,
and at every decision stores each flying drone's observation (what the cameras see of the neighbours) with the labels
of several teachers on that same state: the planner, the planner without its neighbour pushes, the planner with a
1 m clearance, the APF ring that `apf_student.py` taught before, the planner keeping the ring it chose at the
episode's start (its paths planned afresh), and bench/berth_bars.py's local heading round the 2 nearest cylinders.
Then it fits the student's actor MLP (and a wider one) to each label set by the loss apf_student.py uses, and
reports the loss on decisions of episodes held out of the fit: a label the observation determines is fitted about
as well as the APF's. The planners' labels are fitted again from the observation with what it leaves out appended
(every obstacle, the drone's slot, both, its path's next corner), to name the part a student would need to be given
or to infer.

    MUJOCO_GL=egl python bench/planner_labels.py --episodes 64 --seed 906100 --updates 8000 \
        --out bench/results/planner_labels_epyc.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from apf_student import PLAN_ROTATIONS, make_teacher  # noqa: E402
from common import machine  # noqa: E402
from berth_bars import Berth, BerthGains  # noqa: E402
from planner_bars import Planner, PlannerGains  # noqa: E402

from swarm_mj.rl.networks import ACTOR_HIDDEN, mlp  # noqa: E402
from swarm_mj.task.observations import LOCAL_SCALE, OBS_LIMIT  # noqa: E402
from swarm_mj.training import presets  # noqa: E402
from swarm_mj.training.checkpoint import atomic_write_text  # noqa: E402

WIDE = (512, 512, 256)


KEEP = "planner_keep_slots"  # the planner's ring chosen once an episode, its paths afresh at every decision


def teachers(env) -> dict:
    """Label name -> controller on the env's state; the first one flies."""
    base, planner = PlannerGains(), dict(rotations=PLAN_ROTATIONS)
    return {"planner": Planner(env.unwrapped, base, **planner),
            "planner_no_neighbour_push": Planner(env.unwrapped, dataclasses.replace(base, k_rep=0.0, k_close=0.0), **planner),
            "planner_1m_clearance": Planner(env.unwrapped, dataclasses.replace(base, clearance=1.0), **planner),
            "apf_ring": make_teacher(env, "apf", None),
            KEEP: Planner(env.unwrapped, base, keep_slots=True, **planner),
            "berth_2_nearest": Berth(env.unwrapped, BerthGains(d_rep=1.8, gap_slack=0.1), replan_every=4, rotations=12,
                                     nearest=2)}


def privileged(planner: Planner, rows: np.ndarray) -> dict[str, np.ndarray]:
    """What the observation leaves out, per drone in `rows`, on the observation's 5 m scale (clipped alike), from the
    plan just made: every obstacle's offset (nearest first), the drone's slot's offset and its path's next corner's."""
    pos = planner.read_state()[0][rows]
    centres = np.asarray(planner.env.obstacle_xy, float).reshape(-1, 2)
    offsets = centres[None] - pos[:, None]
    order = np.argsort(np.linalg.norm(offsets, axis=-1), axis=1)
    every = np.take_along_axis(offsets, order[..., None], axis=1).reshape(len(rows), -1)
    corner = np.array([planner.paths[i][1] for i in rows]) - pos
    parts = {"every_obstacle": every, "slot": planner.slots[rows] - pos, "path_corner": corner}
    return {name: np.clip(offset / LOCAL_SCALE, -OBS_LIMIT, OBS_LIMIT) for name, offset in parts.items()}


# (label, what is appended to the student's observation to fit it): which missing part explains the label. The
# keep-slots planner's parts are its own ("keep_" ...): a slot it would be given once, as a mission order.
AUGMENTED = (("planner", ("every_obstacle",)), ("planner", ("slot",)), ("planner", ("slot", "every_obstacle")),
             ("planner", ("path_corner",)), (KEEP, ("keep_slot",)), (KEEP, ("keep_slot", "every_obstacle")),
             (KEEP, ("keep_path_corner",)))


def collect(episodes: int, seed: int) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray, list[float],
                                                dict[str, np.ndarray]]:
    """(observations (D, obs), labels name -> (D, 2), episode index (D,), per-episode success, `privileged`
    features name -> (D, k)) over the decisions of `episodes` episodes flown by the planner."""
    from swarm_mj.train import make_env

    cfg = presets.preset("pixels")
    env_cfg = cfg.env.replace(observation="state", scenario="static", approach_range=(16.0, 21.0))
    env = make_env(cfg.env_id, cfg.replace(env=env_cfg, dagger=dataclasses.replace(cfg.dagger, teacher_steps=0)).env_kwargs())
    labellers = teachers(env)
    obs_rows, label_rows, episode_rows, success, extra_rows = [], {k: [] for k in labellers}, [], [], []
    try:
        for e in range(episodes):
            obs, info = env.reset(seed=seed + e)
            flying, age, over = info["present"], 0, False
            while not over:
                if age % cfg.action_repeat == 0:
                    rows = np.flatnonzero(flying)
                    for name, teacher in labellers.items():
                        if name != KEEP or age == 0:
                            teacher.reset()  # every label planned afresh from the present state
                        else:
                            teacher.paths = teacher.held = None  # the episode's first ring, paths from here
                    labels = {name: np.clip(teacher.act(), -1.0, 1.0) for name, teacher in labellers.items()}
                    for name, label in labels.items():
                        label_rows[name].append(label[rows])
                    action = labels["planner"]
                    kept = {f"keep_{k}": v for k, v in privileged(labellers[KEEP], rows).items() if k != "every_obstacle"}
                    extra_rows.append({**privileged(labellers["planner"], rows), **kept})
                    obs_rows.append(np.asarray(obs["state"])[rows])
                    episode_rows.append(np.full(len(rows), e))
                obs, _, terminated, truncated, info = env.step(action)
                flying = ~info["crashed"] & info["present"]
                age, over = age + 1, terminated or truncated
            success.append(float(info["rounded_up"]))
    finally:
        env.close()
    extras = {k: np.concatenate([row[k] for row in extra_rows]).astype(np.float32) for k in extra_rows[0]}
    return (np.concatenate(obs_rows).astype(np.float32), {k: np.concatenate(v).astype(np.float32) for k, v in label_rows.items()},
            np.concatenate(episode_rows), success, extras)


def held_out_loss(obs: np.ndarray, label: np.ndarray, train: np.ndarray, hidden: tuple[int, ...], updates: int,
                  seed: int) -> dict:
    """Fit tanh(MLP(obs)) to the label by MSE on the `train` rows; the loss on them and on the others."""
    torch.manual_seed(seed)
    net = torch.nn.Sequential(mlp(obs.shape[1], hidden), torch.nn.Linear(hidden[-1], label.shape[1]))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    x, y = torch.from_numpy(obs), torch.from_numpy(label)
    rows, rng = np.flatnonzero(train), np.random.default_rng(seed)
    for _ in range(updates):
        batch = torch.from_numpy(rng.choice(rows, 256))
        loss = torch.nn.functional.mse_loss(torch.tanh(net(x[batch])), y[batch])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    with torch.no_grad():
        err = (torch.tanh(net(x)) - y).pow(2).mean(dim=1).numpy()
    return {"train": float(err[train].mean()), "held_out": float(err[~train].mean())}


def fit_report(obs: np.ndarray, label: np.ndarray, train: np.ndarray, updates: int) -> dict:
    """Both MLPs' losses, the held-out label's variance (the loss of predicting its mean), and each held-out loss
    over that variance: the share of the label the observation leaves unexplained (1: none explained)."""
    variance = float(label[~train].var(axis=0).mean())
    out = {"label_variance": variance}
    for name, hidden in (("actor", ACTOR_HIDDEN), ("wide", WIDE)):
        loss = held_out_loss(obs, label, train, hidden, updates, 0)
        out[name] = {**loss, "unexplained": loss["held_out"] / variance}
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--seed", type=int, default=906100)
    p.add_argument("--updates", type=int, default=8000)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    start = time.time()
    obs, labels, episode, success, extras = collect(args.episodes, args.seed)
    train = episode < int(0.75 * args.episodes)  # the last quarter of the episodes is held out of every fit
    fits = {name: fit_report(obs, y, train, args.updates) for name, y in labels.items()}
    augmented = {f"{label}+{'+'.join(names)}": fit_report(np.hstack([obs, *(extras[k] for k in names)]), labels[label],
                                                          train, args.updates) for label, names in AUGMENTED}
    result = {"bench": "bench/planner_labels.py", "machine": machine(), "seed": args.seed, "episodes": args.episodes,
              "planner_success": float(np.mean(success)), "decisions": int(len(obs)), "updates": args.updates,
              "actor_hidden": list(ACTOR_HIDDEN), "wide_hidden": list(WIDE), "fits": fits,
              "fits_given": augmented,
              "wall_seconds": round(time.time() - start, 1)}
    print(json.dumps(result, indent=1))
    if args.out:
        atomic_write_text(Path(args.out), json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
