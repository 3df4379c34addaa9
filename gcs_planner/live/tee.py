"""A bounded, dropping hand-off from the recorder to a live output.

The recorder calls the tee under its lock for every message it writes
(:meth:`gcs_planner.log.writer.Recorder.add_tee`); the tee only puts the message on a bounded
queue and returns.  A worker thread of its own hands the messages to the output (a WebSocket
server, a viewer).  When the queue is full (the output is slow or gone) the message is dropped
and counted: the run is never slowed or stopped by a viewer.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["LiveTee", "Message"]

#: One message as the recorder wrote it: (topic, schema, channel metadata or None, JSON bytes,
#: log time [ns since the UNIX epoch], publish time [ns since the UNIX epoch]).
Message = tuple[str, Any, "Mapping[str, str] | None", bytes, int, int]

_STOP = object()


class LiveTee:
    """Queue of at most ``maxsize`` messages and a daemon worker handing them to ``deliver``.

    Args:
        name: the output's name (thread name, reports).
        deliver: called on the worker thread with each :data:`Message`; an exception it raises
            counts the message as failed and the worker goes on.
        maxsize: messages the queue holds; more are dropped (counted in :attr:`dropped`).

    Attributes (counters, messages): ``queued`` (accepted), ``dropped`` (queue full),
    ``delivered``, ``failed`` (``deliver`` raised).
    """

    def __init__(self, name: str, deliver: Callable[[Message], None], maxsize: int = 4096) -> None:
        if not isinstance(maxsize, int) or maxsize < 1:
            raise ValueError(f"maxsize must be an int >= 1, got {maxsize!r}")
        self.name = name
        self._deliver = deliver
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=maxsize)
        self.queued = 0
        self.dropped = 0
        self.delivered = 0
        self.failed = 0
        self.last_error: str | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"live-{name}", daemon=True)
        self._thread.start()

    def __call__(
        self, topic: str, schema: Any, metadata: Mapping[str, str] | None, data: bytes, log_ns: int, pub_ns: int
    ) -> None:
        """The recorder's tee (:meth:`~gcs_planner.log.writer.Recorder.add_tee`): never blocks."""
        if self._closed:
            return
        try:
            self._queue.put_nowait((topic, schema, metadata, data, log_ns, pub_ns))
            self.queued += 1
        except queue.Full:
            self.dropped += 1

    def submit(self, job: Callable[[], None]) -> bool:
        """Run ``job`` on the worker thread in turn with the messages (e.g. a re-send to a client
        that just subscribed); False if the queue was full (dropped, counted)."""
        try:
            self._queue.put_nowait(job)
            return True
        except queue.Full:
            self.dropped += 1
            return False

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            try:
                if callable(item):
                    item()
                else:
                    self._deliver(item)
                    self.delivered += 1
            except Exception as exc:  # noqa: BLE001 - a failing output must not kill the worker
                self.failed += 1
                self.last_error = f"{type(exc).__name__}: {exc}"

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop accepting, let the worker deliver what is queued for at most ``timeout_s`` [s]
        (what is left then is counted as dropped), and stop it."""
        if self._closed:
            return
        self._closed = True
        try:
            self._queue.put(_STOP, timeout=timeout_s)
        except queue.Full:
            pass
        self._thread.join(timeout_s)
        if self._thread.is_alive():  # the output is stuck: what it did not take is dropped
            self.dropped += self._queue.qsize()

    def pending(self) -> int:
        """Messages queued, not yet delivered."""
        return self._queue.qsize()

    def stats(self) -> dict[str, int]:
        """The counters (messages)."""
        return {"queued": self.queued, "dropped": self.dropped, "delivered": self.delivered, "failed": self.failed}
