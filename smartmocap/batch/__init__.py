"""Batch fitting: many sequences from one manifest, each fitted by its own process
(``smartmocap fit --batch manifest.yaml --out ROOT --workers N``, docs/BATCH.md).

1. :mod:`.manifest`: :func:`load_manifest` reads and checks the whole manifest before any fitting
   starts; each entry's ``FitConfig`` is resolved (``entry_config``) exactly as its process fits it.
2. :mod:`.plan`: :func:`plan_batch` decides per entry ``skip`` / ``resume`` / ``run`` /
   ``overwrite``; :func:`select_index` keeps only the I-th entry (``--index``).
3. :mod:`.runner`: :func:`run_batch` writes each task's resolved config to ``OUT/fit_task.yaml`` and
   runs ``python -m smartmocap.batch.child OUT/fit_task.yaml`` (:mod:`.child`), at most ``workers``
   at a time, output to ``OUT/fit.log``.
4. :mod:`.report`: ``ROOT/batch_summary.json``, ``ROOT/batch_manifest.yaml`` and the closing lines
   (:func:`format_report`).
5. :mod:`.run`: :func:`run_manifest` ties these together.

The library takes paths and settings; ``cli/fit_cmd.py`` turns the ``--batch``, ``--workers``
and ``--index`` flags into a :func:`run_manifest` call.
"""

from smartmocap.batch.manifest import BatchEntry, Manifest, entry_config, load_manifest, parse_manifest, resolved_manifest
from smartmocap.batch.plan import Task, plan_batch, select_index
from smartmocap.batch.report import BatchReport, format_report
from smartmocap.batch.run import run_manifest
from smartmocap.batch.runner import Outcome, child_command, run_batch, task_config

__all__ = ["BatchEntry", "BatchReport", "Manifest", "Outcome", "Task", "child_command", "entry_config",
           "format_report", "load_manifest", "parse_manifest", "plan_batch", "resolved_manifest", "run_batch",
           "run_manifest", "select_index", "task_config"]
