"""MAVLink 2 over TCP, with the surface of :class:`sitl_aircraft.link.Link`, and the one place that
opens a link from a URL (:func:`open_link`).

* ``tcp:HOST:PORT`` connects to a vehicle that serves MAVLink on TCP, as ArduPilot SITL does on
  5760, 5762 and 5763 and as stock ground stations connect (the ground station's side).
* ``tcpin:HOST:PORT`` listens and accepts any number of clients (the simulated vehicle's side,
  ``sitl-aircraft --protocol ardupilot --gcs tcpin:127.0.0.1:5760``): every frame sent goes to every
  client, frames from every client are received, so an operator's MAVProxy or a test's second
  pymavlink connection shares the vehicle with the planner, as on a MAVLink router.
* A TCP stream carries frames back to back: the parser keeps the bytes of a frame split between
  reads (unlike a UDP datagram, which holds whole frames).  Garbage is skipped and counted
  (``rx_bad``) by pymavlink's robust parser; the stream resynchronises on the next frame marker.
* ``dialect``: the pymavlink module that packs and parses (default the hale dialect; the ground
  station's standard link uses ``ardupilotmega``, which has WIND).  The same class also speaks UDP
  (``udpin:`` / ``udpout:``, one datagram parsed at a time) for a link that needs another
  dialect than :class:`~sitl_aircraft.link.Link`'s; a ``udpin`` link answers the first sender of a
  valid frame of ``peer_system`` whose HEARTBEAT is not a ground station's, and only that endpoint
  (frames from other endpoints: ``rx_dropped_foreign``).
* No signing and no peer binding (a TCP connection is one peer already); ``peer_system``, when
  given, drops frames of other systems (``rx_foreign``), as :class:`~sitl_aircraft.link.Link` does.
* A client whose connection is refused or lost: :class:`~sitl_aircraft.link.LinkError` when
  opening; later, the link tries to reconnect once per second of wall time (counted in
  ``reconnects``) and sends are dropped (``tx_errors``) meanwhile.
"""

from __future__ import annotations

import errno
import logging
import select
import socket
import time
from typing import Any, Iterable

from .dialect import hale
from .link import RCVBUF_BYTES, FrameHook, Link, LinkError, LinkStats, Received

log = logging.getLogger(__name__)

__all__ = ["TcpLink", "open_link", "parse_tcp_url"]

_READ = 65536


def parse_tcp_url(url: str) -> tuple[str, str, int]:
    """(kind, host, port) of ``tcp:HOST:PORT`` (kind ``"tcp"``, a client), ``tcpin:HOST:PORT``
    (kind ``"tcpin"``, a server), ``udpin:`` / ``udp:`` (kind ``"udpin"``) or ``udpout:``."""
    parts = url.split(":")
    if len(parts) == 3 and parts[0] == "udp":
        parts[0] = "udpin"
    if len(parts) != 3 or parts[0] not in ("tcp", "tcpin", "udpin", "udpout"):
        raise LinkError(
            errno.EINVAL,
            f"unsupported link URL {url!r}: use tcp:HOST:PORT, tcpin:HOST:PORT, udpin:HOST:PORT or udpout:HOST:PORT",
        )
    try:
        port = int(parts[2])
    except ValueError:
        raise LinkError(errno.EINVAL, f"bad port in link URL {url!r}") from None
    if not (0 <= port <= 65535) or (parts[0] in ("tcp", "udpout") and port == 0):
        raise LinkError(errno.EINVAL, f"port out of range in link URL {url!r}")
    return parts[0], parts[1] or ("0.0.0.0" if parts[0] in ("tcpin", "udpin") else "127.0.0.1"), port


class _Conn:
    """One TCP connection and its parser (frames may be split between reads)."""

    def __init__(
        self, sock: socket.socket, addr: tuple[str, int], source_system: int, source_component: int, dialect: Any = hale
    ) -> None:
        self.sock = sock
        self.addr = addr
        self.parser = dialect.MAVLink(None, source_system, source_component)
        self.parser.robust_parsing = True


class TcpLink:
    """MAVLink 2 over TCP (see the module docstring): ``send``, ``recv``, ``stats``, ``mav`` and
    ``close`` as :class:`~sitl_aircraft.link.Link`."""

    signing = False
    bound = None

    def __init__(
        self,
        url: str,
        *,
        source_system: int,
        source_component: int,
        on_frame: FrameHook | None = None,
        peer_system: int | None = None,
        connect_timeout_s: float = 5.0,
        dialect: Any = hale,
    ) -> None:
        self.kind, host, port = parse_tcp_url(url)
        self.dialect = dialect
        self.url = url
        self.on_frame = on_frame
        self.peer_system = peer_system
        self.stats = LinkStats()
        self.reconnects = 0
        self._ids = (source_system, source_component)
        self._addr = (host, port)
        self._conns: list[_Conn] = []
        self._server: socket.socket | None = None
        self._next_connect = 0.0
        self._closed = False
        self.mav = dialect.MAVLink(None, source_system, source_component)
        self.mav.robust_parsing = True
        self._udp: socket.socket | None = None
        self._udp_peer: tuple[str, int] | None = None
        if self.kind in ("udpin", "udpout"):
            u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                u.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
                if self.kind == "udpin":
                    u.bind(self._addr)
                else:
                    self._udp_peer = (socket.gethostbyname(host), port)
                    u.bind(("0.0.0.0", 0))
                u.setblocking(False)
            except OSError as exc:
                u.close()
                if exc.errno == errno.EADDRINUSE:
                    raise LinkError(
                        exc.errno, f"UDP port {port} ({host}) is already in use: another ground station listens there"
                    ) from None
                raise LinkError(exc.errno, f"cannot open {url}: {exc}") from exc
            self._udp = u
            self._udp_parser = dialect.MAVLink(None, source_system, source_component)
            self._udp_parser.robust_parsing = True
        elif self.kind == "tcpin":
            srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                srv.bind(self._addr)
                srv.listen(8)
                srv.setblocking(False)
            except OSError as exc:
                srv.close()
                if exc.errno == errno.EADDRINUSE:
                    raise LinkError(exc.errno, f"TCP port {port} ({host}) is already in use") from None
                raise LinkError(exc.errno, f"cannot listen on {url}: {exc}") from exc
            self._server = srv
        else:
            self._connect(connect_timeout_s, raise_errors=True)

    # -- connections ------------------------------------------------------------------------
    def _connect(self, timeout: float, raise_errors: bool = False) -> None:
        try:
            sock = socket.create_connection(self._addr, timeout=timeout)
        except OSError as exc:
            if raise_errors:
                raise LinkError(
                    exc.errno or errno.ECONNREFUSED, f"cannot connect to {self.url}: {exc.strerror or exc}"
                ) from None
            self._next_connect = time.monotonic() + 1.0
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._conns = [_Conn(sock, self._addr, *self._ids, self.dialect)]

    def _accept(self) -> None:
        while self._server is not None:
            try:
                sock, addr = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._conns.append(_Conn(sock, addr, *self._ids, self.dialect))
            log.info("TCP client %s:%d connected", *addr)

    def _drop(self, c: _Conn) -> None:
        try:
            c.sock.close()
        except OSError:
            pass
        if c in self._conns:
            self._conns.remove(c)
        log.info("TCP connection %s:%d closed", *c.addr)
        if self.kind == "tcp":
            self._next_connect = time.monotonic() + 1.0

    def _maybe_reconnect(self) -> None:
        if self.kind == "tcp" and not self._conns and not self._closed and time.monotonic() >= self._next_connect:
            self._connect(0.2)
            if self._conns:
                self.reconnects += 1

    # -- Link's surface ---------------------------------------------------------------------
    @property
    def peer(self) -> tuple[str, int] | None:
        if self._udp is not None:
            return self._udp_peer
        return self._conns[0].addr if self._conns else None

    @property
    def local_address(self) -> tuple[str, int]:
        if self._server is not None:
            return self._server.getsockname()
        return self._conns[0].sock.getsockname() if self._conns else ("", 0)

    @property
    def clients(self) -> int:
        """Connections open now."""
        return len(self._conns)

    @property
    def receive_buffer(self) -> int:
        return 1 << 20

    def pack(self, msg: Any) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(buf)

    def send(self, msg: Any) -> bytes:
        raw = self.pack(msg)
        self.send_raw(raw)
        return raw

    def send_raw(self, data: bytes, addr: tuple[str, int] | None = None) -> bool:
        """Send bytes to every connection (``addr``: to that one only); False if none took them."""
        if self._udp is not None:
            target = addr or self._udp_peer
            if target is None:
                return False
            try:
                self._udp.sendto(data, target)
            except OSError:
                self.stats.tx_errors += 1
                return False
            self.stats.tx_frames += 1
            self.stats.tx_bytes += len(data)
            if self.on_frame is not None:
                self.on_frame("tx", bytes(data), time.time())
            return True
        self._maybe_reconnect()
        if self._server is not None:
            self._accept()
        ok = False
        for c in list(self._conns):
            if addr is not None and c.addr != addr:
                continue
            try:
                c.sock.sendall(data)
                ok = True
            except BlockingIOError:
                self.stats.tx_errors += 1  # the peer does not read: drop, as UDP would
            except OSError:
                self.stats.tx_errors += 1
                self._drop(c)
        if ok:
            self.stats.tx_frames += 1
            self.stats.tx_bytes += len(data)
            if self.on_frame is not None:
                self.on_frame("tx", bytes(data), time.time())
        return ok

    def fileno(self) -> int:
        if self._udp is not None:
            return self._udp.fileno()
        if self._server is not None:
            return self._server.fileno()
        return self._conns[0].sock.fileno() if self._conns else -1

    def wait(self, timeout: float) -> bool:
        socks = [c.sock for c in self._conns] + [s for s in (self._server, self._udp) if s is not None]
        if not socks:
            time.sleep(max(0.0, min(timeout, 0.05)))
            return False
        try:
            r, _, _ = select.select(socks, [], [], max(0.0, timeout))
        except (InterruptedError, ValueError, OSError):
            return False
        return bool(r)

    def recv(self, timeout: float = 0.0, max_datagrams: int = 1000) -> list[Received]:
        """The frames of the bytes waiting (after waiting up to ``timeout`` s), at most about
        ``max_datagrams`` reads."""
        out: list[Received] = []
        if self._closed:
            return out
        self._maybe_reconnect()
        if self._server is not None:
            self._accept()
        if timeout > 0.0 and not self.wait(timeout):
            return out
        if self._server is not None:
            self._accept()
        if self._udp is not None:
            self._recv_udp(max_datagrams, out)
        for c in list(self._conns):
            for _ in range(max(1, max_datagrams // 10)):
                try:
                    data = c.sock.recv(_READ)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    self._drop(c)
                    break
                if not data:
                    self._drop(c)
                    break
                self._bytes(c, data, out)
        return out

    def _recv_udp(self, max_datagrams: int, out: list[Received]) -> None:
        assert self._udp is not None
        for _ in range(max_datagrams):
            try:
                data, addr = self._udp.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno in (errno.ECONNREFUSED, errno.ENETUNREACH, errno.EHOSTUNREACH):
                    continue
                raise
            addr = (addr[0], addr[1])
            if self.kind == "udpin" and self._udp_peer is not None and addr != self._udp_peer:
                self.stats.rx_dropped_foreign += 1
                self.stats.last_foreign = addr
                continue
            p = self._udp_parser
            p.buf = bytearray()
            p.buf_index = 0
            p.expected_length = self.dialect.HEADER_LEN_V1 + 2
            n0 = len(out)
            self._parse(p, data, addr, out)
            if p.buf_len() > 0:
                self.stats.rx_bad += 1
            if self.kind == "udpin" and self._udp_peer is None:
                for r in out[n0:]:
                    m = r.msg
                    if m.get_msgId() == self.dialect.MAVLINK_MSG_ID_HEARTBEAT and m.type != self.dialect.MAV_TYPE_GCS:
                        self._udp_peer = addr
                        break
                else:
                    self.stats.rx_before_bind += len(out) - n0
                    del out[n0:]

    def _bytes(self, c: _Conn, data: bytes, out: list[Received]) -> None:
        self._parse(c.parser, data, c.addr, out)

    def _parse(self, parser: Any, data: bytes, addr: tuple[str, int], out: list[Received]) -> None:
        st = self.stats
        st.rx_datagrams += 1
        st.rx_bytes += len(data)
        now = time.time()
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception as exc:  # noqa: BLE001 (pymavlink raises several kinds on garbage): drop the bytes, count them
            st.rx_bad += 1
            st.bad_reasons[f"parser: {type(exc).__name__}"] = st.bad_reasons.get(f"parser: {type(exc).__name__}", 0) + 1
            parser.buf = bytearray()
            parser.buf_index = 0
            return
        for m in msgs:
            mid = m.get_msgId()
            if mid == self.dialect.MAVLINK_MSG_ID_BAD_DATA:
                st.rx_bad += 1
                st.bad_reasons["bad data"] = st.bad_reasons.get("bad data", 0) + 1
                continue
            if mid == self.dialect.MAVLINK_MSG_ID_UNKNOWN:
                st.rx_unknown += 1
                continue
            if self.peer_system is not None and m.get_srcSystem() != self.peer_system:
                st.rx_foreign += 1
                continue
            raw = bytes(m.get_msgbuf())
            st.rx_frames += 1
            out.append(Received(m, raw, addr, now, False))
            if self.on_frame is not None:
                self.on_frame("rx", raw, now)

    def close(self) -> None:
        self._closed = True
        for c in list(self._conns):
            try:
                c.sock.close()
            except OSError:
                pass
        self._conns = []
        if self._server is not None:
            self._server.close()
            self._server = None
        if self._udp is not None:
            self._udp.close()

    def __enter__(self) -> "TcpLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_link(
    url: str,
    *,
    source_system: int,
    source_component: int,
    signing_key: bytes | None = None,
    on_frame: FrameHook | None = None,
    peer_system: int | None = None,
    decode_ids: Iterable[int] | None = None,
    bind_on_heartbeat: bool = False,
    dialect: Any = None,
) -> Link | TcpLink:
    """The link of ``url``: :class:`TcpLink` for ``tcp:`` / ``tcpin:`` or another ``dialect`` than
    the hale one (no signing: refused with a key), else :class:`~sitl_aircraft.link.Link` (UDP)."""
    if url.split(":", 1)[0] in ("tcp", "tcpin") or (dialect is not None and dialect is not hale):
        if signing_key is not None:
            raise LinkError(errno.EINVAL, f"MAVLink signing is not supported on this link ({url}): give no key")
        return TcpLink(
            url,
            source_system=source_system,
            source_component=source_component,
            on_frame=on_frame,
            peer_system=peer_system,
            dialect=dialect or hale,
        )
    return Link(
        url,
        source_system=source_system,
        source_component=source_component,
        signing_key=signing_key,
        on_frame=on_frame,
        peer_system=peer_system,
        decode_ids=decode_ids,
        bind_on_heartbeat=bind_on_heartbeat,
    )
