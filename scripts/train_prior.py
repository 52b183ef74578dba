"""Train a prior without the ``smartmocap`` entry point (same options as ``smartmocap train-prior``,
``--config``, ``--set KEY=VALUE`` and ``--help-config`` included).

    python scripts/train_prior.py --config configs/prior/cpu.yaml --data data/bandai_processed
    python scripts/train_prior.py --config configs/prior/cpu.yaml --data D --set kl_max=0.01 --set log_every=20
    torchrun --nproc_per_node 4 scripts/train_prior.py --config configs/prior/paper.yaml --data D --device cuda
"""

from __future__ import annotations

import sys

from smartmocap.cli.main import main

if __name__ == "__main__":
    sys.exit(main(["train-prior", *sys.argv[1:]]))
