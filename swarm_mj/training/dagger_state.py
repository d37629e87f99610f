"""What a DAgger stage keeps between its rounds, so that a stopped stage goes on at its next round.

In <out>/dagger/:
- round_<r>.npz: the decisions round r labelled (camera frames, proprio, the teacher's mean and log-std);
- progress.pt: after each round, how many rounds are done, the student's actor, the imitation
  optimiser, every random generator, the round table and the env steps and seconds so far.

Each file is written atomically, a round's decisions before the progress that names it, so progress.pt
never counts a round whose decisions are missing. A resumed stage loads the rounds it names and flies
the next: every round starts new episodes from the saved generator, so the rounds it flies are the
ones the uninterrupted stage would have flown. The folder is removed when the stage finishes (the
decisions of the `pixels` preset's eight rounds come to about 2 GB).
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch

from swarm_mj.training.checkpoint import CheckpointError, atomic_write

PROGRESS = "progress.pt"


def folder(out: Path) -> Path:
    return Path(out) / "dagger"


def round_file(out: Path, r: int) -> Path:
    return folder(out) / f"round_{r:03d}.npz"


def save_round(out: Path, r: int, arrays: dict[str, np.ndarray]) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:  # a file object: np.savez would add ".npz" to a name
            np.savez(f, **arrays)

    atomic_write(round_file(out, r), write)


def load_rounds(out: Path, rounds: int) -> Iterator[dict[str, np.ndarray]]:
    for r in range(rounds):
        path = round_file(out, r)
        if not path.is_file():
            raise CheckpointError(f"{path} is missing: {folder(out) / PROGRESS} counts {rounds} rounds done")
        with np.load(path) as saved:
            yield {k: saved[k] for k in saved.files}


def save_progress(out: Path, progress: dict) -> None:
    atomic_write(folder(out) / PROGRESS, lambda tmp: torch.save(progress, tmp))


def load_progress(out: Path, settings: dict) -> dict | None:
    """The saved progress of a stage run with these `settings`, or None when there is none; a stage
    saved with other settings is refused by name (its rounds would not be this stage's)."""
    path = folder(out) / PROGRESS
    if not path.is_file():
        return None
    progress = torch.load(path, map_location="cpu", weights_only=True)
    changed = {k: (progress["settings"].get(k), v) for k, v in settings.items() if progress["settings"].get(k) != v}
    if changed:
        raise CheckpointError(f"the DAgger stage in {out} was run with other settings ({changed}, saved vs now); "
                              f"resume it with the saved ones, or remove {folder(out)} to start it over")
    return progress


def clear(out: Path) -> None:
    shutil.rmtree(folder(out), ignore_errors=True)
