"""Mirror augmentation of sampled batches: the task's eight symmetries of the square (not in the paper).

Every entry pair of `state` is a planar vector (velocities, offsets, the own position about the region
centre) and so is the action (an acceleration). Reflecting the whole world in x, in y, or in the
diagonal maps one transition of the task onto another that is just as real: the region is a square
about its centre, the reward depends only on distances, the speed and the heading angle, and both
dynamics answer a mirrored command with the mirrored motion (tests/test_symmetry.py flies a world and
its mirror image side by side and finds the same observations, mirrored, and the same rewards).
So each sampled transition is replaced by one of its 8 images, chosen at random per row; the
nearest-first order of obstacles and neighbours is unchanged because distances are.

A missing obstacle or neighbour reads as the far corner (OBS_LIMIT, OBS_LIMIT) (observations.py): it is
left there, not mirrored, so that padding keeps one reading. Relative velocities of padding are 0.

Pixel mode: `proprio` is planar pairs too. Each drone's camera looks along its heading with the
vertical up, so the world's mirror image seen through it is the original image flipped left-right
for the 4 reflections (determinant -1) and the same image for the 4 rotations. Depth is exactly that
(the test renders both worlds); gray only nearly, because the sun's direction and the floor's
checker phase are not symmetric about the region centre (a mean error of up to 11 of 255 levels,
like a mild lighting augmentation).
"""

from __future__ import annotations

import torch

from swarm_mj.rl.buffer import Batch
from swarm_mj.task.observations import OBS_LIMIT

IMAGE_KEYS = ("gray", "depth")  # (B, H, W) uint8: flipped along W for reflections
PAIR_KEYS = ("state", "proprio")  # planar pairs: mirrored entry pair by entry pair


def random_symmetries(n: int, device: torch.device, generator: torch.Generator | None = None) -> torch.Tensor:
    """(n, 3) rows of (sign_x, sign_y, swap) with signs in {-1, 1} and swap in {0, 1}: the 8 elements."""
    bits = torch.randint(0, 2, (n, 3), device=device, generator=generator)
    return torch.cat([1 - 2 * bits[:, :2], bits[:, 2:]], dim=1).float()


def mirror_pairs(x: torch.Tensor, symmetry: torch.Tensor, keep_far: bool) -> torch.Tensor:
    """Apply each row's symmetry to every (x, y) pair of that row of x (B, 2k): swap the two, then sign."""
    pairs = x.view(x.shape[0], -1, 2)
    swap = symmetry[:, None, 2:3].bool()
    swapped = torch.where(swap, pairs.flip(-1), pairs)
    out = swapped * symmetry[:, None, :2]
    if keep_far:
        far = (pairs == OBS_LIMIT).all(dim=-1, keepdim=True)
        out = torch.where(far, pairs, out)
    return out.reshape_as(x)


def is_reflection(symmetry: torch.Tensor) -> torch.Tensor:
    """(n,) bool: the element reverses orientation (determinant -1 of diag(sx, sy) @ swap)."""
    det = symmetry[:, 0] * symmetry[:, 1] * (1 - 2 * symmetry[:, 2])
    return det < 0


def mirror_obs(obs: dict[str, torch.Tensor], symmetry: torch.Tensor) -> dict[str, torch.Tensor]:
    out = {}
    for key, x in obs.items():
        if key in PAIR_KEYS:
            out[key] = mirror_pairs(x, symmetry, keep_far=True)
        elif key in IMAGE_KEYS:
            flip = is_reflection(symmetry).view(-1, *([1] * (x.dim() - 1)))
            out[key] = torch.where(flip, x.flip(-1), x)
        else:
            raise ValueError(f"mirror augmentation does not know observation {key!r}; known: {PAIR_KEYS + IMAGE_KEYS}")
    return out


def mirror_batch(batch: Batch, generator: torch.Generator | None = None) -> Batch:
    """The batch with one random symmetry applied to each row's observation, next observation and action."""
    state = batch.obs["state"]
    if state.shape[-1] % 2:
        raise ValueError(f"mirror augmentation needs a state of planar pairs; got {state.shape[-1]} entries")
    g = random_symmetries(state.shape[0], state.device, generator)
    return batch._replace(obs=mirror_obs(batch.obs, g), next_obs=mirror_obs(batch.next_obs, g),
                          action=mirror_pairs(batch.action, g, keep_far=False))
