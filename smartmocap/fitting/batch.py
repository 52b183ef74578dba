"""Batch fitting: many sequences from one manifest, each fitted by its own ``smartmocap fit`` process.

``smartmocap fit --batch manifest.yaml --out ROOT --workers N`` (docs/BATCH.md):

1. :func:`load_manifest` reads and checks the whole manifest before any fitting starts: unknown
   keys, missing sequence folders, duplicate output folders, config keys and values of every entry
   (each entry's :class:`~smartmocap.fitting.config.FitConfig` is resolved exactly as its process
   will resolve it). Every problem is one :class:`InputError` naming the manifest and the entry.
2. :func:`plan_batch` decides per entry: ``skip`` (its output folder holds a complete
   ``result.npz`` + ``summary.json``), ``resume`` (stages of an interrupted fit are there),
   ``run`` (nothing yet) or, with ``overwrite``, ``overwrite``. :func:`select_index` keeps only the
   manifest's I-th entry (``--index``, for a scheduler's array job).
3. :func:`run_batch` runs the entries' commands (:func:`fit_command` unless another is injected),
   at most ``workers`` at a time, each a subprocess whose stdout and stderr go to ``OUT/fit.log``:
   a crash (exception, segfault, out of memory) ends that process only. One progress bar counts
   the entries done, failures in its postfix.
4. :func:`run_manifest` ties these together and keeps ``ROOT/batch_summary.json`` (per entry:
   status ok / skipped / failed / pending / interrupted, seconds, log, reason) and
   ``ROOT/batch_manifest.yaml`` (the manifest resolved: absolute paths, defaults merged; itself a
   valid manifest) up to date.
"""

from __future__ import annotations

import difflib
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

import yaml

from smartmocap import config
from smartmocap.errors import InputError

MANIFEST_KEYS = ("out_root", "defaults", "sequences")
"""Top-level keys of a manifest (keys starting with ``_`` are metadata and ignored)."""
DEFAULT_KEYS = ("config", "set", "device", "cameras", "frames")
"""Keys of ``defaults:``; each entry may override them."""
ENTRY_KEYS = ("sequence", "out", *DEFAULT_KEYS)
"""Keys of one ``sequences:`` entry."""
LOG_NAME = "fit.log"
"""Each entry's log (the fit's stdout and stderr) in its output folder."""
SUMMARY_NAME = "batch_summary.json"
"""The batch summary in the output root."""
RESOLVED_NAME = "batch_manifest.yaml"
"""The resolved manifest in the output root."""
COMPLETE_FILES = ("result.npz", "summary.json")
"""What a finished fit leaves in its output folder (``fit.py`` writes summary.json last)."""

Action = Literal["run", "resume", "skip", "overwrite"]
Status = Literal["ok", "skipped", "failed", "pending", "interrupted"]


# ---- manifest ----------------------------------------------------------------------------------

@dataclass
class BatchEntry:
    """One sequence of a manifest, every path absolute and the defaults merged in."""

    index: int
    """Position in the manifest's ``sequences:`` list (0-based; what ``--index`` selects)."""
    sequence: Path
    """The sequence folder."""
    out: Path
    """Its output folder."""
    config: Path
    """The fit config file (the entry's, else ``defaults.config``, else the shipped default)."""
    sets: list[str] = field(default_factory=list)
    """``KEY=VALUE`` overrides, applied in order: ``defaults.set``, the entry's ``set``, the command line's."""
    device: str | None = None
    """``cpu``, ``cuda`` or ``cuda:N`` (None: the config's)."""
    cameras: list[str] | None = None
    """Camera subset by name (None: every camera)."""
    frames: str | None = None
    """Frame range ``A:B`` (None: all frames)."""

    @property
    def name(self) -> str:
        """The sequence folder's name."""
        return self.sequence.name

    @property
    def log(self) -> Path:
        """This entry's log file."""
        return self.out / LOG_NAME

    def label(self) -> str:
        """``entry I (NAME)``, as errors and reports name it."""
        return f"entry {self.index} ({self.name})"


@dataclass
class Manifest:
    """A parsed manifest."""

    path: Path
    """The manifest file."""
    out_root: Path
    """The output root (``--out``, else the manifest's ``out_root:``): default output folders and
    the batch summary live here."""
    entries: list[BatchEntry]
    """The entries, in manifest order."""


def _unknown(keys: Mapping[str, Any], known: Sequence[str], where: str, path: Path) -> None:
    for k in keys:
        if not isinstance(k, str):
            raise InputError(path, f"{where}: keys must be strings, got {k!r}")
        if k.startswith("_") or k in known:
            continue
        close = difflib.get_close_matches(k, known, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise InputError(path, f"{where}: unknown key {k!r}{hint}; known keys: {', '.join(known)}")


def _string(v: Any, key: str, where: str, path: Path) -> str | None:
    if v is None:
        return None
    if not isinstance(v, str) or not v.strip():
        raise InputError(path, f"{where}: {key} must be a non-empty string, got {v!r}")
    return v


def _frames(v: Any, where: str, path: Path) -> str | None:
    if v is not None and not isinstance(v, str):  # YAML 1.1 reads 10:20 as the base-60 integer 620
        raise InputError(path, f"{where}: frames must be a quoted string such as '0:300', got {v!r}")
    return _string(v, "frames", where, path)


def _cameras(v: Any, where: str, path: Path) -> list[str] | None:
    if v is None:
        return None
    if isinstance(v, str):
        v = [c.strip() for c in v.split(",") if c.strip()]
    if not isinstance(v, list) or not v or not all(isinstance(c, str) and c for c in v):
        raise InputError(path, f"{where}: cameras must be a list of camera names (or 'a,b'), got {v!r}")
    return list(v)


def _sets(v: Any, where: str, path: Path) -> list[str]:
    if v is None:
        return []
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not all(isinstance(s, str) and "=" in s for s in v):
        raise InputError(path, f"{where}: set must be a list of 'KEY=VALUE' strings, got {v!r}")
    return list(v)


def _path(v: Any, key: str, where: str, path: Path, base: Path) -> Path | None:
    text = _string(v, key, where, path)
    return None if text is None else (base / Path(text).expanduser()).resolve()


def _mapping(v: Any, where: str, path: Path) -> Mapping[str, Any]:
    if v is None:
        return {}
    if not isinstance(v, Mapping):
        raise InputError(path, f"{where} must be a mapping of keys, got {type(v).__name__}")
    return v


def _entry(i: int, item: Any, defaults: Mapping[str, Any], root: Path, path: Path,
           extra_sets: Sequence[str]) -> BatchEntry:
    """Entry ``i`` of the manifest ``path``: an entry's key (even null) replaces the default's,
    its ``set`` items go after the defaults'."""
    from smartmocap.fitting.config import DEFAULT_CONFIG_FILE

    base = path.parent
    where = f"entry {i}"
    item = {"sequence": item} if isinstance(item, str) else _mapping(item, where, path)
    _unknown(item, ENTRY_KEYS, where, path)
    seq = _path(item.get("sequence"), "sequence", where, path, base)
    if seq is None:
        raise InputError(path, f"{where}: no sequence (sequence: PATH)")
    where = f"entry {i} ({seq.name})"
    merged = {**defaults, **item}
    out = _string(item.get("out"), "out", where, path)
    return BatchEntry(
        index=i, sequence=seq,
        out=(root / Path(out).expanduser()).resolve() if out else root / seq.name,
        config=_path(merged.get("config"), "config", where, path, base) or DEFAULT_CONFIG_FILE,
        sets=[*_sets(defaults.get("set"), "defaults", path), *_sets(item.get("set"), where, path), *extra_sets],
        device=_string(merged.get("device"), "device", where, path),
        cameras=_cameras(merged.get("cameras"), where, path),
        frames=_frames(merged.get("frames"), where, path))


def parse_manifest(raw: Any, path: str | Path, out_root: str | Path | None = None,
                   extra_sets: Sequence[str] = ()) -> Manifest:
    """The manifest ``raw`` (the YAML's content) read from ``path``: structure only, no file checks.

    Relative ``sequence``, ``config`` and ``out_root`` paths resolve against the manifest's folder,
    a relative entry ``out`` against the output root; an entry without ``out`` gets
    ``<out_root>/<sequence folder name>``. ``out_root`` (the command line's ``--out``) replaces the
    manifest's ``out_root:``. ``extra_sets`` (the command line's overrides) go after every entry's
    ``set``. An entry may be just the sequence path. InputError naming the manifest and the entry."""
    path = Path(path).resolve()
    base = path.parent
    top = _mapping(raw, "the manifest", path)
    _unknown(top, MANIFEST_KEYS, "the manifest", path)
    defaults = _mapping(top.get("defaults"), "defaults", path)
    _unknown(defaults, DEFAULT_KEYS, "defaults", path)
    root = Path(out_root).expanduser().resolve() if out_root is not None else \
        _path(top.get("out_root"), "out_root", "the manifest", path, base)
    if root is None:
        raise InputError(path, "no output root: give --out ROOT or out_root: in the manifest")
    items = top.get("sequences")
    if not isinstance(items, list) or not items:
        raise InputError(path, "sequences: must be a non-empty list of entries ({sequence: PATH, ...} or PATH)")
    for key, check in (("config", _string), ("device", _string)):
        check(defaults.get(key), key, "defaults", path)
    _sets(defaults.get("set"), "defaults", path)
    _cameras(defaults.get("cameras"), "defaults", path)
    _frames(defaults.get("frames"), "defaults", path)
    entries = [_entry(i, item, defaults, root, path, extra_sets) for i, item in enumerate(items)]
    return Manifest(path, root, entries)


def entry_config(entry: BatchEntry):
    """The entry's :class:`FitConfig` as its ``smartmocap fit`` process resolves it (file <
    sequence, out, cameras, frames, device < ``set``), validated."""
    from smartmocap import config
    from smartmocap.fitting.config import FitConfig

    overrides = {"sequence": str(entry.sequence), "out": str(entry.out), "cameras": entry.cameras,
                 "frames": entry.frames, "device": entry.device, "progress": False}
    cfg = config.load(FitConfig, entry.config, overrides=overrides, sets=entry.sets)
    cfg.validate(entry.config)
    return cfg


def check_entry(entry: BatchEntry) -> None:
    """InputError (without the manifest) when the sequence folder, its cameras or the config are wrong."""
    from smartmocap.io.cameras_yaml import read_cameras_yaml

    if not entry.sequence.is_dir():
        raise InputError(entry.sequence, "sequence folder does not exist")
    for name in ("cameras.yaml", "keypoints"):
        if not (entry.sequence / name).exists():
            raise InputError(entry.sequence / name, "missing (a sequence folder holds cameras.yaml and keypoints/)")
    if entry.cameras:
        known = list(read_cameras_yaml(entry.sequence / "cameras.yaml").cameras)
        unknown = [c for c in entry.cameras if c not in known]
        if unknown:
            raise InputError(entry.sequence / "cameras.yaml", f"unknown camera(s) {', '.join(unknown)}; "
                             f"known: {', '.join(known)}")
    if entry.out.exists() and not entry.out.is_dir():
        raise InputError(entry.out, "output path exists and is not a folder")
    entry_config(entry)


def validate_manifest(manifest: Manifest) -> None:
    """Check every entry (:func:`check_entry`) and that no two share an output folder; the first
    problem as one InputError naming the manifest and the entry."""
    seen: dict[Path, BatchEntry] = {}
    for e in manifest.entries:
        if e.out in seen:
            raise InputError(manifest.path, f"{e.label()}: output folder {e.out} is also {seen[e.out].label()}'s "
                             "(give one of them another out:)")
        seen[e.out] = e
    for e in manifest.entries:
        try:
            check_entry(e)
        except InputError as err:
            raise InputError(manifest.path, f"{e.label()}: {err}") from None


def load_manifest(path: str | Path, out_root: str | Path | None = None, extra_sets: Sequence[str] = ()) -> Manifest:
    """Read, parse (:func:`parse_manifest`) and check (:func:`validate_manifest`) a manifest file."""
    path = Path(path)
    manifest = parse_manifest(config.read_yaml_document(path, "manifest file"), path, out_root, extra_sets)
    validate_manifest(manifest)
    return manifest


def resolved_manifest(manifest: Manifest) -> dict[str, Any]:
    """The manifest with every path absolute and the defaults merged into each entry (loads back
    as an equal manifest)."""
    def entry(e: BatchEntry) -> dict[str, Any]:
        d: dict[str, Any] = {"sequence": str(e.sequence), "out": str(e.out), "config": str(e.config)}
        if e.sets:
            d["set"] = list(e.sets)
        d.update({k: v for k, v in (("device", e.device), ("cameras", e.cameras), ("frames", e.frames))
                  if v is not None})
        return d

    return {"_source": str(manifest.path), "out_root": str(manifest.out_root),
            "sequences": [entry(e) for e in manifest.entries]}


# ---- planning ----------------------------------------------------------------------------------

@dataclass
class Task:
    """What the batch does with one entry."""

    entry: BatchEntry
    """The entry."""
    action: Action
    """``run`` (fresh), ``resume`` (``--resume``), ``overwrite`` (``--overwrite``) or ``skip``."""


def output_state(out: Path) -> Literal["complete", "partial", "empty"]:
    """``complete``: result.npz and summary.json; ``partial``: an interrupted fit (its config.yaml
    plus saved stages or a result without summary) that ``--resume`` continues; ``empty`` else."""
    if all((out / f).is_file() for f in COMPLETE_FILES):
        return "complete"
    started = any((out / "stages").glob("*.state.pt")) or (out / "result.npz").is_file()
    return "partial" if started and (out / "config.yaml").is_file() else "empty"


def plan_batch(entries: Sequence[BatchEntry], overwrite: bool = False) -> list[Task]:
    """One task per entry: finished ones skipped, interrupted ones resumed, the rest run; with
    ``overwrite`` every entry runs anew with ``--overwrite``."""
    actions: dict[str, Action] = {"complete": "skip", "partial": "resume", "empty": "run"}
    return [Task(e, "overwrite" if overwrite else actions[output_state(e.out)]) for e in entries]


def select_index(manifest: Manifest, index: int) -> list[BatchEntry]:
    """The manifest's ``index``-th entry (0-based) alone; InputError when out of range."""
    n = len(manifest.entries)
    if not 0 <= index < n:
        raise InputError(manifest.path, f"--index {index} is out of range: the manifest has {n} entries "
                         f"(indices 0-{n - 1})")
    return [manifest.entries[index]]


# ---- running -----------------------------------------------------------------------------------

CommandFn = Callable[[Task], list[str]]
"""The argv that fits one task (:func:`fit_command`; tests inject a stand-in)."""


def fit_command(task: Task, python: str | None = None) -> list[str]:
    """``python -m smartmocap.cli.main fit SEQ --out OUT ...`` for ``task``: the entry's config,
    cameras, frames, device and sets, no progress bars, ``--resume`` / ``--overwrite`` by action."""
    e = task.entry
    argv = [python or sys.executable, "-m", "smartmocap.cli.main", "fit", str(e.sequence), "--out", str(e.out),
            "--config", str(e.config), "--no-progress"]
    if e.cameras:
        argv.append("--cameras=" + ",".join(e.cameras))
    if e.frames:
        argv.append("--frames=" + e.frames)  # "=" so that a range such as -50: is not read as a flag
    if e.device:
        argv.append("--device=" + e.device)
    if task.action in ("resume", "overwrite"):
        argv.append("--" + task.action)
    for s in e.sets:
        argv.append("--set=" + s)
    return argv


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
    """Start ``task``'s process with its output appended to its log; an Outcome if it cannot start."""
    e = task.entry
    t0 = time.time()
    try:
        argv = command(task)
        e.out.mkdir(parents=True, exist_ok=True)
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


def run_batch(tasks: Sequence[Task], workers: int = 1, command: CommandFn = fit_command, progress: bool = True,
              on_update: Callable[[list[Outcome]], None] | None = None, env: Mapping[str, str] | None = None,
              poll_s: float = 0.1) -> list[Outcome]:
    """Run ``tasks`` (skipped ones are not run), at most ``workers`` processes at a time, each
    ``command(task)`` with its output appended to its ``fit.log``. Returns one outcome per task,
    in task order; ``on_update`` gets them (``pending`` for those not done) after every change.
    On KeyboardInterrupt the running processes are stopped (``interrupted``), ``on_update`` called
    and the interrupt re-raised: a rerun resumes them."""
    if workers < 1:
        raise InputError(None, f"--workers must be >= 1, got {workers}")
    from tqdm import tqdm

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


# ---- the whole batch ---------------------------------------------------------------------------

@dataclass
class BatchReport:
    """What :func:`run_manifest` did."""

    manifest: Manifest
    """The manifest."""
    outcomes: list[Outcome]
    """One per entry run or skipped (just the selected one with ``index``)."""
    summary: Path | None
    """``batch_summary.json`` (None with ``index``: array tasks write no shared file)."""

    @property
    def failed(self) -> list[Outcome]:
        """The failed or interrupted entries."""
        return [o for o in self.outcomes if o.status in ("failed", "interrupted")]

    def counts(self) -> dict[str, int]:
        """Entries per status."""
        out: dict[str, int] = {}
        for o in self.outcomes:
            out[o.status] = out.get(o.status, 0) + 1
        return out


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_summary(path: Path, manifest: Manifest, outcomes: Sequence[Outcome], started: float) -> None:
    """``batch_summary.json``: the manifest, counts per status, seconds so far and one record per entry."""
    counts: dict[str, int] = {}
    for o in outcomes:
        counts[o.status] = counts.get(o.status, 0) + 1
    data = {"manifest": str(manifest.path), "resolved_manifest": str(manifest.out_root / RESOLVED_NAME),
            "out_root": str(manifest.out_root),
            "started": datetime.fromtimestamp(started, timezone.utc).astimezone().isoformat(timespec="seconds"),
            "seconds": round(time.time() - started, 3), "counts": counts,
            "entries": [{**o.__dict__, "seconds": round(o.seconds, 3)} for o in outcomes]}
    _write_atomic(path, json.dumps(data, indent=2) + "\n")


def run_manifest(path: str | Path, out_root: str | Path | None = None, *, workers: int = 1, index: int | None = None,
                 overwrite: bool = False, extra_sets: Sequence[str] = (), progress: bool = True,
                 command: CommandFn = fit_command) -> BatchReport:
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
        _write_atomic(manifest.out_root / RESOLVED_NAME,
                      yaml.safe_dump(resolved_manifest(manifest), sort_keys=False, allow_unicode=True))

        def on_update(outcomes: list[Outcome]) -> None:
            write_summary(summary, manifest, outcomes, started)

    outcomes = run_batch(tasks, workers=workers, command=command, progress=progress, on_update=on_update)
    return BatchReport(manifest, outcomes, summary)


def format_report(report: BatchReport) -> str:
    """The closing lines: counts, the failure list (entry, reason, log) and where the summary is."""
    counts = report.counts()
    parts = [f"{counts[s]} {s}" for s in ("ok", "skipped", "failed", "interrupted") if counts.get(s)]
    lines = [f"batch {report.manifest.path.name}: {', '.join(parts) or 'nothing to do'} "
             f"of {len(report.outcomes)} entr{'y' if len(report.outcomes) == 1 else 'ies'}"]
    if report.failed:
        lines.append("failed:")
        for o in report.failed:
            lines.append(f"  entry {o.index} ({Path(o.sequence).name}): {o.reason or o.status}\n    log: {o.log}")
    if report.summary is not None:
        lines.append(f"summary: {report.summary}")
    return "\n".join(lines)
