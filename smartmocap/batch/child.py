"""One batch entry's process: ``python -m smartmocap.batch.child CONFIG.yaml``.

Loads the resolved :class:`~smartmocap.fitting.config.FitConfig` that the runner wrote
(``runner.write_task_config``) and fits it (:func:`smartmocap.fitting.fit.fit`), as
``smartmocap fit`` does for one sequence: on bad input one ``error: ...`` line on stderr and exit
status 2 (what the batch's failure list quotes), 130 when interrupted, 0 after a finished fit.
"""

from __future__ import annotations

import sys
from pathlib import Path

from smartmocap import config
from smartmocap.errors import run_reporting_errors
from smartmocap.fitting.config import FitConfig
from smartmocap.fitting.fit import fit


def fit_task(path: str | Path) -> Path:
    """Fit the config file ``path`` (validated first) -> the output folder."""
    cfg = config.load(FitConfig, path)
    cfg.validate(path)
    return fit(cfg)


def _fit_and_report(path: str) -> int:
    out = fit_task(path)
    print(f"wrote {out / 'result.npz'} (stages: {out / 'stages'}, summary: {out / 'summary.json'})")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if len(argv) != 1:
        print("usage: python -m smartmocap.batch.child CONFIG.yaml", file=sys.stderr)
        return 2
    return run_reporting_errors(lambda: _fit_and_report(argv[0]))


if __name__ == "__main__":
    sys.exit(main())
