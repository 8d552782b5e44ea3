"""Process-wide set-up of the runtime's processes: one BLAS thread, malloc tuning, and
noticing that the launcher that started us is gone.

**BLAS threads.** Agents are one process per drone; multi-threaded BLAS across many
processes on few cores was measured 3x slower (16-drone PGO solve: 16 ms single-threaded
vs 51 ms with default threads on 2 cores). :func:`one_blas_thread` sets the variables in
an environment; the entry points call it before numpy is imported, and the launcher
passes it to its children.

**malloc.** An agent's frame allocates many short-lived arrays of 100 kB to 2 MB (the PGO's
Jacobians: 443 x 96 float64 is 340 kB at 16 drones). Above glibc's mmap threshold
(128 kB until it adapts) each one is a fresh mmap, and every page of it faults on first
touch, then goes back to the kernel on free. Raising the mmap and trim thresholds keeps
them in the heap, where freed blocks are reused without faults. Measured
(docs/performance.md): the 16-drone PGO solve 5.9 -> 4.6 ms standalone, one agent's
16-drone frame 10.7 -> 9.9 ms median, side by side.

Only glibc has ``mallopt``; elsewhere (macOS, musl) :func:`tune_allocator` does nothing.

**Supervision.** The launcher starts its children in their own sessions (so a terminal's
Ctrl-C reaches only the launcher, which then shuts them down in order). If the launcher
itself is killed (SIGKILL), nobody would stop them: each child therefore watches the PID
it was given in ``SWARM_PARENT_PID`` and exits once it is no longer its parent.
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading
from collections.abc import Callable, MutableMapping
from types import FrameType

M_TRIM_THRESHOLD = -1  # glibc's malloc.h
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 16 << 20  # arrays up to 16 MiB come from the heap
TRIM_THRESHOLD_BYTES = 64 << 20  # keep up to 64 MiB of freed heap for reuse
_ENV = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")  # glibc's own knobs
BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread(env: MutableMapping[str, str] | None = None) -> MutableMapping[str, str]:
    """Ask for one BLAS thread in ``env`` (default ``os.environ``) where the user did not
    choose; returns ``env``. In this process it takes effect only before numpy is
    imported: entry points call it first."""
    target = os.environ if env is None else env
    for var in BLAS_THREAD_VARS:
        target.setdefault(var, "1")
    return target


def tune_allocator(
    mmap_threshold: int = MMAP_THRESHOLD_BYTES, trim_threshold: int = TRIM_THRESHOLD_BYTES
) -> bool:
    """Set glibc's mmap and trim thresholds [bytes] for this process; True if both took.

    Does nothing (False) off Linux, without glibc, or when the user set glibc's own
    environment variables (they win).
    """
    if not sys.platform.startswith("linux") or any(v in os.environ for v in _ENV):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    ok_mmap = mallopt(M_MMAP_THRESHOLD, int(mmap_threshold)) == 1
    ok_trim = mallopt(M_TRIM_THRESHOLD, int(trim_threshold)) == 1
    return ok_mmap and ok_trim


PARENT_ENV = "SWARM_PARENT_PID"


class ParentWatch:
    """``gone()`` is True once the process named by SWARM_PARENT_PID stopped being our parent."""

    def __init__(self) -> None:
        value = os.environ.get(PARENT_ENV, "")
        self.pid = int(value) if value.isdigit() else None

    def gone(self) -> bool:
        return self.pid is not None and os.getppid() != self.pid


def stop_on_signal(stop: threading.Event) -> Callable[[int, FrameType | None], None]:
    """A signal handler that only sets ``stop``: the loop that checks it stops cleanly (an
    exception raised at an arbitrary bytecode can leave the inbox queue's lock held, and
    Zenoh's callback threads then block on it, so undeclaring the subscribers hangs; seen
    in CI: a launcher outlived a SIGINT by 15-30 s)."""

    def handler(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    return handler
