"""The run directory of a training: its files, the per-epoch ``log.csv`` and its ``loss.png``.

``config.yaml`` (resolved config), ``log.csv`` (one row per epoch), ``loss.png`` (curves),
``last.pt`` (every epoch), ``best.pt`` (best validation metric), ``weights.pt`` (``best.pt``
exported without optimizer state) and ``nonfinite_batch.pt`` (only when a step produced NaN/inf);
see :mod:`smartmocap.train.loop`.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from smartmocap.errors import InputError

RUN_FILES = ("config.yaml", "log.csv", "loss.png", "last.pt", "best.pt", "weights.pt", "nonfinite_batch.pt")


def prepare_run_dir(out: str | Path, overwrite: bool, resume: bool) -> Path:
    """Create ``out``; refuse to clobber an earlier run unless ``overwrite`` (or resuming)."""
    out = Path(out)
    existing = [f for f in RUN_FILES if (out / f).exists()]
    if existing and not resume:
        if not overwrite:
            raise InputError(out, f"already holds a training run ({', '.join(existing)}); "
                             "train with overwrite to replace it, or resume from its last.pt to continue it")
        for f in existing:
            (out / f).unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out


def read_log(path: str | Path) -> list[dict[str, str]]:
    """The rows of a ``log.csv`` (empty when the file does not exist)."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def append_log(path: str | Path, columns: list[str], row: dict[str, Any]) -> None:
    """Append ``row`` to ``log.csv`` (the header with ``columns`` first when the file is new)."""
    path = Path(path)
    new = not path.is_file()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        if new:
            w.writeheader()
        w.writerow({k: ("" if row.get(k) is None else row[k]) for k in columns})


def plot_log(log_csv: str | Path, png: str | Path) -> None:
    """Loss curves (train total and terms, log scale) and validation errors per epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_log(log_csv)
    if not rows:
        return
    ep = [int(r["epoch"]) for r in rows]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for k in [c for c in rows[0] if c.startswith("train_")]:
        vals = [float(r[k]) if r[k] not in ("", None) else float("nan") for r in rows]
        if any(v > 0 for v in vals if math.isfinite(v)):
            a1.plot(ep, vals, label=k)
    a1.set_yscale("log")
    a1.set_xlabel("epoch")
    a1.set_title("training loss")
    a1.legend(fontsize=8)
    for k in [c for c in rows[0] if c.startswith("val_")]:
        pts = [(e, float(r[k])) for e, r in zip(ep, rows) if r[k] not in ("", None)]
        if pts:
            a2.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=k)
    a2.set_xlabel("epoch")
    a2.set_title("validation (encoder mean)")
    if a2.lines:
        a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
