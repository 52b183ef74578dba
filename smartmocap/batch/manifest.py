"""A batch manifest: its entries, read and checked before any fitting starts (docs/BATCH.md).

:func:`load_manifest` reads a manifest (:func:`parse_manifest`: structure, paths, defaults
merged) and checks it (:func:`validate_manifest`): unknown keys, missing sequence folders,
duplicate output folders, config keys and values of every entry (each entry's
:class:`~smartmocap.fitting.config.FitConfig` is resolved by :func:`entry_config` exactly as its
process will fit it). Every problem is one :class:`InputError` naming the manifest and the entry.
:func:`resolved_manifest` is the manifest with every path absolute (itself a valid manifest).
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from smartmocap import config
from smartmocap.errors import InputError
from smartmocap.fitting.config import DEFAULT_CONFIG_FILE, FitConfig
from smartmocap.io.cameras_yaml import read_cameras_yaml

MANIFEST_KEYS = ("out_root", "defaults", "sequences")
"""Top-level keys of a manifest (keys starting with ``_`` are metadata and ignored)."""
DEFAULT_KEYS = ("config", "set", "device", "cameras", "frames")
"""Keys of ``defaults:``; each entry may override them."""
ENTRY_KEYS = ("sequence", "out", *DEFAULT_KEYS)
"""Keys of one ``sequences:`` entry."""
LOG_NAME = "fit.log"
"""Each entry's log (the fit's stdout and stderr) in its output folder."""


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


def entry_config(entry: BatchEntry) -> FitConfig:
    """The entry's :class:`FitConfig` (file < sequence, out, cameras, frames, device, no progress
    bars < ``set``), validated: what its process fits (``runner.task_config``)."""
    overrides = {"sequence": str(entry.sequence), "out": str(entry.out), "cameras": entry.cameras,
                 "frames": entry.frames, "device": entry.device, "progress": False}
    cfg = config.load(FitConfig, entry.config, overrides=overrides, sets=entry.sets)
    cfg.validate(entry.config)
    return cfg


def check_entry(entry: BatchEntry) -> None:
    """InputError (without the manifest) when the sequence folder, its cameras or the config are wrong."""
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
