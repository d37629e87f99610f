"""Named training presets: `python train.py [PRESET] [--any.flag value ...]`.

Each preset is a whole TrainConfig; any flag on the command line still overrides it. The figures in
each description were measured on the project's 2-core x86_64 CPU (BENCHMARKS.md has the runs).
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Union

from swarm_mj.config import EnvConfig
from swarm_mj.rl.offpolicy import OffPolicyConfig
from swarm_mj.training.train_config import DaggerConfig, TrainConfig

# The state recipe's learner (not the paper's Table 2): lr 1e-3 everywhere, discount 0.99, batch 256,
# updates from 5,000 transitions, mirror augmentation. With it and the env below, state SAC rounds up
# 100% at 150,000 env steps on three seeds, both dynamics (BENCHMARKS.md, "Mirror augmentation").
RECIPE_AGENT = OffPolicyConfig(gamma=0.99, actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3, batch_size=256,
                               learning_starts=5_000, mirror=True)
# Nearer training starts (evaluation stays at 16-21 m) and the neighbours' relative velocities.
RECIPE_ENV = EnvConfig(approach_range=(4.0, 21.0), neighbour_velocities=True)
# The camera actor's encoder at half Nature DQN's widths: its updates and the DAgger fit 1.7-2.0x faster,
# and the preset rounds up as often (94% and 95% of 100 held-out on seeds 0 and 1; BENCHMARKS.md,
# "A narrower camera encoder").
PIXELS_AGENT = dataclasses.replace(RECIPE_AGENT, encoder_channels=(16, 32, 32))
# The state preset's learner: the recipe at batch 128. An update costs 0.64x batch 256's on a 2-core CPU, so
# with one rollout worker the preset trains in under 5 minutes; 4 of 5 seeds round up over 90% held out, where
# batch 256 did on every seed measured (BENCHMARKS.md, "The state preset in 5 minutes"). The camera preset's
# teacher keeps batch 256, as it was measured.
STATE_AGENT = dataclasses.replace(RECIPE_AGENT, batch_size=128)
# A ring of three 120-degree 40 x 40 cameras sees all around; a forward camera cannot see the drone
# closing in from the side on the capture ring. Rendered every 4th step: the frames decisions read.
RING = dict(num_cameras=3, camera_fovy_deg=120.0, camera_size=(40, 40), render_every=4)


# Measured rates on the reference machine (2-core x86_64 CPU, no GPU; BENCHMARKS.md), learning included,
# for the ETA a run prints before it starts: env steps per second of state SAC (quadrotor, one torch
# thread), of a DAgger round (camera flights + the actor's fit), and of pixel SAC on the camera ring; and
# episodes per second of the teacher pick's flights.
# The DAgger rate is the 32 64 64 encoder's 70 times the 1.43x the 16 32 32 one's stage ran faster on
# the Intel Xeon VM (not measured on the reference machine itself).
# The teacher pick flies state episodes of the evaluation (600-step limit): 500 took 206 s beside two other jobs.
REFERENCE_RATES = {"state_sac": 320.0, "dagger": 100.0, "pixel_sac": 35.0, "pick_episodes": 2.4}


def reference_minutes(cfg: TrainConfig) -> str:
    """'about N minutes' for this run on the reference machine, from REFERENCE_RATES."""
    d = cfg.dagger
    sac_steps = max(0, cfg.total_steps - d.env_steps)
    seconds = (d.teacher_steps / REFERENCE_RATES["state_sac"] + (d.env_steps - d.teacher_steps) / REFERENCE_RATES["dagger"]
               + sac_steps / REFERENCE_RATES["pixel_sac" if cfg.obs == "pixels" else "state_sac"])
    if d.teacher_steps and d.pick_from > 1:
        seconds += d.pick_from * d.pick_episodes / REFERENCE_RATES["pick_episodes"]
    return f"about {seconds / 60:.0f} minutes"


def state() -> TrainConfig:
    return TrainConfig(env=RECIPE_ENV, agent=STATE_AGENT, total_steps=150_000, torch_threads=1)


def pixels() -> TrainConfig:
    # The teacher reads only the neighbours the ring could see (visible_neighbours), so its actions
    # depend on nothing the camera-only student cannot know; the cameras draw the drones as their 0.25 m
    # colliders (visible_hulls), without which a level neighbour covers no pixel of a 40 x 40 image.
    env = dataclasses.replace(RECIPE_ENV, observation="pixels", visible_neighbours=True, visible_hulls=True, **RING)
    # The teacher learns on one world (an 8-world teacher flew the near starts worse: BENCHMARKS.md); the
    # rounds fly 8 batched worlds, each world's episodes a single env's. DAgger learns from the best of the
    # teacher's last five checkpoints by 100 flights each: a student flies as its teacher does, and one seed's
    # last checkpoint crashed drones into each other where the four before it did not (BENCHMARKS.md).
    dagger = DaggerConfig(teacher_steps=150_000, rounds=6, updates_per_round=4_000, num_worlds=8, pick_from=5)
    return TrainConfig(env=env, agent=PIXELS_AGENT, dagger=dagger, total_steps=dagger.env_steps)


def paper() -> TrainConfig:
    return TrainConfig()  # the defaults are the paper's: Table 2, one forward camera, 16-21 m starts


PRESETS = {
    "pixels": (pixels, "camera-only CNN actor on the quadrotor: a state teacher (150k env steps, one world), "
                       "then 6 DAgger rounds flown on 8 batched worlds into a ring of three 120-degree cameras "
                       "that see the drones as their colliders, seen by a 16 32 32 CNN; no privileged input when "
                       "acting; DAgger learns from the best of the teacher's last five checkpoints by flights. 89, 88 "
                       "and 93% of 100 held-out static episodes on three seeds, about 25-32 minutes, on a 2-core "
                       "AMD EPYC VM"),
    "state": (state, "state SAC on the quadrotor, the 150,000-step recipe (lr 1e-3, mirror augmentation, "
                     "near starts, neighbour velocities) at batch 128: 83-98% of 100 held-out episodes on five "
                     "seeds, 4 of 5 over 90%; under 5 minutes on a 2-core CPU with --workers 1, 6.5 in-process"),
    "paper": (paper, "the paper's setup: Table 2 SAC, one forward 90-degree camera, 16-21 m starts, 300k env "
                     "steps; it does not round up in this budget (0% at 544k with the forward camera)"),
}
DEFAULT_PRESET = "pixels"


def preset(name: str) -> TrainConfig:
    if name not in PRESETS:
        raise ValueError(f"preset={name!r} is not allowed; choose one of {list(PRESETS)}")
    return PRESETS[name][0]()


def parse_cli(args: list[str], prog: str = "train.py") -> TrainConfig:
    """tyro over the presets as subcommands. Flags before any preset name apply to the default preset,
    so `train.py --resume RUN` and `train.py --total-steps N` work as they read."""
    import tyro

    if not args or (args[0] not in PRESETS and args[0] not in ("-h", "--help")):
        args = [DEFAULT_PRESET, *args]
    choices = tuple(Annotated[TrainConfig, tyro.conf.subcommand(name, default=make(), description=text)]
                    for name, (make, text) in PRESETS.items())
    cfg = tyro.cli(Union[choices], default=preset(DEFAULT_PRESET), args=args, prog=prog)  # noqa: UP007
    return keep_saved_runtime(cfg, args) if cfg.resume else cfg


def keep_saved_runtime(cfg: TrainConfig, args: list[str]) -> TrainConfig:
    """`--resume RUN`: a runtime knob not on the command line keeps the run's own value (a plain
    `--resume` of a 150,000-step state run finishes it, rather than taking the default preset's budget).
    A run directory that cannot be read is left for train() to report."""
    from pathlib import Path

    from swarm_mj.training.checkpoint import CheckpointError
    from swarm_mj.train import RUNTIME_FIELDS, saved_config

    try:
        saved = TrainConfig.from_dict(saved_config(Path(cfg.resume)))
    except (CheckpointError, ValueError, OSError):
        return cfg
    named = {a.split("=")[0].lstrip("-").replace("-", "_") for a in args if a.startswith("--")}
    kept = {k: getattr(saved, k) for k in RUNTIME_FIELDS if k not in named and k not in ("resume", "out")}
    return cfg.replace(**kept)
