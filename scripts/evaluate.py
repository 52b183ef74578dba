"""Evaluate fits without the ``smartmocap`` entry point (same options as ``smartmocap evaluate``,
``--config``, ``--set KEY=VALUE`` and ``--help-config`` included).

    python scripts/evaluate.py runs/phones scenes/phones
    python scripts/evaluate.py R/result.npz S/gt.npz --format csv --out metrics.csv
    python scripts/evaluate.py --batch runs/bench --format md
    python scripts/evaluate.py runs/phones               # no truth: residuals, jitter, foot skating
"""

from __future__ import annotations

import sys

from smartmocap.cli.main import main

if __name__ == "__main__":
    sys.exit(main(["evaluate", *sys.argv[1:]]))
