"""What a batch does with each entry: skip it, resume it, run it or run it anew.

:func:`plan_batch` decides per entry from its output folder (:func:`output_state`): ``skip`` (a
complete ``result.npz`` + ``summary.json``), ``resume`` (stages of an interrupted fit), ``run``
(nothing yet) or, with ``overwrite``, ``overwrite``. :func:`select_index` keeps only the
manifest's I-th entry (``--index``, for a scheduler's array job).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from smartmocap.batch.manifest import BatchEntry, Manifest
from smartmocap.errors import InputError

COMPLETE_FILES = ("result.npz", "summary.json")
"""What a finished fit leaves in its output folder (``fit.py`` writes summary.json last)."""

Action = Literal["run", "resume", "skip", "overwrite"]


@dataclass
class Task:
    """What the batch does with one entry."""

    entry: BatchEntry
    """The entry."""
    action: Action
    """``run`` (fresh), ``resume`` (the fit's ``resume``), ``overwrite`` (the fit's ``overwrite``) or ``skip``."""


def output_state(out: Path) -> Literal["complete", "partial", "empty"]:
    """``complete``: result.npz and summary.json; ``partial``: an interrupted fit (its config.yaml
    plus saved stages or a result without summary) that ``--resume`` continues; ``empty`` else."""
    if all((out / f).is_file() for f in COMPLETE_FILES):
        return "complete"
    started = any((out / "stages").glob("*.state.pt")) or (out / "result.npz").is_file()
    return "partial" if started and (out / "config.yaml").is_file() else "empty"


def plan_batch(entries: Sequence[BatchEntry], overwrite: bool = False) -> list[Task]:
    """One task per entry: finished ones skipped, interrupted ones resumed, the rest run; with
    ``overwrite`` every entry runs anew (the fit's ``overwrite``)."""
    actions: dict[str, Action] = {"complete": "skip", "partial": "resume", "empty": "run"}
    return [Task(e, "overwrite" if overwrite else actions[output_state(e.out)]) for e in entries]


def select_index(manifest: Manifest, index: int) -> list[BatchEntry]:
    """The manifest's ``index``-th entry (0-based) alone; InputError when out of range."""
    n = len(manifest.entries)
    if not 0 <= index < n:
        raise InputError(manifest.path, f"--index {index} is out of range: the manifest has {n} entries "
                         f"(indices 0-{n - 1})")
    return [manifest.entries[index]]
