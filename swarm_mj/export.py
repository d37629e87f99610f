"""Export a trained SAC or DDPG actor to ONNX for onboard use: python -m swarm_mj.export POLICY OUT.onnx

POLICY is a checkpoint (.pt) or a run directory (its policy.pt, else checkpoints/latest.pt). The graph
takes what a drone has, one row per drone on a dynamic `drones` axis: state mode `state` (float32); pixel
mode `gray` and `depth` (uint8, as the env renders them) and `proprio` (float32). It returns `action`
(drones, 2) in [-1, 1], the action of evaluation, act(obs, eval_mode=True): tanh of the actor's mean
(SAC's squashed Gaussian at its mean, DDPG's deterministic actor). Image scaling and stacking are inside
the graph, so the file needs nothing of this project. With `--geofence M` the graph also holds the braking
geofence of `evaluate.py --geofence M` (swarm_mj.geofence), reading the drone's own entries of its input. With
`--depth-shield M` (camera policies) it holds the depth cameras' braking shield of `evaluate.py --depth-shield M`
(swarm_mj.depth_shield) and takes one more input, `heading` float32 (drones,): each drone's yaw in radians, which
its flight controller knows (evaluation tracks it from the drone's own velocity instead); `--obstacle-berth B`
widens that shield's margin before the obstacles, as `evaluate.py --obstacle-berth B` does.

Exporter: torch.onnx.export(dynamo=True), torch's default since 2.9; it needs onnxscript (a dependency).
The legacy TorchScript exporter (dynamo=False) still gives a matching graph in torch 2.14, but it warns
that it is deprecated and will be removed, and its tracer warns about the encoder's image-size check.
Opset 20: this exporter's own default (its operator library targets it), and onnxruntime >= 1.17 reads
it, so older onboard runtimes do too.

The file is checked before it is put in place: onnxruntime runs it on a real observation of the
checkpoint's env against the torch agent (with a fence: also on that observation with every drone moved to
the region's edge, flying out, where the fence brakes; with a shield: also with a surface 0.5 m ahead of every
drone flying at it, where the shield brakes). Exit codes: 0 written; 2 not exportable (one line on stderr);
1 the graph disagrees with torch. Nothing is left at OUT unless it was written and agreed.
"""

from __future__ import annotations

import argparse
import logging
import sys
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from swarm_mj import depth_shield
from swarm_mj.config import EnvConfig
from swarm_mj.depth_shield import CAMERA_AHEAD, DepthShield, shielded
from swarm_mj.geofence import Fence, check_margin, fenced, own_key
from swarm_mj.training import checkpoint
from swarm_mj.training.checkpoint import CheckpointError
from swarm_mj.rl.offpolicy import OffPolicyAgent

OPSET = 20
TOLERANCE = 1e-4  # max |onnx - torch| accepted; float32 reorderings give ~1e-6
EXPORTABLE = "exportable: a SAC or DDPG checkpoint (.pt), or a run directory, with one actor shared by all drones"


class MismatchError(RuntimeError):
    """The exported graph's actions differ from the torch agent's."""


def load_agent(policy: str | Path) -> tuple[dict, OffPolicyAgent]:
    """The checkpoint and its rebuilt off-policy agent; anything else is a one-line CheckpointError."""
    path = checkpoint.resolve_checkpoint(policy)
    ckpt = checkpoint.load_checkpoint(path)
    if ckpt["algo"] not in ("sac", "ddpg"):
        raise CheckpointError(f"checkpoint {path} holds a {ckpt['algo']!r} policy, which this exporter does not read")
    if "drones" in ckpt["agent"]:
        raise CheckpointError(f"checkpoint {path} holds one learner per drone (--pool independent), not a shared actor")
    try:  # the acting part, as evaluation rebuilds it (actor in eval mode: no image augmentation)
        agent = checkpoint.build_policy(ckpt, torch.device("cpu"))
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"checkpoint {path} does not rebuild its agent: {str(err).splitlines()[0]}") from err
    return ckpt, agent


def real_observation(ckpt: dict, seed: int = 0) -> dict[str, np.ndarray]:
    """A reset observation of the env the checkpoint was trained in: the arrays a drone really gets."""
    import gymnasium as gym

    import swarm_mj  # noqa: F401  (registers swarm_mj/RoundUp-v0)

    env = gym.make("swarm_mj/RoundUp-v0", **ckpt["env_kwargs"])
    try:
        obs, _ = env.reset(seed=seed)
    finally:
        env.close()
    return obs


class OnnxActor(nn.Module):
    """The actor as one function of raw per-drone arrays (actor.obs_keys, then `heading` with a shield) ->
    tanh(mean), shielded and fenced when `shield` and `fence` are given."""

    def __init__(self, actor: nn.Module, fence: Fence | None = None, shield: DepthShield | None = None) -> None:
        super().__init__()
        self.actor, self.keys, self.fence, self.shield = actor, actor.obs_keys, fence, shield
        self.inputs = list(self.keys) + (["heading"] if shield is not None else [])

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        # The actor scales the uint8 images and stacks them itself (PixelEncoder), so they go in as-is.
        named = dict(zip(self.inputs, inputs))
        action = torch.tanh(self.actor({k: named[k] for k in self.keys})[0])
        if self.shield is not None:
            velocity = named["proprio"][:, 0:2] * self.shield.v_max
            action = shielded(self.shield, action, velocity, named["heading"], named["depth"], xp=torch)
        if self.fence is None:
            return action
        return fenced(self.fence, action, named[own_key(self.keys)], xp=torch)


def reference_action(agent: OffPolicyAgent, obs: dict[str, np.ndarray], fence: Fence | None,
                     shield: DepthShield | None = None) -> np.ndarray:
    """What evaluation flies: the agent's action, shielded and fenced as `evaluate.py --depth-shield --geofence`
    do it (the shield at the given `heading`)."""
    action = agent.act(obs, eval_mode=True)
    if shield is not None:
        velocity = obs["proprio"][:, 0:2].astype(np.float64) * shield.v_max
        action = shielded(shield, action, velocity, obs["heading"].astype(np.float64), obs["depth"])
    return action if fence is None else fenced(fence, action, obs[own_key(obs)])


def with_heading(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A reset observation and each drone's heading then: every drone faces the target (proprio entries 4-5)."""
    proprio = obs["proprio"]
    return {**obs, "heading": np.arctan2(proprio[:, 5], proprio[:, 4]).astype(np.float32)}


def surface_ahead(obs: dict[str, np.ndarray], shield: DepthShield) -> dict[str, np.ndarray]:
    """`obs` (with `heading`) with every drone flying along its heading at v_max at a surface 0.5 m ahead of its
    centre camera: where a shield must brake."""
    proprio, depth = obs["proprio"].copy(), obs["depth"].copy()
    proprio[:, 0], proprio[:, 1] = np.cos(obs["heading"]), np.sin(obs["heading"])  # velocity / v_max
    depth[:, shield.rows, int(np.abs(shield.bearing).argmin())] = round(0.5 / shield.depth_max * 255)
    return {**obs, "proprio": proprio, "depth": depth}


def pillar_ahead(obs: dict[str, np.ndarray], shield: DepthShield) -> dict[str, np.ndarray]:
    """`obs` (with `heading`) with every drone flying along its heading at v_max at a pillar that its centre camera
    shows from the top row down to the horizon band, between the two margins' stopping points: where only a
    shield with a wider obstacle berth brakes."""
    proprio, depth = obs["proprio"].copy(), obs["depth"].copy()
    proprio[:, 0], proprio[:, 1] = np.cos(obs["heading"]), np.sin(obs["heading"])
    stop = shield.v_max ** 2 / (2 * shield.a_max) + shield.v_max * shield.latency + shield.hull - CAMERA_AHEAD
    ahead = stop + (shield.margin + shield.obstacle_margin) / 2
    depth[:, : shield.rows.stop, int(np.abs(shield.bearing).argmin())] = round(ahead / shield.depth_max * 255)
    return {**obs, "proprio": proprio, "depth": depth}


def at_the_edge(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """`obs` with every drone on the region's +x edge flying out at v_max: where a fence must brake."""
    key = own_key(obs)
    own = obs[key].copy()
    own[:, 0], own[:, 2] = 1.0, 0.99  # velocity / v_max, position / half
    return {**obs, key: own}


def write_onnx(agent: OffPolicyAgent, obs: dict[str, np.ndarray], path: Path, fence: Fence | None = None,
               shield: DepthShield | None = None) -> None:
    model = OnnxActor(agent.actor, fence, shield).eval()
    # Traced on 2N rows: torch.export would fix a drone axis of size 1 as a constant.
    example = tuple(torch.as_tensor(np.concatenate([obs[k], obs[k]])) for k in model.inputs)
    drones = torch.export.Dim("drones")
    # Without torchvision the exporter logs that it skips torchvision's ops; this graph has none of them.
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        # Every input shares the one `drones` axis; the exporter notes that it names it only once.
        warnings.filterwarnings("ignore", message=r"# The axis name", category=UserWarning)
        program = torch.onnx.export(model, example, input_names=model.inputs, output_names=["action"],
                                    dynamic_shapes=(tuple({0: drones} for _ in model.inputs),), opset_version=OPSET,
                                    dynamo=True, verbose=False)
    program.save(str(path))
    path.chmod(0o644)  # mkstemp made it 0600; a model file is meant to be copied to the drones


def onnx_session(path: str | Path):
    import onnxruntime as ort

    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def max_abs_diff(path: str | Path, agent: OffPolicyAgent, obs: dict[str, np.ndarray],
                 fence: Fence | None = None, shield: DepthShield | None = None) -> float:
    """max |onnx - torch| over the actions of every drone in `obs`."""
    session = onnx_session(path)
    (onnx_action,) = session.run(["action"], {i.name: obs[i.name] for i in session.get_inputs()})
    return float(np.abs(onnx_action - reference_action(agent, obs, fence, shield)).max())


def describe(path: str | Path) -> str:
    """e.g. 'gray uint8[drones, 40, 120], depth uint8[drones, 40, 120], proprio float[drones, 8]'."""
    def shape(dims) -> str:
        return ", ".join(str(d) for d in dims)

    return ", ".join(f"{i.name} {i.type[7:-1]}[{shape(i.shape)}]" for i in onnx_session(path).get_inputs())


def export(policy: str | Path, out: str | Path, seed: int = 0, geofence: float | None = None,
           depth_shield_margin: float | None = None, obstacle_berth: float | None = None) -> str:
    """Write the ONNX actor of `policy` to `out` (atomically, once it agrees with torch); returns the report line.
    `geofence` / `depth_shield_margin`: the margin (m) of a braking geofence / depth shield built into the graph,
    None for none; `obstacle_berth`: the shield's margin before an obstacle, None for the shield's own."""
    ckpt, agent = load_agent(policy)
    cfg = EnvConfig(**ckpt["env_kwargs"])
    fence = None if geofence is None else Fence.for_env(cfg, geofence)
    shield = None
    if depth_shield_margin is not None:
        reason = depth_shield.why_not(cfg)
        if reason:
            raise CheckpointError(f"--depth-shield cannot fly {policy}: {reason}")
        shield = DepthShield.for_env(cfg, depth_shield_margin, obstacle_margin=obstacle_berth)
    obs = real_observation(ckpt, seed)
    checks = [obs]
    if shield is not None:
        obs = with_heading(obs)
        checks = [obs, surface_ahead(obs, shield)]
        if shield.wider_berth:
            checks.append(pillar_ahead(obs, shield))
    if fence is not None:
        checks.append(at_the_edge(obs))
    diff = float("nan")

    def write_and_check(tmp: Path) -> None:
        nonlocal diff
        write_onnx(agent, obs, tmp, fence, shield)
        diff = max(max_abs_diff(tmp, agent, o, fence, shield) for o in checks)
        if not diff <= TOLERANCE:  # also refuses NaN
            raise MismatchError(f"{out}: max |onnx - torch| = {diff:.2e} exceeds {TOLERANCE:.0e}; nothing written")

    checkpoint.atomic_write(out, write_and_check)
    n = len(next(iter(obs.values())))
    guards = "" if shield is None else f", depth shield {shield.margin:g} m (checked at a surface ahead too)"
    if shield is not None and shield.wider_berth:
        guards += f", obstacle berth {shield.obstacle_margin:g} m (checked at a pillar ahead too)"
    guards += "" if fence is None else f", geofence {fence.margin:g} m (checked at the edge too)"
    return (f"wrote {out}: inputs {describe(out)}; max |onnx - torch| = {diff:.1e} on a real observation "
            f"({n} drones){guards}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarm_mj.export", description=__doc__.splitlines()[0])
    parser.add_argument("policy", help="checkpoint .pt or run directory")
    parser.add_argument("out", help="ONNX file to write")
    parser.add_argument("--seed", type=int, default=0, help="env reset seed of the check observation")
    parser.add_argument("--geofence", type=float, default=None, metavar="M",
                        help="build in a braking geofence that stops each drone M metres inside the region")
    parser.add_argument("--depth-shield", type=float, default=None, metavar="M",
                        help="build in the depth cameras' braking shield that stops each drone M metres short of "
                             "what they show ahead (camera policies; adds the input `heading`)")
    parser.add_argument("--obstacle-berth", type=float, default=None, metavar="M",
                        help="with --depth-shield: the shield stops each drone M metres short of an obstacle instead")
    args = parser.parse_args(argv)
    try:
        if args.geofence is not None:
            check_margin(args.geofence)
        if args.depth_shield is not None:
            check_margin(args.depth_shield, depth_shield.GUARD)
        if args.obstacle_berth is not None:
            if args.depth_shield is None:
                raise ValueError(f"--obstacle-berth {args.obstacle_berth} needs --depth-shield: it widens its margin")
            check_margin(args.obstacle_berth, depth_shield.OBSTACLE_GUARD)
    except ValueError as err:
        print(f"swarm_mj.export: {err}", file=sys.stderr)
        return 2
    try:
        print(export(args.policy, args.out, args.seed, args.geofence, args.depth_shield, args.obstacle_berth))
    except CheckpointError as err:
        print(f"swarm_mj.export: {err}; {EXPORTABLE}", file=sys.stderr)
        return 2
    except MismatchError as err:
        print(f"swarm_mj.export: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
