"""``python -m smartmocap`` runs the ``smartmocap`` command."""

import sys

from smartmocap.cli.main import main

sys.exit(main())
