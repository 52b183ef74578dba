"""Fit a sequence without the ``smartmocap`` entry point (same options as ``smartmocap fit``,
``--config``, ``--set KEY=VALUE`` and ``--help-config`` included).

    python scripts/fit.py SEQ --out DIR
    python scripts/fit.py SEQ --out DIR --config configs/fit/authors.yaml --cameras cam1,cam8
"""

from __future__ import annotations

import sys

from smartmocap.cli.main import main

if __name__ == "__main__":
    sys.exit(main(["fit", *sys.argv[1:]]))
