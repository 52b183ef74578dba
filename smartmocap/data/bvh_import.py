"""Batch import of BVH motion capture: retarget every clip onto the body model, AMASS layout.

:func:`import_bvh` is what ``smartmocap import-bvh`` and ``scripts/import_bandai.py`` run:

1. find the clips (a ``.bvh`` file, or every ``*.bvh`` under a folder; file stems must differ,
   since each clip becomes ``<out>/<stem>.npz``);
2. check before any fitting: the outputs (nothing is replaced unless ``overwrite``; with
   ``resume`` the clips whose ``.npz`` exists are skipped, provided the settings are those of the
   earlier run in ``config.yaml``), then every clip (parsed, has the mapped joints, at least
   ``min_frames`` frames at the output rate). In folder mode a bad clip is skipped with a
   warning; a single file that is bad is an error;
3. fit each clip (:func:`smartmocap.data.retarget.retarget`), in this process or in
   ``workers`` processes with one torch thread each, and write its ``.npz`` as soon as it is
   done (whole or not at all, :func:`smartmocap.data.amass.write_clip`), rewriting
   ``import_report.csv`` after every clip, so that an interrupted import resumes where it
   stopped.

Outputs: ``<out>/<stem>.npz`` (poses (N,72), trans, betas, gender, mocap_framerate,
retarget_residual_cm, body_model, contacts), ``import_report.csv`` (per clip: status, frames,
residual, bone-direction error overall and per bone chain, :data:`REPORT_COLUMNS`) and
``config.yaml``: the resolved :class:`BvhImportJob` (input, output, mapping, body model and every
setting; :func:`smartmocap.config.load` reads it back, ``smartmocap import-bvh --config`` too)
plus metadata, ``_mapping`` (the joint mapping as it was read, which ``resume`` compares).

Error messages name this module's arguments and :class:`BvhImportConfig` fields (dotted for
nested ones, e.g. ``retarget.fps``).
"""

from __future__ import annotations

import csv
import math
import multiprocessing
import sys
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from smartmocap import config
from smartmocap.body.model import load_body_model
from smartmocap.data.amass import write_clip
from smartmocap.data.bvh import Bvh, read_bvh
from smartmocap.data.retarget import CHAINS, JointMapping, RetargetConfig, load_mapping, mapping_to_dict, retarget
from smartmocap.errors import InputError

REPORT_NAME = "import_report.csv"
CONFIG_NAME = "config.yaml"
REPORT_COLUMNS: list[str] = (["clip", "status", "frames", "residual_cm_mean", "residual_cm_max", "direction_deg_mean"]
                             + [f"direction_deg_{c}" for c in CHAINS])
"""Columns of ``import_report.csv``: ``direction_deg_<chain>`` is the clip's mean bone-direction
error over that chain's mapped bones (:data:`smartmocap.data.retarget.CHAINS`), blank when the
mapping maps no bone of it."""

# settings that must match for resume=True to continue an earlier import ("mapping": the mapping's
# content, stored as _mapping, whatever preset name or path it was read from)
_RESUME_KEYS = ("body_model", "min_frames", "mapping", "retarget")


@dataclass
class BvhImportConfig:
    """Batch BVH import settings."""

    retarget: RetargetConfig = field(default_factory=RetargetConfig)
    """Per-clip fit settings; ``retarget.fps`` is the output frame rate."""
    min_frames: int = 25
    """Clips with fewer frames than this at the output frame rate are skipped (25: one prior window)."""
    workers: int = 1
    """Clips fitted at once, each in its own process with one torch thread (1: in this process)."""
    threads: int | None = None
    """Torch CPU threads of the fit when ``workers`` is 1 (None: leave torch's setting)."""

    def validate(self) -> None:
        """:class:`InputError` naming the first setting out of range (its dotted config key)."""
        r = self.retarget
        checks = [("retarget.fps", r.fps, r.fps > 0, "positive"),
                  ("retarget.shape_iters", r.shape_iters, r.shape_iters >= 0, "at least 0"),
                  ("retarget.pose_iters", r.pose_iters, r.pose_iters >= 0, "at least 0"),
                  ("retarget.lr", r.lr, r.lr > 0, "positive"),
                  ("retarget.lr_final", r.lr_final, 0 < r.lr_final <= r.lr, f"positive and at most retarget.lr ({r.lr})"),
                  ("min_frames", self.min_frames, self.min_frames >= 1, "at least 1"),
                  ("workers", self.workers, self.workers >= 1, "at least 1"),
                  ("threads", self.threads, self.threads is None or self.threads >= 1, "at least 1 (or null)")]
        checks += [(f"retarget.{k}", getattr(r, k), getattr(r, k) >= 0, "at least 0")
                   for k in ("shape_prior", "w_orient", "w_prior", "w_smooth", "w_dir")]
        for key, value, ok, what in checks:
            if not ok:
                raise InputError(None, f"{key} must be {what} (got {value})")


@dataclass(kw_only=True)
class BvhImportJob(BvhImportConfig):
    """One import as ``smartmocap import-bvh`` runs it and ``<out>/config.yaml`` records it: the
    input and output, the joint mapping and the body model, plus the :class:`BvhImportConfig`
    settings. ``import_bvh(job.input, job.out, job.mapping, job.body_model, job)`` runs it."""

    input: str
    """A ``.bvh`` file, or a folder searched (recursively) for ``*.bvh``."""
    out: str
    """Output folder: ``<stem>.npz`` per clip, ``import_report.csv`` and ``config.yaml``."""
    mapping: str = "bandai"
    """Joint mapping: a preset name (``bandai``, ``cmu``) or a mapping YAML file (see the presets)."""
    body_model: str = "standin"
    """Body model the clips are fitted with: ``standin`` or a SMPL/SMPL+H model file or folder."""


@dataclass
class ImportSummary:
    """What :func:`import_bvh` did."""

    out: Path
    """Output folder."""
    rows: list[dict[str, Any]]
    """The rows of ``import_report.csv``, input order."""
    fitted: int
    """Clips fitted and written by this call."""
    resumed: int
    """Clips whose ``.npz`` existed and were kept (``resume``)."""
    skipped: int
    """Clips skipped before fitting (unreadable, missing joints, too short)."""
    failed: int
    """Clips whose fit failed (e.g. diverged)."""
    frames: int
    """Frames of the clips fitted by this call."""
    residual_cm_mean: float
    """Mean residual over those frames (NaN when none)."""
    direction_deg_mean: dict[str, float] = field(default_factory=dict)
    """``"all"`` and each chain -> mean bone-direction error over those frames."""

    @property
    def ok(self) -> int:
        """Clips with an output (fitted now or resumed)."""
        return self.fitted + self.resumed


class OutputsExist(InputError):
    """Outputs of an earlier import are in the way (neither ``overwrite`` nor ``resume``)."""

    def __init__(self, out: Path, existing: list[Path]):
        self.existing = existing
        super().__init__(out, f"{len(existing)} output file(s) exist (e.g. {existing[0].name}); pass "
                              "overwrite=True to replace them, or resume=True to keep the finished clips "
                              "and fit the rest")


class SettingsDiffer(InputError):
    """``resume``, but the settings differ from the earlier import's (its ``config.yaml``)."""

    def __init__(self, config_path: Path, differences: list[str]):
        self.differences = differences
        """One ``"key (old -> new)"`` per differing setting (dotted keys)."""
        super().__init__(config_path, "resume=True, but these settings differ from the earlier import's: "
                                      f"{'; '.join(differences)}; resume with the same settings, or overwrite=True")


def find_bvh_files(input_path: str | Path) -> tuple[list[Path], bool]:
    """``(files, batch)``: ``[input]`` for a file (batch False), else every ``*.bvh`` / ``*.BVH``
    under the folder, sorted (batch True). Raises :class:`InputError` when there is none or two
    share a stem (each clip is written as ``<stem>.npz``)."""
    p = Path(input_path)
    if p.is_file():
        return [p], False
    if not p.is_dir():
        raise InputError(p, "no such file or folder")
    files = sorted(set(p.rglob("*.bvh")) | set(p.rglob("*.BVH")))
    if not files:
        raise InputError(p, "no .bvh files in this folder")
    stems = [f.stem for f in files]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise InputError(p, f"several BVH files share the name(s) {', '.join(dup[:5])} (each becomes <out>/<name>.npz)")
    return files, True


def output_frames(bvh: Bvh, fps: float) -> int:
    """Frames of a clip once resampled to ``fps`` (duration kept)."""
    return int(math.floor((bvh.num_frames - 1) * fps / bvh.fps + 1e-6)) + 1


def check_clip(path: Path, mapping: JointMapping, cfg: BvhImportConfig) -> None:
    """Raise :class:`InputError` naming ``path`` when the clip cannot be imported (parse, joints, length)."""
    bvh = read_bvh(path)
    mapping.check(bvh, path)
    n = output_frames(bvh, cfg.retarget.fps)
    if n < cfg.min_frames:
        raise InputError(path, f"clip has {n} frames at {cfg.retarget.fps:g} fps, fewer than "
                               f"min_frames = {cfg.min_frames}")


def _row(clip: str, status: str) -> dict[str, Any]:
    return {c: "" for c in REPORT_COLUMNS} | {"clip": clip, "status": status}


def _write_report(path: Path, rows: list[dict[str, Any]]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=REPORT_COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def _read_report(path: Path) -> dict[str, dict[str, Any]]:
    if not path.is_file():
        return {}
    try:
        with open(path, newline="") as fh:
            return {r["clip"]: {c: r.get(c, "") for c in REPORT_COLUMNS} for r in csv.DictReader(fh)}
    except (OSError, KeyError, csv.Error):
        return {}


def _fit_clip(path: Path, target: Path, mapping: JointMapping, body_model: Any, rcfg: RetargetConfig
              ) -> tuple[dict[str, Any], np.ndarray | None, dict[str, np.ndarray]]:
    """Fit one clip and write it: ``(report row, residual (N,) or None, direction per chain)``."""
    try:
        res = retarget(read_bvh(path), mapping, body_model, rcfg, path)
    except InputError as e:
        return _row(path.name, f"failed: {e.problem}"), None, {}
    write_clip(target, res.clip)
    r = res.residual_cm
    row = _row(path.name, "ok") | {"frames": len(r), "residual_cm_mean": f"{r.mean():.3f}",
                                   "residual_cm_max": f"{r.max():.3f}",
                                   "direction_deg_mean": f"{res.direction_deg.mean():.3f}"}
    for c, d in res.direction_deg_chains.items():
        row[f"direction_deg_{c}"] = f"{d.mean():.3f}"
    dirs = {"all": res.direction_deg} | dict(res.direction_deg_chains)
    return row, r, dirs


_WORKER: dict[str, Any] = {}


def _init_worker(mapping: JointMapping, body_model: Any, rcfg: RetargetConfig) -> None:
    torch.set_num_threads(1)
    _WORKER.update(mapping=mapping, body_model=body_model, rcfg=rcfg)


def _worker_fit(path: str, target: str) -> tuple[dict[str, Any], np.ndarray | None, dict[str, np.ndarray]]:
    return _fit_clip(Path(path), Path(target), _WORKER["mapping"], _WORKER["body_model"], _WORKER["rcfg"])


def clip_line(row: dict[str, Any]) -> str:
    """One line about a finished clip, as the importer prints it."""
    if row["status"] != "ok":
        return f"{row['clip']}: {row['status']}"
    chains = ", ".join(f"{c} {float(row[f'direction_deg_{c}']):.1f}" for c in CHAINS if row.get(f"direction_deg_{c}"))
    return (f"{row['clip']}: {row['frames']} frames, residual {float(row['residual_cm_mean']):.2f} cm "
            f"(max {float(row['residual_cm_max']):.2f}), bone directions {float(row['direction_deg_mean']):.2f} deg"
            + (f" ({chains})" if chains else ""))


def import_bvh(input: str | Path, out: str | Path, mapping: str | Path | JointMapping = "bandai",
               body_model: Any = "standin", cfg: BvhImportConfig | None = None, overwrite: bool = False,
               resume: bool = False, progress: bool = False, log: Callable[[str], None] | None = None
               ) -> ImportSummary:
    """Retarget a BVH file or folder into AMASS-layout clips under ``out`` (module docstring).

    ``mapping``: a preset name, a mapping YAML or a :class:`JointMapping`; ``body_model``:
    ``"standin"``, a model path, or a loaded body model; ``overwrite``: replace existing outputs;
    ``resume``: keep the clips whose ``.npz`` exists and fit the others (the settings must be
    those of ``config.yaml``); ``progress``: a progress bar on stderr; ``log``: receives one line
    per finished or skipped clip (warnings included). Raises :class:`InputError` (before any
    fitting) for bad arguments or settings (:meth:`BvhImportConfig.validate`), outputs in the way
    (:class:`OutputsExist`), ``resume`` with other settings than the earlier import's
    (:class:`SettingsDiffer`), a bad single file, or a folder without one usable clip.
    """
    cfg = BvhImportConfig() if cfg is None else cfg
    out_spec, out = str(out), Path(out)
    bar = None

    def emit(msg: str) -> None:
        if log is None:
            return
        if bar is None:
            log(msg)
        else:  # keep the bar intact
            with bar.external_write_mode(file=sys.stderr):
                log(msg)

    if overwrite and resume:
        raise InputError(out, "overwrite=True and resume=True exclude each other")
    cfg.validate()
    mapping_spec = str(mapping) if not isinstance(mapping, JointMapping) else (mapping.source or mapping.name)
    if not isinstance(mapping, JointMapping):
        mapping = load_mapping(mapping)
    files, batch = find_bvh_files(input)
    body_spec = str(body_model) if isinstance(body_model, (str, Path)) else str(getattr(body_model, "kind", "custom"))
    if isinstance(body_model, (str, Path)):
        body_model = load_body_model(body_model)

    targets = {f: out / (f.stem + ".npz") for f in files}
    job = BvhImportJob(**{f.name: getattr(cfg, f.name) for f in fields(BvhImportConfig)}, input=str(input),
                       out=out_spec, mapping=mapping_spec, body_model=body_spec)
    meta = {"_command": "import-bvh", "_mapping": mapping_to_dict(mapping)}
    done: set[Path] = set()
    old_rows: dict[str, dict[str, Any]] = {}
    if resume:
        _check_resume(out / CONFIG_NAME, job, meta["_mapping"])
        done = {f for f, t in targets.items() if t.is_file()}
        old_rows = _read_report(out / REPORT_NAME)
    elif not overwrite:
        existing = [p for p in [*targets.values(), out / REPORT_NAME, out / CONFIG_NAME] if p.exists()]
        if existing:
            raise OutputsExist(out, existing)

    # Check every clip still to do before any fitting.
    todo: list[Path] = []
    rows: dict[Path, dict[str, Any]] = {}
    for f in files:
        if f in done:  # the earlier run's report row, when it has one
            old = old_rows.get(f.name)
            rows[f] = old if old is not None and old["status"] == "ok" else _row(f.name, "ok")
            continue
        try:
            check_clip(f, mapping, cfg)
        except InputError as e:
            if not batch:
                raise
            emit(f"warning: skipping {e}")
            rows[f] = _row(f.name, f"skipped: {e.problem}")
            continue
        todo.append(f)
    if not todo and not done:
        raise InputError(input, "no usable BVH clip (all were skipped)")

    out.mkdir(parents=True, exist_ok=True)
    config.dump(job, out / CONFIG_NAME, extra=meta)

    def report() -> None:
        _write_report(out / REPORT_NAME, [rows[f] for f in files if f in rows])

    report()
    results: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
    n_failed = 0
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"import-bvh {out.name}", unit="clip", file=sys.stderr)

    def finished(f: Path, result: tuple[dict[str, Any], np.ndarray | None, dict[str, np.ndarray]]) -> None:
        nonlocal n_failed
        row, resid, dirs = result
        rows[f] = row
        if resid is None:
            n_failed += 1
            if not batch:
                raise InputError(f, row["status"].removeprefix("failed: "))
        else:
            results.append((resid, dirs))
        emit(clip_line(row) if resid is not None else f"warning: {f}: {row['status']}")
        if bar is not None:
            bar.update(1)
        report()

    try:
        if cfg.workers == 1 or len(todo) <= 1:
            if cfg.threads:
                torch.set_num_threads(cfg.threads)
            for f in todo:
                finished(f, _fit_clip(f, targets[f], mapping, body_model, cfg.retarget))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(cfg.workers, len(todo)), mp_context=ctx,
                                     initializer=_init_worker, initargs=(mapping, body_model, cfg.retarget)) as pool:
                pending = {pool.submit(_worker_fit, str(f), str(targets[f])): f for f in todo}
                try:
                    while pending:
                        complete, _ = wait(pending, return_when=FIRST_COMPLETED)
                        for fut in complete:
                            finished(pending.pop(fut), fut.result())
                except BaseException:
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise
    finally:
        if bar is not None:
            bar.close()
        report()

    frames = sum(len(r) for r, _ in results)
    resid_mean = float(np.concatenate([r for r, _ in results]).mean()) if results else float("nan")
    dmean: dict[str, float] = {}
    for key in ["all", *CHAINS]:
        parts = [d[key] for _, d in results if key in d]
        if parts:
            dmean[key] = float(np.concatenate(parts).mean())
    n_skipped = sum(1 for r in rows.values() if str(r["status"]).startswith("skipped"))
    return ImportSummary(out, [rows[f] for f in files if f in rows], len(results), len(done), n_skipped,
                         n_failed, frames, resid_mean, dmean)


def _check_resume(config_path: Path, job: BvhImportJob, mapping: dict[str, Any]) -> None:
    """Refuse to resume an import made with other settings (:class:`SettingsDiffer`, naming the
    first that differ). Reads this version's ``config.yaml`` and the earlier layout (the mapping
    stored under ``mapping``)."""
    if not config_path.is_file():
        return
    try:
        old = yaml.safe_load(config_path.read_text()) or {}
    except yaml.YAMLError as e:
        raise InputError(config_path, f"cannot read the earlier import's settings ({e}); use overwrite=True") from None
    if not isinstance(old, dict):
        raise InputError(config_path, "cannot read the earlier import's settings (not a mapping); use overwrite=True")
    old = dict(old)
    old["mapping"] = old.get("_mapping", old.get("mapping"))  # the mapping's content, either layout
    new = {**config.to_dict(job), "mapping": mapping}
    new = yaml.safe_load(yaml.safe_dump(new, sort_keys=False))  # the same float spelling
    diff = [k for k in _RESUME_KEYS if old.get(k) != new.get(k)]
    if diff:
        detail = []
        for k in diff:
            o, n = old.get(k), new.get(k)
            if isinstance(o, dict) and isinstance(n, dict):
                sub = [s for s in sorted(set(o) | set(n)) if o.get(s) != n.get(s)]
                detail.append(", ".join(f"{k}.{s} ({o.get(s)!r} -> {n.get(s)!r})" for s in sub[:3]))
            else:
                detail.append(f"{k} ({o!r} -> {n!r})")
        raise SettingsDiffer(config_path, detail)
