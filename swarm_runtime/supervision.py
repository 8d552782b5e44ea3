"""Child-side supervision: notice when the launcher that started us is gone.

The launcher starts its children in their own sessions (so a terminal's Ctrl-C reaches
only the launcher, which then shuts them down in order). If the launcher itself is killed
(SIGKILL), nobody would stop them: each child therefore watches the PID it was given in
``SWARM_PARENT_PID`` and exits once it is no longer its parent.
"""

from __future__ import annotations

import os

PARENT_ENV = "SWARM_PARENT_PID"


class ParentWatch:
    """``gone()`` is True once the process named by SWARM_PARENT_PID stopped being our parent."""

    def __init__(self) -> None:
        value = os.environ.get(PARENT_ENV, "")
        self.pid = int(value) if value.isdigit() else None

    def gone(self) -> bool:
        return self.pid is not None and os.getppid() != self.pid
