"""Child processes of the ground station (the rehearsal's vehicle, the NMPC solver) end with it,
also when it is killed."""

from __future__ import annotations

import os
import signal
import sys

__all__ = ["die_with_parent"]


def die_with_parent(parent_pid: int | None = None) -> None:
    """In a child process (Linux): get SIGTERM when the parent dies, so a killed ground station
    leaves no vehicle or worker behind.  Elsewhere a no-op.  Used as ``preexec_fn`` of a
    subprocess and as the initializer of a process pool; a pool worker's initializer runs after
    its start-up, so with ``parent_pid`` it also ends at once if that parent is already gone."""
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if parent_pid is not None and os.getppid() != parent_pid:
            os.kill(os.getpid(), signal.SIGTERM)
