"""Stop requests from signal handlers, safely.

A Python signal handler runs in the main thread between two bytecodes, also in the middle of
another call -- of itself, when signals come faster than it returns (a ground station that dies
sends SIGTERM to its children; a terminal's Ctrl-C may repeat within microseconds).  A handler
that takes a lock (``threading.Event.set`` takes its condition's) can then wait for ever on the
lock the interrupted call holds.  :class:`StopFlag`'s handler only assigns a bool: re-entrant,
no lock, nothing to wait for; the loop that owns the flag reads it (``is_set``) at its next step.
"""

from __future__ import annotations

import signal
from types import FrameType

__all__ = ["StopFlag"]


class StopFlag:
    """A stop request: :meth:`set` (or :meth:`handler`, a signal handler) only assigns a bool,
    :meth:`is_set` reads it.  Stands in for a ``threading.Event`` where only ``set`` and
    ``is_set`` are used (a loop polls it; nobody waits on it)."""

    __slots__ = ("_set", "signum")

    def __init__(self) -> None:
        self._set = False
        self.signum: int | None = None  # the first signal that set it, if one did

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set

    def handler(self, signum: int, frame: FrameType | None) -> None:
        """The signal handler: sets the flag, nothing else (safe however often it nests)."""
        if self.signum is None:
            self.signum = signum
        self._set = True

    def install(self, *signums: signal.Signals) -> None:
        """Make :meth:`handler` the handler of ``signums`` (main thread only, as ``signal.signal``)."""
        for s in signums:
            signal.signal(s, self.handler)
