"""Export a trained SAC or DDPG actor to ONNX for onboard use: python -m swarm_mj.export POLICY OUT.onnx

POLICY is a checkpoint (.pt) or a run directory (its policy.pt, else checkpoints/latest.pt). The graph
takes what a drone has, one row per drone on a dynamic `drones` axis: state mode `state` (float32); pixel
mode `gray` and `depth` (uint8, as the env renders them) and `proprio` (float32). It returns `action`
(drones, 2) in [-1, 1], the action of evaluation, act(obs, eval_mode=True): tanh of the actor's mean
(SAC's squashed Gaussian at its mean, DDPG's deterministic actor). Image scaling and stacking are inside
the graph, so the file needs nothing of this project. With `--geofence M` the graph also holds the braking
geofence of `evaluate.py --geofence M` (swarm_mj.geofence), reading the drone's own entries of its input.

Exporter: torch.onnx.export(dynamo=True), torch's default since 2.9; it needs onnxscript (a dependency).
The legacy TorchScript exporter (dynamo=False) still gives a matching graph in torch 2.14, but it warns
that it is deprecated and will be removed, and its tracer warns about the encoder's image-size check.
Opset 20: this exporter's own default (its operator library targets it), and onnxruntime >= 1.17 reads
it, so older onboard runtimes do too.

The file is checked before it is put in place: onnxruntime runs it on a real observation of the
checkpoint's env against the torch agent (with a fence: also on that observation with every drone moved to
the region's edge, flying out, where the fence brakes). Exit codes: 0 written; 2 not exportable (one line on stderr);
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

from swarm_mj.config import EnvConfig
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
    """The actor as one function of raw per-drone arrays (in actor.obs_keys order) -> tanh(mean), fenced
    when `fence` is given."""

    def __init__(self, actor: nn.Module, fence: Fence | None = None) -> None:
        super().__init__()
        self.actor, self.keys, self.fence = actor, actor.obs_keys, fence

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        # The actor scales the uint8 images and stacks them itself (PixelEncoder), so they go in as-is.
        named = dict(zip(self.keys, inputs))
        action = torch.tanh(self.actor(named)[0])
        if self.fence is None:
            return action
        return fenced(self.fence, action, named[own_key(self.keys)], xp=torch)


def reference_action(agent: OffPolicyAgent, obs: dict[str, np.ndarray], fence: Fence | None) -> np.ndarray:
    """What evaluation flies: the agent's action, fenced as `evaluate.py --geofence` fences it."""
    action = agent.act(obs, eval_mode=True)
    return action if fence is None else fenced(fence, action, obs[own_key(obs)])


def at_the_edge(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """`obs` with every drone on the region's +x edge flying out at v_max: where a fence must brake."""
    key = own_key(obs)
    own = obs[key].copy()
    own[:, 0], own[:, 2] = 1.0, 0.99  # velocity / v_max, position / half
    return {**obs, key: own}


def write_onnx(agent: OffPolicyAgent, obs: dict[str, np.ndarray], path: Path, fence: Fence | None = None) -> None:
    model = OnnxActor(agent.actor, fence).eval()
    # Traced on 2N rows: torch.export would fix a drone axis of size 1 as a constant.
    example = tuple(torch.as_tensor(np.concatenate([obs[k], obs[k]])) for k in model.keys)
    drones = torch.export.Dim("drones")
    # Without torchvision the exporter logs that it skips torchvision's ops; this graph has none of them.
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        # Every input shares the one `drones` axis; the exporter notes that it names it only once.
        warnings.filterwarnings("ignore", message=r"# The axis name", category=UserWarning)
        program = torch.onnx.export(model, example, input_names=list(model.keys), output_names=["action"],
                                    dynamic_shapes=(tuple({0: drones} for _ in model.keys),), opset_version=OPSET,
                                    dynamo=True, verbose=False)
    program.save(str(path))
    path.chmod(0o644)  # mkstemp made it 0600; a model file is meant to be copied to the drones


def onnx_session(path: str | Path):
    import onnxruntime as ort

    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def max_abs_diff(path: str | Path, agent: OffPolicyAgent, obs: dict[str, np.ndarray],
                 fence: Fence | None = None) -> float:
    """max |onnx - torch| over the actions of every drone in `obs`."""
    session = onnx_session(path)
    (onnx_action,) = session.run(["action"], {i.name: obs[i.name] for i in session.get_inputs()})
    return float(np.abs(onnx_action - reference_action(agent, obs, fence)).max())


def describe(path: str | Path) -> str:
    """e.g. 'gray uint8[drones, 40, 120], depth uint8[drones, 40, 120], proprio float[drones, 8]'."""
    def shape(dims) -> str:
        return ", ".join(str(d) for d in dims)

    return ", ".join(f"{i.name} {i.type[7:-1]}[{shape(i.shape)}]" for i in onnx_session(path).get_inputs())


def export(policy: str | Path, out: str | Path, seed: int = 0, geofence: float | None = None) -> str:
    """Write the ONNX actor of `policy` to `out` (atomically, once it agrees with torch); returns the report line.
    `geofence`: the margin (m) of a braking geofence built into the graph, None for none."""
    ckpt, agent = load_agent(policy)
    fence = None if geofence is None else Fence.for_env(EnvConfig(**ckpt["env_kwargs"]), geofence)
    obs = real_observation(ckpt, seed)
    checks = [obs] if fence is None else [obs, at_the_edge(obs)]
    diff = float("nan")

    def write_and_check(tmp: Path) -> None:
        nonlocal diff
        write_onnx(agent, obs, tmp, fence)
        diff = max(max_abs_diff(tmp, agent, o, fence) for o in checks)
        if not diff <= TOLERANCE:  # also refuses NaN
            raise MismatchError(f"{out}: max |onnx - torch| = {diff:.2e} exceeds {TOLERANCE:.0e}; nothing written")

    checkpoint.atomic_write(out, write_and_check)
    n = len(next(iter(obs.values())))
    fenced_by = "" if fence is None else f", geofence {fence.margin:g} m (checked at the edge too)"
    return (f"wrote {out}: inputs {describe(out)}; max |onnx - torch| = {diff:.1e} on a real observation "
            f"({n} drones){fenced_by}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarm_mj.export", description=__doc__.splitlines()[0])
    parser.add_argument("policy", help="checkpoint .pt or run directory")
    parser.add_argument("out", help="ONNX file to write")
    parser.add_argument("--seed", type=int, default=0, help="env reset seed of the check observation")
    parser.add_argument("--geofence", type=float, default=None, metavar="M",
                        help="build in a braking geofence that stops each drone M metres inside the region")
    args = parser.parse_args(argv)
    try:
        if args.geofence is not None:
            check_margin(args.geofence)
    except ValueError as err:
        print(f"swarm_mj.export: {err}", file=sys.stderr)
        return 2
    try:
        print(export(args.policy, args.out, args.seed, args.geofence))
    except CheckpointError as err:
        print(f"swarm_mj.export: {err}; {EXPORTABLE}", file=sys.stderr)
        return 2
    except MismatchError as err:
        print(f"swarm_mj.export: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
