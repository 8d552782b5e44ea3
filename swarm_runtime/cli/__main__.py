"""``python -m swarm_runtime.cli``: the ``swarm`` command (the launcher starts its world
and feeder processes this way)."""

import sys

from swarm_runtime.cli import main

sys.exit(main())
