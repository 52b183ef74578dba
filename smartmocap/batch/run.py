"""A whole batch: load and check the manifest, plan, run, report (``smartmocap fit --batch``)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from smartmocap.batch.manifest import load_manifest
from smartmocap.batch.plan import plan_batch, select_index
from smartmocap.batch.report import SUMMARY_NAME, BatchReport, write_resolved_manifest, write_summary
from smartmocap.batch.runner import CommandFn, Outcome, child_command, run_batch
from smartmocap.errors import InputError


def run_manifest(path: str | Path, out_root: str | Path | None = None, *, workers: int = 1, index: int | None = None,
                 overwrite: bool = False, extra_sets: Sequence[str] = (), progress: bool = True,
                 command: CommandFn = child_command) -> BatchReport:
    """Load and check the manifest, plan (:func:`plan_batch`), run (:func:`run_batch`). Without
    ``index`` the resolved manifest and the batch summary are written to the output root (the
    summary after every finished entry); with ``index`` only that entry is fitted and nothing
    shared is written, so that array tasks never write the same file."""
    manifest = load_manifest(path, out_root, extra_sets)
    if workers < 1:
        raise InputError(None, f"--workers must be >= 1, got {workers}")
    entries = manifest.entries if index is None else select_index(manifest, index)
    tasks = plan_batch(entries, overwrite)
    summary = None if index is not None else manifest.out_root / SUMMARY_NAME
    started = time.time()
    on_update = None
    if summary is not None:
        manifest.out_root.mkdir(parents=True, exist_ok=True)
        write_resolved_manifest(manifest)

        def on_update(outcomes: list[Outcome]) -> None:
            write_summary(summary, manifest, outcomes, started)

    outcomes = run_batch(tasks, workers=workers, command=command, progress=progress, on_update=on_update)
    return BatchReport(manifest, outcomes, summary)
