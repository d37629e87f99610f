"""Learner throughput: SAC updates per second on the swarm's spaces (5 drones), state mode at batch
500 (paper) and pixel mode (64 x 64 gray+depth CNN actor, privileged critic) at batch 256, on CPU and,
when present, CUDA. Sampling from a filled shared pool is included. `--compile` also measures each case
with the actor and critics under torch.compile, alternating with the eager learner in the same run
(`compiled_ratio`: compiled updates/s over eager). `--encoders 32,64,64 16,32,32` measures pixel
learners of those encoder widths alternately in the same run (`--fit` also the DAgger stage's
imitation fit of the actor alone, swarm_mj.training.distill.fit), each beside the first encoder
(`ratio_to_first`). Prints one JSON line."""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from typing import Literal

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # sleeping, not spinning, OpenMP workers (see train.py)

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import tyro  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from common import machine  # noqa: E402

from swarm_mj.rl.buffer import make_pool  # noqa: E402
from swarm_mj.rl.offpolicy import OffPolicyAgent, OffPolicyConfig, adam  # noqa: E402


@dataclass
class Args:
    drones: int = 5
    image: int = 64  # each camera's height and width
    cameras: int = 1  # cameras per drone, images side by side (a ring of 3: --cameras 3)
    state_batch: int = 500
    pixel_batch: int = 256
    seconds: float = 10.0  # per measurement, after warm-up
    threads: int = 2
    algo: str = "sac"
    modes: tuple[Literal["state", "pixels"], ...] = ("state", "pixels")
    compile: bool = False  # also measure torch.compile'd networks beside the eager ones
    rounds: int = 2  # with --compile or several --encoders: the variants measured alternately, this many times each
    encoders: tuple[str, ...] = ("32,64,64",)  # pixel encoders' channels, each "c1,c2,c3"
    fit: bool = False  # with --encoders: also the DAgger imitation fit (actor only, batch pixel_batch)


def spaces(n: int, pixels: bool, hw: int, cameras: int = 1):
    d = {"state": gym.spaces.Box(-5, 5, (n, 18), np.float32)}
    if pixels:
        image = (n, hw, hw * cameras)
        d |= {"proprio": gym.spaces.Box(-5, 5, (n, 8), np.float32),
              "gray": gym.spaces.Box(0, 255, image, np.uint8), "depth": gym.spaces.Box(0, 255, image, np.uint8)}
    return gym.spaces.Dict(d), gym.spaces.Box(-1, 1, (n, 2), np.float32)


def channels(text: str) -> tuple[int, int, int]:
    try:
        return OffPolicyConfig(encoder_channels=tuple(int(c) for c in text.split(","))).encoder_channels
    except ValueError as err:
        raise SystemExit(f"--encoders {text!r}: {err}") from err


def build(args: Args, pixels: bool, device: str, compiled: bool, encoder: str = "32,64,64"):
    obs_space, act_space = spaces(args.drones, pixels, args.image, args.cameras)
    agent = OffPolicyAgent(obs_space, act_space, OffPolicyConfig(algo=args.algo, encoder_channels=channels(encoder)),
                           device)
    if compiled:
        for net in (agent.actor, agent.critic, agent.critic_target):
            net.compile()
    pool = make_pool(obs_space, act_space, capacity=20_000, device=device, seed=0)
    for t in range(1000):
        pool.add(obs_space.sample(), act_space.sample(), np.zeros(args.drones, np.float32), obs_space.sample(),
                 np.zeros(args.drones, np.float32), np.full(args.drones, t % 100 == 99), np.arange(args.drones))
    batch = args.pixel_batch if pixels else args.state_batch
    start = time.time()
    for _ in range(5):  # warm-up (and, compiled, the compilation)
        agent.update(pool.sample(batch))
    return agent, pool, batch, time.time() - start


def rate(args: Args, agent, pool, batch: int, device: str) -> tuple[float, int]:
    n, start = 0, time.time()
    while time.time() - start < args.seconds:
        agent.update(pool.sample(batch))
        n += 1
    if device == "cuda":
        torch.cuda.synchronize()
    return n / (time.time() - start), n


def decisions(agent):
    """2,000 random decisions (images, proprio, labels) of the agent's shapes, as the DAgger stage keeps them."""
    from swarm_mj.training.decision_set import STUDENT_KEYS, DecisionSet

    shapes = {k: agent.obs_shapes[k] for k in STUDENT_KEYS}
    data, rng = DecisionSet(2000, shapes, agent.act_dim), np.random.default_rng(0)
    obs = {k: rng.integers(0, 256, (2000, *s), np.uint8) if k != "proprio" else rng.standard_normal((2000, *s))
           for k, s in shapes.items()}
    data.add(obs, np.arange(2000), *rng.standard_normal((2, 2000, agent.act_dim)))
    return data


def fit_rate(args: Args, agent, optimiser, data, device: str) -> float:
    """Imitation updates/s of the actor alone, as the DAgger stage fits it (swarm_mj.training.distill.fit)."""
    from swarm_mj.training.distill import fit

    rng = np.random.default_rng(0)
    fit(agent, optimiser, data, 3, args.pixel_batch, rng)  # warm-up
    n, start = 0, time.time()
    while time.time() - start < args.seconds:
        fit(agent, optimiser, data, 5, args.pixel_batch, rng)
        n += 5
    if device == "cuda":
        torch.cuda.synchronize()
    return n / (time.time() - start)


def measure_encoders(args: Args, device: str) -> dict:
    """Pixel learners of each encoder width, measured in turn `rounds` times (the machine's drift falls
    on all of them alike)."""
    built = {enc: build(args, True, device, compiled=False, encoder=enc) for enc in args.encoders}
    if args.fit:  # the widths share the observation shapes, so one decision set serves them all
        data = decisions(next(iter(built.values()))[0])
        optimisers = {enc: adam(agent.actor.parameters(), 3e-4) for enc, (agent, *_) in built.items()}
    rates = {enc: {"updates_per_second": [], **({"fit_updates_per_second": []} if args.fit else {})}
             for enc in args.encoders}
    for _ in range(args.rounds):
        for enc, (agent, pool, batch, _) in built.items():
            rates[enc]["updates_per_second"].append(round(rate(args, agent, pool, batch, device)[0], 1))
            if args.fit:
                rates[enc]["fit_updates_per_second"].append(round(fit_rate(args, agent, optimisers[enc], data, device), 1))
    first = rates[args.encoders[0]]
    for r in rates.values():
        r["ratio_to_first"] = {k: round(sum(v) / sum(first[k]), 2) for k, v in r.items() if k != "ratio_to_first"}
    return {"mode": "pixels", "device": device, "batch": args.pixel_batch, "image": [args.image, args.image * args.cameras],
            "encoders": rates}


def measure(args: Args, pixels: bool, device: str) -> dict:
    if pixels and (len(args.encoders) > 1 or args.fit):
        return measure_encoders(args, device)
    eager = build(args, pixels, device, compiled=False, encoder=args.encoders[0])
    head = {"mode": "pixels" if pixels else "state", "device": device, "batch": eager[2],
            **({"image": [args.image, args.image * args.cameras]} if pixels else {})}
    if not args.compile:
        ups, n = rate(args, *eager[:3], device)
        return head | {"updates_per_second": round(ups, 1), "updates": n}
    compiled = build(args, pixels, device, compiled=True, encoder=args.encoders[0])
    rates = {"eager": [], "compiled": []}
    for _ in range(args.rounds):
        for name, (agent, pool, batch, _) in (("eager", eager), ("compiled", compiled)):
            rates[name].append(round(rate(args, agent, pool, batch, device)[0], 1))
    ratio = sum(rates["compiled"]) / sum(rates["eager"])
    return head | {"updates_per_second": rates["eager"], "compiled_updates_per_second": rates["compiled"],
                   "compiled_ratio": round(ratio, 2), "compile_seconds": round(compiled[3], 1)}


def main(args: Args) -> dict:
    torch.set_num_threads(args.threads)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    results = [measure(args, mode == "pixels", d) for d in devices for mode in args.modes]
    return {"bench": "sac_throughput", "algo": args.algo, "results": results,
            "machine": machine() | {"threads": args.threads, "load_avg_1m": round(os.getloadavg()[0], 2)}}


if __name__ == "__main__":
    print(json.dumps(main(tyro.cli(Args))))
