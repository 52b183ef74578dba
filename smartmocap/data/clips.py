"""The clip files of a training run: listing the clip folders and oversampling clips.

:func:`find_clips` lists the processed clips (AMASS-layout ``.npz``) of one or more folders for
the trainings (priors, regressor) and the benchmarks; :func:`oversample` repeats the training
clips of a small data set mixed into a large one. The train/validation/test split of the listed
clips is :func:`smartmocap.data.windows.assign_splits`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from smartmocap.data import amass
from smartmocap.data.windows import matches
from smartmocap.errors import InputError


def find_clips(data: str | Path | Sequence[str | Path]) -> list[Path]:
    """Sorted clip files under the folder(s) ``data`` (:func:`smartmocap.data.amass.find_clips`);
    raises :class:`InputError` when a folder is missing or holds none, or two clips share a name
    (splits are by file stem)."""
    roots = [data] if isinstance(data, (str, Path)) else list(data)
    roots = [r for r in roots if str(r)]
    if not roots:
        raise InputError(None, "no training data given (config field 'data': folder(s) of processed .npz clips)")
    paths: list[Path] = []
    for r in roots:
        root = Path(r)
        if not root.is_dir():
            raise InputError(root, "data folder not found")
        found = amass.find_clips(root)
        if not found:
            raise InputError(root, "no .npz clips in the data folder")
        paths += found
    stems: dict[str, Path] = {}
    for p in paths:
        if p.stem in stems and stems[p.stem] != p:
            raise InputError(p, f"clip name also used by {stems[p.stem]} (splits go by file name)")
        stems[p.stem] = p
    return sorted(paths)


def oversample(paths: Sequence[Path], factors: dict[str, int]) -> list[Path]:
    """Each training clip repeated ``factors[pattern]`` times when its stem matches ``pattern``
    (the first matching pattern counts; others once), so a small data set mixed into a large one
    is seen as often as wanted. A repeated clip draws its own random windows."""
    out: list[Path] = []
    for p in paths:
        k = next((int(f) for pat, f in factors.items() if matches(p, [pat])), 1)
        out += [Path(p)] * k
    return out
