"""A thin MAVLink 2 over UDP transport, the same for the vehicle and the ground station.

* URLs in pymavlink syntax: ``udpout:HOST:PORT`` (send to HOST:PORT, replies come back to our
  ephemeral port), ``udpin:HOST:PORT`` (listen on HOST:PORT, answer the last peer that sent a
  valid frame), ``udp:HOST:PORT`` (same as ``udpin``, as in mavutil).  With ``peer_system``
  only frames from that MAVLink system are returned (and may become the peer); others are
  counted in ``rx_foreign`` and dropped, so a stray sender cannot take the link over.
* Packing and parsing use the generated dialect's ``MAVLink`` class directly
  (:mod:`sitl_aircraft.dialect.hale`), never mavutil's global dialect machinery.
* Every datagram is parsed on its own (a frame never spans datagrams): a truncated frame is
  dropped with the datagram, so garbage cannot desynchronise the parser.  Bad prefixes, bad
  CRCs, bad lengths, unknown message ids and bad signatures are counted in :class:`LinkStats`,
  never raised.
* Raw bytes: :meth:`Link.send` returns the frame it sent, each :class:`Received` carries the
  frame it was decoded from, and an optional ``on_frame(direction, raw, wall_time)`` callback
  sees every frame in both directions (the ground station's recorder).
* ``decode_ids`` (a receiver that needs only some messages, like the ground station): frames
  of other ids are handed to ``on_frame`` as received, without decoding or CRC check (still
  recorded; not returned).  With signing, only once their signature has verified.
* Signing (MAVLink 2, 32-byte key): with ``signing_key`` every outgoing frame is signed (link
  id, 48-bit timestamp in 10 us units since 2015-01-01, starting from the wall clock and
  strictly increasing); incoming frames must carry a valid signature except the message ids in
  ``unsigned_ok`` (default: RADIO_STATUS, as the MAVLink spec suggests).  Rejected frames are
  counted (``rx_unsigned``, ``rx_bad_signature``) and not returned.  The signature is checked
  before the stream's timestamp is looked at or stored (:class:`_VerifyingMAVLink`):
  pymavlink's own ``check_signature`` stores the timestamp first, so one forged frame with a
  timestamp near 2^48 would lock the real, correctly signed peer out.
* Peer binding (``bind_on_heartbeat``, the ground station): the link binds to the endpoint
  (address, port) and the sysid/compid of the first valid (with signing: correctly signed)
  HEARTBEAT of ``peer_system`` whose type is not GCS.  Before that only such a heartbeat gets
  through (``rx_before_bind``); after it every frame from another endpoint or another
  sysid/compid is dropped before parsing or recording (``rx_dropped_foreign``) and replies go
  to the bound endpoint only, never to the last sender.  With signing, a correctly signed
  HEARTBEAT of the bound sysid/compid from a new endpoint (the vehicle restarted on a new
  port) moves the binding (``rebinds``); without signing the binding never moves.
* Early drop (``bind_on_heartbeat``): a flood must not cost the bound peer's frames, so every
  datagram is screened from its first bytes before the parser sees it (:meth:`Link._screen`,
  about a microsecond): once bound, a datagram from another endpoint is dropped unless it is a
  HEARTBEAT of the bound sysid/compid whose SHA-256 signature verifies (a restarted vehicle,
  signing only); before the binding, unless it is a HEARTBEAT of ``peer_system`` (with
  signing: correctly signed).  Screened datagrams do not count against :meth:`Link.recv`'s
  ``max_datagrams`` (at most :data:`MAX_SCREENED` more are read per call), so one call empties
  a socket buffer full of hostile datagrams and still hands on the peer's frames.  Every
  refused datagram names its sender (``LinkStats.last_refused``).
"""

from __future__ import annotations

import errno
import hashlib
import logging
import select
import socket
import struct
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

from .dialect import hale

log = logging.getLogger(__name__)

__all__ = ["Link", "LinkError", "LinkStats", "Received", "parse_url", "SIGNING_EPOCH", "signing_timestamp_now"]

#: UNIX time of the MAVLink signing epoch (2015-01-01T00:00:00Z).
SIGNING_EPOCH = 1420070400.0
_MAX_DATAGRAM = 65535
#: Datagrams :meth:`Link.recv` reads and drops by their first bytes in one call, at most, beyond
#: its ``max_datagrams`` (a full :data:`RCVBUF_BYTES` buffer holds about 10 000 small ones; some
#: 1 us each).
MAX_SCREENED = 20000
#: Bytes asked of the kernel for a UDP socket's receive buffer (it gives at most twice
#: net.core.rmem_max, often 416 kB).  8 MiB hold about 10 000 small datagrams, 3 s of a 3000
#: frames/s flood: a ground station that gets no core for a second under such a flood still
#: reads every frame of its vehicle.
RCVBUF_BYTES = 8 << 20
FrameHook = Callable[[str, bytes, float], None]


class LinkError(OSError):
    """The transport could not be opened (bad URL, address in use, unresolvable host)."""


class _VerifyingMAVLink(hale.MAVLink):
    """The dialect's parser with a signature check that changes no state for a frame whose
    signature is wrong: the SHA-256 signature first, then the stream's timestamp (newer than
    the last one of its (link id, sysid, compid) stream, or a new stream at most one minute
    behind ours, as in pymavlink), and only then the timestamp is stored."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803 (pymavlink's names)
        sg = self.signing
        if sg.secret_key is None or len(msgbuf) < hale.MAVLINK_SIGNATURE_BLOCK_LEN + 1:
            return False
        h = hashlib.sha256()
        h.update(sg.secret_key)
        h.update(bytes(msgbuf[:-6]))
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return False
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        stream_key = (msgbuf[-13], srcSystem, srcComponent)
        last = sg.stream_timestamps.get(stream_key)
        if last is not None and timestamp <= last:
            return False  # replayed or out of order
        if last is None and timestamp + 6000 * 1000 < sg.timestamp:
            return False  # a new stream more than a minute behind ours
        sg.stream_timestamps[stream_key] = timestamp
        sg.timestamp = max(sg.timestamp, timestamp)
        return True


def signing_timestamp_now() -> int:
    """The current wall time as a MAVLink signing timestamp (10 us units since 2015-01-01)."""
    return int((time.time() - SIGNING_EPOCH) * 1e5)


def parse_url(url: str) -> tuple[str, str, int]:
    """(kind, host, port) of a pymavlink UDP URL; kind is ``"udpin"`` or ``"udpout"``."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout", "udp"):
        raise LinkError(
            errno.EINVAL, f"unsupported link URL {url!r}: use udpout:HOST:PORT, udpin:HOST:PORT or udp:HOST:PORT"
        )
    kind = "udpout" if parts[0] == "udpout" else "udpin"
    try:
        port = int(parts[2])
    except ValueError:
        raise LinkError(errno.EINVAL, f"bad port in link URL {url!r}") from None
    if not (0 <= port <= 65535) or (kind == "udpout" and port == 0):
        raise LinkError(errno.EINVAL, f"port out of range in link URL {url!r}")
    return kind, parts[1] or "0.0.0.0", port


@dataclass
class LinkStats:
    """Counters of a link (since it was opened)."""

    rx_datagrams: int = 0
    rx_bytes: int = 0
    rx_frames: int = 0  # valid frames returned
    rx_bad: int = 0  # garbage, bad CRC, bad length, truncated
    rx_unknown: int = 0  # valid frames of message ids not in the dialect
    rx_unsigned: int = 0  # refused: not signed while signing is required
    rx_parser_bugs: int = 0  # datagrams the parser failed on unexpectedly (logged with traceback)
    rx_bad_signature: int = 0  # refused: wrong key, replayed or stale timestamp
    rx_foreign: int = 0  # valid frames from another system than ``peer_system``, dropped
    rx_dropped_foreign: int = 0  # bound: frames from another endpoint or sysid/compid than the bound peer, dropped
    rx_before_bind: int = 0  # bind_on_heartbeat: frames before the binding heartbeat, dropped
    rebinds: int = 0  # signed: the bound peer's signed heartbeat came from a new endpoint
    last_foreign: tuple[str, int] | None = None  # endpoint of the last frame dropped as foreign
    last_refused: tuple[str, int] | None = (
        None  # endpoint of the last datagram refused (foreign, before the binding, signature)
    )
    rx_screened: int = 0  # datagrams refused from their first bytes, before parsing (also in their own counter)
    rx_passed: int = 0  # frames of ids not in ``decode_ids``, handed on undecoded
    tx_frames: int = 0
    tx_bytes: int = 0
    tx_errors: int = 0
    bad_reasons: dict[str, int] = field(default_factory=dict)

    @property
    def refused(self) -> int:
        """Frames refused as not the peer's: other senders, before the binding, wrong, missing
        or replayed signatures."""
        return (
            self.rx_dropped_foreign + self.rx_foreign + self.rx_before_bind + self.rx_bad_signature + self.rx_unsigned
        )


@dataclass(frozen=True)
class Received:
    """One decoded frame: the pymavlink message object, its raw bytes, the sender's address,
    the wall time of reception (``time.time()``) and whether it carried a valid signature."""

    msg: Any
    raw: bytes
    addr: tuple[str, int]
    wall_time: float
    signed: bool


class Link:
    """MAVLink 2 over one UDP socket (see the module docstring).

    ``source_system``/``source_component`` identify us in outgoing frames.  Use as a context
    manager or call :meth:`close`.
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int,
        source_component: int,
        signing_key: bytes | None = None,
        link_id: int = 0,
        unsigned_ok: Iterable[int] = (hale.MAVLINK_MSG_ID_RADIO_STATUS,),
        on_frame: FrameHook | None = None,
        signing_timestamp: int | None = None,
        peer_system: int | None = None,
        decode_ids: Iterable[int] | None = None,
        bind_on_heartbeat: bool = False,
    ) -> None:
        kind, host, port = parse_url(url)
        self.bind_on_heartbeat = bool(bind_on_heartbeat)
        #: (address, port, sysid, compid) of the bound peer (``bind_on_heartbeat``), or None.
        self.bound: tuple[str, int, int, int] | None = None
        self.url = url
        self.kind = kind
        self.peer_system = peer_system
        self.decode_ids = frozenset(decode_ids) if decode_ids is not None else None
        self.on_frame = on_frame
        #: Called with every frame :meth:`send` packs, before it is sent (sent or not: the
        #: vehicle's onboard log, :mod:`sitl_aircraft.onboard_log`).
        self.on_packed: Callable[[bytes], None] | None = None
        self.stats = LinkStats()
        try:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as exc:
            raise LinkError(exc.errno, f"cannot create a UDP socket: {exc}") from exc
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            if kind == "udpin":
                # no SO_REUSEADDR: a second listener on the same port (a second `fly`) must fail,
                # not share the vehicle's datagrams and steer it too
                try:
                    self._sock.bind((host, port))
                except OSError as exc:
                    if exc.errno == errno.EADDRINUSE:
                        raise LinkError(
                            exc.errno,
                            f"UDP port {port} ({host}) is already in use: another ground station listens there",
                        ) from None
                    raise
                self._peer: tuple[str, int] | None = None
            else:
                self._peer = (socket.gethostbyname(host), port)
                self._sock.bind(("0.0.0.0", 0))
            self._sock.setblocking(False)
        except LinkError:
            self._sock.close()
            raise
        except OSError as exc:
            self._sock.close()
            raise LinkError(exc.errno, f"cannot open {url}: {exc}") from exc
        self.mav = hale.MAVLink(None, source_system, source_component)
        self.mav.robust_parsing = True
        self._rx = _VerifyingMAVLink(None, source_system, source_component)
        self._rx.robust_parsing = True
        self._unsigned_ok = frozenset(int(i) for i in unsigned_ok)
        self.signing = signing_key is not None
        if signing_key is not None:
            if len(signing_key) != 32:
                raise LinkError(errno.EINVAL, f"signing key must be 32 bytes, got {len(signing_key)}")
            ts = signing_timestamp_now() if signing_timestamp is None else int(signing_timestamp)
            for m in (self.mav, self._rx):
                m.signing.secret_key = bytes(signing_key)
                m.signing.link_id = int(link_id) & 0xFF
                m.signing.timestamp = ts
                m.signing.allow_unsigned_callback = self._allow_unsigned
            self.mav.signing.sign_outgoing = True

    # -- properties -------------------------------------------------------------------------
    @property
    def receive_buffer(self) -> int:
        """Bytes the kernel gave the socket's receive buffer (capped by net.core.rmem_max)."""
        return int(self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))

    @property
    def local_address(self) -> tuple[str, int]:
        """(host, port) the socket is bound to."""
        return self._sock.getsockname()

    @property
    def peer(self) -> tuple[str, int] | None:
        """Where :meth:`send` goes: the udpout target, the bound peer (``bind_on_heartbeat``), or
        the last valid sender for udpin."""
        return self._peer

    def fileno(self) -> int:
        """The socket's file descriptor (for select)."""
        return self._sock.fileno()

    # -- sending ----------------------------------------------------------------------------
    def pack(self, msg: Any) -> bytes:
        """Pack ``msg`` into a frame with our ids, the next sequence number and (if signing) a
        signature, without sending it.  The signing timestamp follows the wall clock (MAVLink's
        rule: the current time, never going back), not only one tick a frame from when the
        link opened: a peer refuses a new stream more than a minute behind its own time, so a
        ground station that opened its link, then compiled its NMPC for two minutes before its
        vehicle started, had every frame refused."""
        if self.signing:
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, signing_timestamp_now())
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(buf)

    def send(self, msg: Any) -> bytes:
        """Pack and send one message to the peer; returns the raw frame (also when there is no
        peer yet and nothing was sent)."""
        raw = self.pack(msg)
        if self.on_packed is not None:
            self.on_packed(raw)
        self.send_raw(raw)
        return raw

    def send_raw(self, data: bytes, addr: tuple[str, int] | None = None) -> bool:
        """Send bytes as one datagram (to ``addr`` or the peer); False if it could not be sent
        (no peer yet, buffer full, ICMP port unreachable): UDP is lossy, errors are counted."""
        target = addr or self._peer
        if target is None:
            return False
        try:
            self._sock.sendto(data, target)
        except OSError:
            self.stats.tx_errors += 1
            return False
        self.stats.tx_frames += 1
        self.stats.tx_bytes += len(data)
        if self.on_frame is not None:
            self.on_frame("tx", bytes(data), time.time())
        return True

    # -- receiving --------------------------------------------------------------------------
    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s (wall) until a datagram is ready; True if one is."""
        try:
            r, _, _ = select.select([self._sock], [], [], max(0.0, timeout))
        except InterruptedError:
            return False
        return bool(r)

    def recv(self, timeout: float = 0.0, max_datagrams: int = 1000) -> list[Received]:
        """Read the datagrams waiting (after waiting up to ``timeout`` s for the first), at most
        ``max_datagrams`` that get past the early drop (:meth:`_screen`; at most
        :data:`MAX_SCREENED` dropped ones more), and return their valid frames in order."""
        out: list[Received] = []
        if timeout > 0.0 and not self.wait(timeout):
            return out
        screen = self.bind_on_heartbeat
        parsed = screened = 0
        recvfrom = self._sock.recvfrom
        while parsed < max_datagrams and screened < MAX_SCREENED:
            try:
                data, addr = recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno in (errno.ECONNREFUSED, errno.ENETUNREACH, errno.EHOSTUNREACH):
                    continue  # an ICMP error from an earlier send: UDP is lossy, read on
                raise  # e.g. the socket was closed
            if screen and self._screen(data, addr):
                screened += 1
                continue
            parsed += 1
            refused = self.stats.refused
            self._datagram(data, addr, out)
            if self.stats.refused != refused:
                self.stats.last_refused = (addr[0], addr[1])
        return out

    def _screen(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Early drop (``bind_on_heartbeat``, module docstring): True, counted, if the datagram
        cannot be the bound peer's (or, before the binding, its heartbeat), judged from its
        first frame's header and signature without parsing."""
        bound = self.bound
        if bound is not None and addr[0] == bound[0] and addr[1] == bound[1]:
            return False  # the peer's endpoint: parsed, every frame checked
        if bound is not None and not self.signing:
            self._refuse(addr, "rx_dropped_foreign")  # not the bound endpoint: not even parsed
            return True
        n = len(data)
        ids = (data[5], data[6]) if n >= 12 and data[0] == hale.PROTOCOL_MARKER_V2 else None
        heartbeat = ids is not None and data[7] == data[8] == data[9] == 0
        if not self.signing:  # before the binding: only the peer's heartbeat (MAVLink 2 or 1)
            v1 = n >= 8 and data[0] == hale.PROTOCOL_MARKER_V1 and data[5] == 0
            sysid = ids[0] if ids is not None else (data[3] if v1 else None)
            if (heartbeat or v1) and (self.peer_system is None or sysid == self.peer_system):
                return False
            self._refuse(addr, "rx_before_bind")
            return True
        signed = ids is not None and bool(data[2] & hale.MAVLINK_IFLAG_SIGNED)
        if ids is not None and not signed and (data[7] | data[8] << 8 | data[9] << 16) not in self._unsigned_ok:
            self._refuse(addr, "rx_unsigned")
            return True
        if signed:
            size = 12 + data[1] + hale.MAVLINK_SIGNATURE_BLOCK_LEN
            if (
                size > n
                or hashlib.sha256(self._rx.signing.secret_key + data[: size - 6]).digest()[:6] != data[size - 6 : size]
            ):
                self._refuse(addr, "rx_bad_signature")
                return True
            wanted = bound[2:] if bound is not None else ids
            if (
                heartbeat
                and ids == wanted
                and (bound is not None or self.peer_system is None or ids[0] == self.peer_system)
            ):
                return False  # the key holder's heartbeat: the parser binds or re-binds
        self._refuse(addr, "rx_dropped_foreign" if bound is not None else "rx_before_bind")
        return True

    def _refuse(self, addr: tuple[str, int], counter: str) -> None:
        """Count a datagram refused by :meth:`_screen` (in ``counter``) and its sender."""
        st = self.stats
        st.rx_datagrams += 1
        setattr(st, counter, getattr(st, counter) + 1)
        st.rx_screened += 1
        st.last_refused = (addr[0], addr[1])
        if counter == "rx_dropped_foreign":
            st.last_foreign = st.last_refused

    def _datagram(self, data: bytes, addr: tuple[str, int], out: list[Received]) -> None:
        st = self.stats
        st.rx_datagrams += 1
        st.rx_bytes += len(data)
        now = time.time()
        if self.decode_ids is not None and self._pass_through(data, now, addr):
            return
        rx = self._rx
        rx.buf = bytearray()  # each datagram on its own
        rx.buf_index = 0
        rx.expected_length = hale.HEADER_LEN_V1 + 2
        try:
            msgs = rx.parse_buffer(data) or []
        except (hale.MAVError, struct.error) as exc:  # what pymavlink raises for bad bytes
            self._bad(f"parser: {type(exc).__name__}")
            return
        except Exception:  # anything else is a bug (ours or pymavlink's): say so, drop the datagram
            self.stats.rx_parser_bugs += 1
            log.exception("parser failed on a %d-byte datagram (dropped; the link goes on)", len(data))
            return
        valid = False
        for m in msgs:
            mid = m.get_msgId()
            if mid == hale.MAVLINK_MSG_ID_BAD_DATA:
                reason = str(getattr(m, "reason", "bad data"))
                if reason == "Invalid signature":
                    raw = bytes(m.get_msgbuf())
                    if len(raw) > 2 and raw[0] == hale.PROTOCOL_MARKER_V2 and raw[2] & hale.MAVLINK_IFLAG_SIGNED:
                        st.rx_bad_signature += 1
                    else:
                        st.rx_unsigned += 1
                else:
                    words = []
                    for w in reason.split(" ")[:4]:
                        if any(c.isdigit() for c in w):
                            break
                        words.append(w)
                    self._bad(" ".join(words))  # e.g. "invalid MAVLink CRC in msgID"
                continue
            if mid == hale.MAVLINK_MSG_ID_UNKNOWN:
                st.rx_unknown += 1
                continue
            if self.peer_system is not None and m.get_srcSystem() != self.peer_system:
                st.rx_foreign += 1
                continue
            if self.bind_on_heartbeat and not self._admit(m, addr):
                continue
            raw = bytes(m.get_msgbuf())
            st.rx_frames += 1
            valid = True
            out.append(Received(m, raw, addr, now, bool(getattr(m, "_signed", False))))
            if self.on_frame is not None:
                self.on_frame("rx", raw, now)
        if valid and self.kind == "udpin" and not self.bind_on_heartbeat:
            self._peer = addr
        # truncated trailing bytes of the datagram are simply dropped
        if rx.buf_len() > 0:
            self._bad("truncated")

    def _admit(self, m: Any, addr: tuple[str, int]) -> bool:
        """Peer binding (``bind_on_heartbeat``): True if the frame comes from the bound peer,
        binding (or, signed, re-binding) it at its heartbeat; dropped frames are counted."""
        ids = (m.get_srcSystem(), m.get_srcComponent())
        endpoint = (addr[0], addr[1])
        bound = self.bound
        if bound is not None and endpoint == bound[:2] and ids == bound[2:]:
            return True
        binding = (
            m.get_msgId() == hale.MAVLINK_MSG_ID_HEARTBEAT
            and m.type != hale.MAV_TYPE_GCS
            and (not self.signing or bool(getattr(m, "_signed", False)))
        )
        if bound is None and binding:
            self._bind(endpoint, ids)
            return True
        if bound is not None and binding and self.signing and ids == bound[2:]:
            self.stats.rebinds += 1  # the key holder from a new port: the vehicle restarted
            self._bind(endpoint, ids)
            return True
        if bound is None:
            self.stats.rx_before_bind += 1
        else:
            self._foreign(addr)
        return False

    def _bind(self, endpoint: tuple[str, int], ids: tuple[int, int]) -> None:
        self.bound = (endpoint[0], endpoint[1], ids[0], ids[1])
        self._peer = endpoint
        log.info("bound to the peer at %s:%d, system %d component %d", *self.bound)

    def _foreign(self, addr: tuple[str, int]) -> None:
        self.stats.rx_dropped_foreign += 1
        self.stats.last_foreign = (addr[0], addr[1])

    def _pass_through(self, data: bytes, now: float, addr: tuple[str, int] | None = None) -> bool:
        """A datagram holding exactly one MAVLink 2 frame of an id not in ``decode_ids`` goes to
        ``on_frame`` as it came, without decoding (counted in ``rx_passed``); True if it did.
        With signing only a signed frame whose signature and stream timestamp verify
        (:meth:`_VerifyingMAVLink.check_signature`, the parser's own check, which stores the
        timestamp as the parser would); any other goes to the parser, which counts it.  The
        signature covers the CRC's bytes, so the CRC is not checked again."""
        if len(data) < 12 or data[0] != hale.PROTOCOL_MARKER_V2:
            return False
        signed = bool(data[2] & hale.MAVLINK_IFLAG_SIGNED)
        size = 12 + data[1] + (hale.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
        msg_id = data[7] | data[8] << 8 | data[9] << 16
        if size != len(data) or msg_id in self.decode_ids:  # type: ignore[operator]
            return False
        if self.signing and not (signed and self._rx.check_signature(bytearray(data), data[5], data[6])):
            return False
        if self.peer_system is not None and data[5] != self.peer_system:
            self.stats.rx_foreign += 1
            return True
        if self.bind_on_heartbeat:
            bound = self.bound
            if bound is None:
                self.stats.rx_before_bind += 1
                return True
            if addr is not None and ((addr[0], addr[1]) != bound[:2] or (data[5], data[6]) != bound[2:]):
                self._foreign(addr)
                return True
        self.stats.rx_passed += 1
        if self.on_frame is not None:
            self.on_frame("rx", bytes(data), now)
        return True

    def _bad(self, reason: str) -> None:
        self.stats.rx_bad += 1
        self.stats.bad_reasons[reason] = self.stats.bad_reasons.get(reason, 0) + 1

    def _allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        return msg_id in self._unsigned_ok

    # -- lifetime ---------------------------------------------------------------------------
    def close(self) -> None:
        """Close the socket (idempotent)."""
        self._sock.close()

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
