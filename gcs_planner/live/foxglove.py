"""``--live foxglove[:[HOST:]PORT]``: the run's channels on a Foxglove WebSocket server.

The server is the ``foxglove-sdk`` one (:func:`foxglove.start_server`, its own
:class:`foxglove.Context`, so nothing else in the process publishes on it).  It is fed by a
tee at the recorder (:meth:`gcs_planner.log.writer.Recorder.add_tee`): every message written
to the MCAP goes to the server too, on a channel of the same topic, message encoding, schema
name, schema and metadata, with the same bytes and log time, so live and recorded never
differ.  Channels are advertised as the recorder registers them.

Every channel is latched: a client that subscribes to a channel gets its latest message at
once, sent to that client only, so one that connects late has the run's ``/config``, the
vehicle's ``/params``, the station, the last plan and forecast without waiting for the next
(and a channel's first message, written before anyone could subscribe to it, is not lost).

Nothing here can slow the run: the tee queues (bounded, :class:`~gcs_planner.live.tee.LiveTee`)
and a worker thread logs to the SDK, whose server keeps a bounded backlog per client and drops
a slow client's oldest messages (``message_backlog_size``).  The SDK does not count what it
drops for a client; it says so in a log record ("outbox for client ADDR full", logger
``foxglove.websocket.connected_client.send_lossy``, throttled).  :class:`FoxgloveLive` listens
for that record and reports each client that fell behind (:meth:`FoxgloveLive.stats`,
``lagging_clients``: its address, when it first fell behind and how many such notices came)
with the messages offered to each client on its subscribed channels, so a run's summary says
which viewer lost messages even though no one can say how many.  The SDK speaks the
``foxglove.sdk.v1`` WebSocket subprotocol (Foxglove's app and Lichtblick connect to
``ws://127.0.0.1:PORT``).
"""

from __future__ import annotations

import ipaddress
import logging
import re
import threading
import time
from collections.abc import Mapping
from typing import Any, Final

from gcs_planner.errors import InputError
from gcs_planner.live.tee import LiveTee, Message

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "LATCHED_TOPICS", "FoxgloveLive", "LiveError", "parse_foxglove_spec"]

log = logging.getLogger(__name__)

#: Foxglove's default WebSocket port.
DEFAULT_PORT: Final = 8765
#: The server listens on loopback only unless another address is given.
DEFAULT_HOST: Final = "127.0.0.1"
#: Topics written once (or seldom) whose latest message a late client must get; every channel
#: is latched the same way (module docstring), these are the ones that matter most.
LATCHED_TOPICS: Final = frozenset({"/config", "/params", "/summary", "/map/station", "/versions"})
#: Wall time between a client's subscription and the latched message sent to it [s].
RESEND_DELAY_S: Final = 0.05
#: The WebSocket subprotocol of the SDK's server.
SUBPROTOCOL: Final = "foxglove.sdk.v1"
#: Wall time the server is given to stop at the end of a run, s (:meth:`FoxgloveLive.close`).
STOP_WAIT_S: Final = 2.0
#: The SDK's logger for a client whose backlog is full (its oldest messages dropped).
LOSSY_LOGGER: Final = "foxglove.websocket.connected_client.send_lossy"
_FULL = re.compile(r"outbox for client (\S+) full")


class _LagWatch(logging.Handler):
    """Collects the SDK's "outbox for client ADDR full" records (module docstring)."""

    def __init__(self) -> None:
        super().__init__(level=logging.DEBUG)
        self.lagging: dict[str, dict[str, Any]] = {}  # client address -> first wall time, notices

    def emit(self, record: logging.LogRecord) -> None:
        try:
            m = _FULL.search(record.getMessage())
        except Exception:  # noqa: BLE001 - a record we cannot read is not ours
            return
        if m:
            first = self.lagging.setdefault(m.group(1), {"client": m.group(1), "since_wall": time.time(), "notices": 0})
            first["notices"] += 1


class LiveError(InputError, RuntimeError):
    """A live output could not start (bad spec, busy port, no viewer); one line."""


def parse_foxglove_spec(rest: str | None) -> tuple[str, int]:
    """``PORT`` or ``HOST:PORT`` (the part after ``foxglove:``; None: the defaults) -> (host, port).

    Raises:
        LiveError: a port that is not 0-65535 or a host that is not an IP address.
    """
    if not rest:
        return DEFAULT_HOST, DEFAULT_PORT
    host, _, port_s = rest.rpartition(":")
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_s)
        if not 0 <= port <= 65535:
            raise ValueError
    except ValueError:
        raise LiveError(f"--live foxglove:{rest}: the port must be a number 0-65535 (foxglove[:[HOST:]PORT])") from None
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise LiveError(f"--live foxglove:{rest}: {host!r} is not an IP address (127.0.0.1 by default)") from None
    return host, port


def _is_loopback(host: str) -> bool:
    return ipaddress.ip_address(host).is_loopback


class FoxgloveLive:
    """A Foxglove WebSocket server fed from the recorder.

    Args:
        host: address to listen on (loopback by default; another one is warned about).
        port: TCP port (0: any free one, :attr:`port` tells which).
        queue_size: messages the tee holds before dropping [messages].
        backlog: messages the server buffers per client before dropping its oldest [messages].

    Raises:
        LiveError: the server could not listen (the port is in use, the address is not this
            machine's).
    """

    name = "foxglove"

    def __init__(
        self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *, queue_size: int = 4096, backlog: int = 1024
    ) -> None:
        import foxglove
        from foxglove.websocket import ServerListener

        if not _is_loopback(host):
            log.warning(
                "--live foxglove: listening on %s, not only on this machine: anyone who can reach it sees the run", host
            )
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self._latched: dict[str, tuple[bytes, int]] = {}  # topic -> (data, log_ns) of its latest message
        self._lock = threading.Lock()
        self.subscriptions = 0
        self.resent = 0
        self._subscribed: dict[int, set[str]] = {}  # client id -> the topics it takes
        self._offered: dict[int, int] = {}  # client id -> messages logged on its topics
        self._lag = _LagWatch()
        self._lag_logger = logging.getLogger(LOSSY_LOGGER)
        self._lag_logger.addHandler(self._lag)
        if self._lag_logger.getEffectiveLevel() > logging.INFO:  # its records are INFO: let them reach the watch
            self._lag_logger.setLevel(logging.INFO)
            self._lag_logger.propagate = False  # and not a user's console that asked for warnings only
        owner = self

        class _Listener(ServerListener):
            def on_subscribe(self, client: Any, channel: Any) -> None:  # noqa: D102 - SDK callback (its thread)
                owner.subscriptions += 1
                topic, client_id = channel.topic, client.id
                with owner._lock:
                    owner._subscribed.setdefault(client_id, set()).add(topic)
                    owner._offered.setdefault(client_id, 0)
                # a little later: the SDK may call this before the client's subscription takes
                # messages (foxglove/foxglove-sdk#533), and a message logged then is lost
                timer = threading.Timer(
                    RESEND_DELAY_S, owner.tee.submit, args=(lambda: owner._resend(topic, client_id),)
                )
                timer.daemon = True
                timer.start()

            def on_unsubscribe(self, client: Any, channel: Any) -> None:  # noqa: D102 - SDK callback (its thread)
                with owner._lock:
                    owner._subscribed.get(client.id, set()).discard(channel.topic)

        self.tee = LiveTee("foxglove", self._deliver, maxsize=queue_size)
        try:
            self._server = foxglove.start_server(
                name="hale-gcs",
                host=host,
                port=port,
                context=self._context,
                server_listener=_Listener(),
                message_backlog_size=backlog,
            )
        except Exception as exc:  # the SDK raises RuntimeError("FoxgloveError: Failed to bind port: ...")
            self.tee.close()
            text = str(exc).removeprefix("FoxgloveError: ")
            raise LiveError(f"--live foxglove: cannot listen on {host}:{port}: {text}") from None
        self.host = host
        self.port = int(self._server.port)

    @property
    def url(self) -> str:
        """The WebSocket address clients connect to."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def _channel(self, topic: str, schema: Any, metadata: Mapping[str, str] | None) -> Any:
        ch = self._channels.get(topic)
        if ch is None:
            fg = self._foxglove
            ch = fg.Channel(
                topic,
                message_encoding="json",
                schema=fg.Schema(name=schema.name, encoding="jsonschema", data=schema.encoded()),
                metadata=dict(metadata or {}),
                context=self._context,
            )
            self._channels[topic] = ch
        return ch

    def _deliver(self, msg: Message) -> None:
        topic, schema, metadata, data, log_ns, _pub_ns = msg
        ch = self._channel(topic, schema, metadata)
        with self._lock:
            self._latched[topic] = (data, log_ns)
            for client_id, topics in self._subscribed.items():
                if topic in topics:
                    self._offered[client_id] += 1
        ch.log(data, log_time=log_ns)

    def _resend(self, topic: str, client_id: int) -> None:
        with self._lock:
            got = self._latched.get(topic)
        ch = self._channels.get(topic)
        if got is not None and ch is not None:
            ch.log(got[0], log_time=got[1], sink_id=client_id)
            self.resent += 1

    @property
    def topics(self) -> list[str]:
        """The topics advertised so far."""
        return sorted(self._channels)

    def stats(self) -> dict[str, Any]:
        """What the output did: the tee's counters (messages), the server's address, the clients
        (``offered``: messages logged on the channels each subscribed to) and the clients that
        fell behind (``lagging_clients``, module docstring)."""
        with self._lock:
            offered = [{"client_id": c, "offered": n} for c, n in sorted(self._offered.items())]
        return {
            **self.tee.stats(),
            "url": self.url,
            "subscriptions": self.subscriptions,
            "resent": self.resent,
            "clients": offered,
            "lagging_clients": [dict(v) for v in self._lag.lagging.values()],
        }

    #: Wall time the server stays up after the run's last message [s], so that a client
    #: subscribing to a channel advertised at the very end (the summary) still gets it.
    linger_s: float = 0.5

    def close(self) -> None:
        """Deliver what is queued (at most 2 s), stay up :attr:`linger_s` for the subscriptions
        still arriving, then stop the server (after the run: it costs the run nothing)."""
        deadline = time.monotonic() + 2.0
        while self.tee.pending() and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(self.linger_s)
        self.tee.close()
        # the SDK's stop waits for its clients' connections to close, and one that stopped
        # reading with megabytes unread can hold it for most of a minute: stop it beside the run,
        # waiting at most STOP_WAIT_S, so a stuck viewer never delays the run's end
        stopper = threading.Thread(target=self._stop_server, name="foxglove-stop", daemon=True)
        stopper.start()
        stopper.join(STOP_WAIT_S)
        if stopper.is_alive():
            log.warning(
                "--live foxglove: a viewer that stopped reading holds the server's stop; not waiting for it (%.0f s)",
                STOP_WAIT_S,
            )
        self._lag_logger.removeHandler(self._lag)

    def _stop_server(self) -> None:
        try:
            self._server.stop()
        except Exception:  # noqa: BLE001 - the SDK's own failure to stop: nothing left to do with it
            pass
