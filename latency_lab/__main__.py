"""``python -m latency_lab`` runs the same CLI as the ``latency-lab`` console script."""

import sys

from latency_lab.cli import main

sys.exit(main())
