"""``--mirror udpout:HOST:PORT`` (repeatable): the vehicle's MAVLink stream to a second ground station.

Every frame the ground station receives from the vehicle is recorded on ``/mavlink/downlink``;
the mirror takes them from the recorder's tee (:class:`~gcs_planner.live.tee.LiveTee`: bounded,
dropping and counting, never slowing the run) and sends each, exactly as received (signed by
the vehicle when the link is), as one UDP datagram to the mirror's address: QGroundControl or
MAVProxy listening there (``mavproxy.py --master udpin:127.0.0.1:14551``) see the vehicle.

What the second ground station sends back comes only from that address (the socket is
connected to it: one peer per mirror) and is, by default, refused and counted (read-only).
With ``--mirror-control`` its frames are forwarded to the vehicle through the planner's link,
under the same rules as the planner's own: when the link is signed, only frames signed with the
run's key are forwarded (the vehicle refuses any other; here they are refused before it).  Each
mirror's counters are in the run's summary under ``live`` (``mirror udpout:...``).
"""

from __future__ import annotations

import base64
import hashlib
import ipaddress
import json
import logging
import socket
import threading
from typing import Any

from gcs_planner.live.foxglove import LiveError
from gcs_planner.live.tee import LiveTee, Message

__all__ = ["MavlinkMirror", "parse_mirror_url", "split_frames"]

log = logging.getLogger(__name__)

_SIGNATURE_LEN = 13
_IFLAG_SIGNED = 0x01


def parse_mirror_url(url: str) -> tuple[str, int]:
    """``udpout:HOST:PORT`` (HOST an IP address) -> (host, port).

    Raises:
        LiveError: another form, a bad address or port (one line).
    """
    kind, _, rest = str(url).partition(":")
    host, _, port_s = rest.rpartition(":")
    if kind != "udpout" or not host:
        raise LiveError(f"--mirror {url}: give udpout:HOST:PORT (the second ground station listening there)")
    try:
        ipaddress.ip_address(host)
        port = int(port_s)
        if not 1 <= port <= 65535:
            raise ValueError
    except ValueError:
        raise LiveError(f"--mirror {url}: HOST must be an IP address and PORT 1-65535") from None
    return host, port


def split_frames(data: bytes) -> list[bytes]:
    """The MAVLink 1 / 2 frames of a datagram (a trailing partial frame or garbage is dropped)."""
    frames, i, n = [], 0, len(data)
    while i + 2 <= n:
        if data[i] == 0xFD and i + 3 <= n:
            size = 12 + data[i + 1] + (_SIGNATURE_LEN if data[i + 2] & _IFLAG_SIGNED else 0)
        elif data[i] == 0xFE:
            size = 8 + data[i + 1]
        else:
            i += 1
            continue
        if i + size > n:
            break
        frames.append(bytes(data[i : i + size]))
        i += size
    return frames


def signature_ok(frame: bytes, key: bytes) -> bool:
    """A MAVLink 2 frame signed with ``key`` (SHA-256 of the key and the frame up to the
    signature's 6 bytes, as the vehicle checks it)."""
    if len(frame) < 12 + _SIGNATURE_LEN or frame[0] != 0xFD or not frame[2] & _IFLAG_SIGNED:
        return False
    size = 12 + frame[1] + _SIGNATURE_LEN
    return len(frame) == size and hashlib.sha256(key + frame[: size - 6]).digest()[:6] == frame[size - 6 : size]


class MavlinkMirror:
    """One mirror (module docstring).

    Args:
        url: ``udpout:HOST:PORT``; a HOST not on this machine is warned about.
        control: forward the mirror's frames to the vehicle (``--mirror-control``).
        queue_size: frames the tee holds before dropping [frames].

    Counters (frames): ``sent`` to the mirror, ``send_errors`` (nothing listening yet: the
    datagram is lost, UDP), ``rx`` from the mirror, ``forwarded`` to the vehicle, ``refused``
    (read-only, or not signed with the run's key on a signed link), ``no_link`` (before the
    vehicle's link was up).
    """

    def __init__(self, url: str, *, control: bool = False, queue_size: int = 8192) -> None:
        self.url = url
        self.name = f"mirror {url}"
        host, port = parse_mirror_url(url)
        self.control = bool(control)
        loopback = ipaddress.ip_address(host).is_loopback
        if not loopback:
            log.warning("--mirror %s: the vehicle's stream goes off this machine", url)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.bind(("::1" if family == socket.AF_INET6 else "127.0.0.1", 0) if loopback else ("", 0))
            self._sock.connect((host, port))  # datagrams from any other address are not delivered to it
        except OSError as exc:
            self._sock.close()
            raise LiveError(f"--mirror {url}: {exc.strerror or exc}") from None
        self._sock.settimeout(0.2)
        self._link: Any = None
        self._key: bytes | None = None
        self.sent = self.send_errors = self.rx = self.forwarded = self.refused = self.no_link = 0
        self._closed = False
        self.tee = LiveTee(self.name, self._deliver, maxsize=queue_size)
        self._reader = threading.Thread(target=self._read, name=f"mirror-rx-{port}", daemon=True)
        self._reader.start()

    def attach_link(self, link: Any) -> None:
        """The vehicle's link (:class:`gcs_planner.link.VehicleLink`): where ``--mirror-control``
        forwards to, and its signing key (the rule for what is forwarded)."""
        raw = getattr(link, "link", None)
        if getattr(raw, "signing", False):
            self._key = bytes(raw.mav.signing.secret_key)
        self._link = link

    def _deliver(self, msg: Message) -> None:
        topic, _schema, _meta, data, _log_ns, _pub = msg
        if topic != "/mavlink/downlink":
            return
        frame = base64.b64decode(json.loads(data)["frame"])
        try:
            self._sock.send(frame)
            self.sent += 1
        except OSError:  # ECONNREFUSED: nothing listens there (yet)
            self.send_errors += 1

    def _read(self) -> None:
        while not self._closed:
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                if self._closed:
                    return
                continue
            for frame in split_frames(data):
                self.rx += 1
                self._command(frame)

    def _command(self, frame: bytes) -> None:
        if not self.control:
            self.refused += 1
            return
        if self._key is not None and not signature_ok(frame, self._key):
            self.refused += 1
            return
        link = self._link
        if link is None:
            self.no_link += 1
            return
        with link._send_lock:  # in turn with the planner's own frames
            if link.link.send_raw(frame):
                self.forwarded += 1

    def stats(self) -> dict[str, Any]:
        """The counters (frames), and the tee's (``dropped``: frames not forwarded in time)."""
        return {
            **self.tee.stats(),
            "url": self.url,
            "control": self.control,
            "signed": self._key is not None,
            "sent": self.sent,
            "send_errors": self.send_errors,
            "rx": self.rx,
            "forwarded": self.forwarded,
            "refused": self.refused,
            "no_link": self.no_link,
        }

    def close(self) -> None:
        self.tee.close()
        self._closed = True
        self._reader.join(1.0)
        self._sock.close()
