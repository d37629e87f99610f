"""What a DAgger stage keeps between its rounds, so that a stopped stage goes on at its next round.

In <out>/dagger/:
- round_<r>.npz: the decisions round r labelled (camera frames, proprio, the teacher's mean and log-std);
- progress.pt: after each round, how many rounds are done, the student's actor, the imitation
  optimiser, every random generator, the round table and the env steps and seconds so far.

Each file is written atomically, a round's decisions before the progress that names it, so progress.pt
never counts a round whose decisions are missing. A resumed stage loads the rounds it names and flies
the next: every round starts new episodes from the saved generator, so the rounds it flies are the
ones the uninterrupted stage would have flown. The folder is removed when the stage finishes (the
decisions of the `pixels` preset's eight rounds come to about 2 GB), unless the stage keeps its
decisions: they then move to <out>/decisions/, beside links to the earlier run's it learnt from, and a
later stage started from that run (`distill.py --init-actor RUN`) learns from them all again.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch

from swarm_mj.training.checkpoint import CheckpointError, atomic_write

PROGRESS = "progress.pt"
KEPT = "decisions"  # a finished stage's decisions, kept: what a stage started from its run learns from again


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


def kept_files(run: str | Path | None) -> list[Path]:
    """The decision files a finished stage kept in `run` (a run directory; none for a .pt, None or a stage
    that kept none), earlier runs' first."""
    return sorted((Path(run) / KEPT).glob("*.npz")) if run is not None and Path(run).is_dir() else []


def kept_count(run: str | Path | None) -> int:
    """How many decisions `run` kept (each file's labels read, not its frames)."""
    total = 0
    for path in kept_files(run):
        with np.load(path) as saved:
            total += len(saved["mean"])
    return total


def load_kept(run: str | Path | None) -> Iterator[dict[str, np.ndarray]]:
    for path in kept_files(run):
        with np.load(path) as saved:
            yield {k: saved[k] for k in saved.files}


def keep(out: Path, earlier: list[Path]) -> Path:
    """Move a finished stage's rounds to <out>/decisions, beside hard links (copies across file systems)
    to the `earlier` run's kept files it learnt from; its progress is dropped. Returns the folder."""
    kept = Path(out) / KEPT
    tmp = Path(out) / f".{KEPT}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    for i, path in enumerate(earlier):  # "earlier_" sorts before "round_": the order they were learnt in
        try:
            (tmp / f"earlier_{i:03d}.npz").hardlink_to(path)
        except OSError:
            shutil.copyfile(path, tmp / f"earlier_{i:03d}.npz")
    for path in sorted(folder(out).glob("round_*.npz")):
        path.rename(tmp / path.name)
    shutil.rmtree(kept, ignore_errors=True)
    tmp.rename(kept)  # the new set whole, or the old one: never half of each
    clear(out)
    return kept
