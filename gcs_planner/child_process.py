"""Child processes of the ground station (the rehearsal's vehicle, the NMPC solver, the forecast worker) end
with it, also when it is killed."""

from __future__ import annotations

import os
import signal
import sys

__all__ = ["die_with_parent", "background_worker", "BACKGROUND_NICE"]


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


#: How much lower a background worker's CPU priority is (``nice``): the forecasts give way to
#: the solver, the link and the vehicle when the cores are short.
BACKGROUND_NICE = 10


def background_worker(parent_pid: int | None = None) -> None:
    """The initializer of a background worker process: :func:`die_with_parent`, Ctrl-C
    ignored (it reaches the whole process group; the parent ends the run and then the worker),
    and a lower CPU priority (:data:`BACKGROUND_NICE`; where the system refuses it, as before)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent_pid)
    try:
        os.nice(BACKGROUND_NICE)
    except OSError:
        pass
