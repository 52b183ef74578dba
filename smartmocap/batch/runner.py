"""Running a batch's tasks: one child process per entry, at most ``workers`` at a time.

Each task's process fits a config, not a command line: :func:`write_task_config` writes the
entry's resolved :class:`~smartmocap.fitting.config.FitConfig` (:func:`task_config`: the
manifest's :func:`~smartmocap.batch.manifest.entry_config` plus the plan's ``resume`` /
``overwrite``) to ``OUT/fit_task.yaml``, and the process is :func:`child_command`,
``python -m smartmocap.batch.child OUT/fit_task.yaml`` (:mod:`smartmocap.batch.child`), unless
another command is injected (tests do). Its stdout and stderr go to ``OUT/fit.log``: a crash
(exception, segfault, out of memory) ends that process only. :func:`run_batch` keeps one
progress bar counting the entries done, failures in its postfix, and returns one
:class:`Outcome` per task.
"""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

from tqdm import tqdm

from smartmocap import __version__, config
from smartmocap.batch.manifest import entry_config
from smartmocap.batch.plan import COMPLETE_FILES, Action, Task, output_state
from smartmocap.errors import InputError
from smartmocap.fitting.config import FitConfig

TASK_CONFIG_NAME = "fit_task.yaml"
"""The config an entry's process fits, in its output folder (:func:`write_task_config`)."""

Status = Literal["ok", "skipped", "failed", "pending", "interrupted"]

CommandFn = Callable[[Task], list[str]]
"""The argv of the process that fits one task (:func:`child_command`; tests inject a stand-in)."""


def task_config(task: Task) -> FitConfig:
    """The config ``task``'s process fits: the entry's (:func:`~smartmocap.batch.manifest.entry_config`)
    with ``resume`` or ``overwrite`` set when the plan says so."""
    cfg = entry_config(task.entry)
    if task.action == "resume":
        cfg.resume = True
    elif task.action == "overwrite":
        cfg.overwrite = True
    return cfg


def task_config_path(task: Task) -> Path:
    """Where :func:`write_task_config` puts ``task``'s config: ``OUT/fit_task.yaml``."""
    return task.entry.out / TASK_CONFIG_NAME


def write_task_config(task: Task) -> Path:
    """Write :func:`task_config` to :func:`task_config_path` (loads back as an equal config) -> the path."""
    path = task_config_path(task)
    config.dump(task_config(task), path, extra={"_batch": {"entry": task.entry.index, "action": task.action,
                                                           "smartmocap_version": __version__}})
    return path


def child_command(task: Task, python: str | None = None) -> list[str]:
    """``python -m smartmocap.batch.child OUT/fit_task.yaml``: the process that fits ``task``."""
    return [python or sys.executable, "-m", "smartmocap.batch.child", str(task_config_path(task))]


@dataclass
class Outcome:
    """How one entry ended."""

    index: int
    """The entry's manifest index."""
    sequence: str
    """The sequence folder."""
    out: str
    """The output folder."""
    action: Action
    """What was planned (:class:`Task`)."""
    status: Status
    """``ok``, ``skipped``, ``failed``, ``pending`` (not started yet) or ``interrupted``."""
    seconds: float = 0.0
    """Wall-clock seconds of its process."""
    log: str | None = None
    """Its log file (None when it has none)."""
    returncode: int | None = None
    """The process's exit status (negative: killed by that signal)."""
    reason: str | None = None
    """Why it failed: the exit status or signal and the log's last error line."""

    @classmethod
    def of(cls, task: Task, status: Status, **kw: Any) -> Outcome:
        e = task.entry
        log = str(e.log) if e.log.is_file() else None
        return cls(e.index, str(e.sequence), str(e.out), task.action, status, **{"log": log, **kw})


def child_env(workers: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of an entry's process: unbuffered output (nothing lost in a crash), a
    traceback on a segfault, and with several workers the CPU cores shared out between them
    (``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS``, unless already set)."""
    env = dict(os.environ if base is None else base)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONFAULTHANDLER"] = "1"
    if workers > 1:
        threads = str(max(1, (os.cpu_count() or 1) // workers))
        for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(k, threads)
    return env


def failure_reason(returncode: int, log: Path) -> str:
    """``killed by SIGSEGV`` / ``exit status 2``, plus the log's last ``error:`` line (the CLI's
    InputError) or else its last line (e.g. an exception's)."""
    if returncode < 0:
        try:
            head = f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            head = f"killed by signal {-returncode}"
    else:
        head = f"exit status {returncode}"
    lines = [ln.strip() for ln in _tail(log).splitlines() if ln.strip() and not ln.startswith("# ")]
    errors = [ln for ln in lines if ln.startswith("error:")]
    last = errors[-1] if errors else (lines[-1] if lines else "")
    return f"{head}: {last}" if last else head


def _tail(path: Path, size: int = 8192) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(max(0, f.seek(0, os.SEEK_END) - size))
            return f.read().decode("utf-8", "replace")
    except OSError:
        return ""


@dataclass
class _Running:
    task: Task
    proc: subprocess.Popen
    log: Any
    t0: float


def _start(task: Task, command: CommandFn, env: Mapping[str, str]) -> _Running | Outcome:
    """Write ``task``'s config and start its process with its output appended to its log; an
    Outcome if it cannot start."""
    e = task.entry
    t0 = time.time()
    try:
        e.out.mkdir(parents=True, exist_ok=True)
        write_task_config(task)
        argv = command(task)
        log = open(e.log, "a", encoding="utf-8")  # closed in _finish / _stop
    except (OSError, InputError) as err:
        return Outcome.of(task, "failed", reason=f"could not start: {err}")
    stamp = datetime.now(timezone.utc).astimezone().isoformat(timespec="seconds")
    log.write(f"# smartmocap batch {stamp}: {task.action} {e.label()}\n# {shlex.join(argv)}\n")
    log.flush()
    try:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=dict(env))
    except OSError as err:
        log.write(f"error: could not start: {err}\n")
        log.close()
        return Outcome.of(task, "failed", reason=f"could not start: {err}")
    return _Running(task, proc, log, t0)


def _finish(r: _Running, returncode: int) -> Outcome:
    r.log.close()
    seconds = time.time() - r.t0
    if returncode == 0 and output_state(r.task.entry.out) == "complete":
        return Outcome.of(r.task, "ok", seconds=seconds, returncode=0)
    reason = failure_reason(returncode, r.task.entry.log) if returncode else \
        f"exit status 0 but no {' + '.join(COMPLETE_FILES)} in the output folder"
    return Outcome.of(r.task, "failed", seconds=seconds, returncode=returncode, reason=reason)


def _stop(running: list[_Running], grace_s: float = 10.0) -> list[Outcome]:
    """Terminate (then kill) the running processes; their outcomes as ``interrupted``."""
    for r in running:
        if r.proc.poll() is None:
            r.proc.terminate()
    out = []
    deadline = time.time() + grace_s
    for r in running:
        try:
            r.proc.wait(max(0.1, deadline - time.time()))
        except subprocess.TimeoutExpired:
            r.proc.kill()
            r.proc.wait()
        r.log.close()
        out.append(Outcome.of(r.task, "interrupted", seconds=time.time() - r.t0, returncode=r.proc.returncode,
                              reason="interrupted: stopped with the batch (a rerun resumes it)"))
    return out


def run_batch(tasks: Sequence[Task], workers: int = 1, command: CommandFn = child_command, progress: bool = True,
              on_update: Callable[[list[Outcome]], None] | None = None, env: Mapping[str, str] | None = None,
              poll_s: float = 0.1) -> list[Outcome]:
    """Run ``tasks`` (skipped ones are not run), at most ``workers`` processes at a time, each
    ``command(task)`` (after :func:`write_task_config`) with its output appended to its ``fit.log``. Returns one outcome per task,
    in task order; ``on_update`` gets them (``pending`` for those not done) after every change.
    On KeyboardInterrupt the running processes are stopped (``interrupted``), ``on_update`` called
    and the interrupt re-raised: a rerun resumes them."""
    if workers < 1:
        raise InputError(None, f"--workers must be >= 1, got {workers}")
    env = child_env(workers) if env is None else env
    outcomes: dict[int, Outcome] = {}
    for i, t in enumerate(tasks):
        outcomes[i] = Outcome.of(t, "skipped" if t.action == "skip" else "pending")
    todo = [i for i, t in enumerate(tasks) if t.action != "skip"]
    running: dict[int, _Running] = {}
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc="fit batch", unit="seq", file=sys.stderr,
               disable=not progress, dynamic_ncols=True)

    def done(i: int, o: Outcome) -> None:
        outcomes[i] = o
        if o.status == "failed":
            bar.write(f"failed: {tasks[i].entry.label()}: {o.reason} (log: {o.log})", file=sys.stderr)
        bar.set_postfix(failed=sum(x.status == "failed" for x in outcomes.values()), refresh=False)
        bar.update(1)
        if on_update:
            on_update([outcomes[k] for k in range(len(tasks))])

    bar.set_postfix(failed=0, refresh=False)
    if on_update:
        on_update([outcomes[k] for k in range(len(tasks))])
    try:
        while todo or running:
            while todo and len(running) < workers:
                i = todo.pop(0)
                started = _start(tasks[i], command, env)
                if isinstance(started, Outcome):
                    done(i, started)
                else:
                    running[i] = started
            for i, r in list(running.items()):
                rc = r.proc.poll()
                if rc is not None:
                    del running[i]
                    done(i, _finish(r, rc))
            if running:
                time.sleep(poll_s)
    except KeyboardInterrupt:
        for i, o in zip(list(running), _stop(list(running.values()))):
            outcomes[i] = o
        if on_update:
            on_update([outcomes[k] for k in range(len(tasks))])
        raise
    finally:
        bar.close()
    return [outcomes[k] for k in range(len(tasks))]
