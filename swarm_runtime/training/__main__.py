"""``python -m swarm_runtime.training train ...`` (same as ``swarm train``)."""

import sys

from swarm_runtime.training.cli import main

sys.exit(main())
