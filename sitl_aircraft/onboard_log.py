"""The vehicle's onboard log (``sitl-aircraft --onboard-log FILE``), as an autopilot keeps a
DataFlash log beside the ground station's tlog: every HALE_STATE frame the vehicle sends,
exactly as packed (signed), whether or not it reached anyone.

A lockstep vehicle flies a period (80 s of vehicle time) in about 15 ms of wall time, long
before the ground station has read and recorded its telemetry, so a ground station killed then
cannot hold what the vehicle flew; ``gcs-planner recover LOG.mcap`` merges the states of this
log (``LOG.onboard`` beside the recording) that the recording lacks.

Format: the 8 bytes ``HALEOBL1``, then records of a little-endian u16 length and that many
bytes of one MAVLink 2 frame.  Each record is one unbuffered ``write`` on a file opened for
appending, so it is in the kernel once ``write`` returns: a ``kill -9`` of either process loses
nothing written.  A failed write (disk full) turns the log off with one warning; the vehicle
flies on.
"""

from __future__ import annotations

import logging
import os
import struct
from pathlib import Path

__all__ = ["OnboardLog", "read_frames", "MAGIC", "HALE_STATE_ID"]

log = logging.getLogger(__name__)

MAGIC = b"HALEOBL1"
#: Message id of HALE_STATE (the frames logged).
HALE_STATE_ID = 54002
_LEN = struct.Struct("<H")


class OnboardLog:
    """Append the HALE_STATE frames passed to :meth:`frame` to ``path`` (created anew, mode 0600)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o600)
        self.frames = 0
        self._write(MAGIC)

    def frame(self, raw: bytes) -> None:
        """Log ``raw`` if it is a MAVLink 2 HALE_STATE frame."""
        if len(raw) >= 12 and raw[0] == 0xFD and (raw[7] | raw[8] << 8 | raw[9] << 16) == HALE_STATE_ID:
            self._write(_LEN.pack(len(raw)) + raw)
            self.frames += 1

    def _write(self, data: bytes) -> None:
        if self._fd is None:
            return
        try:
            os.write(self._fd, data)
        except OSError as exc:
            log.warning("onboard log %s stopped: %s", self.path, exc)
            self.close()

    def close(self) -> None:
        """Close the file (idempotent)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)


def read_frames(path: str | Path) -> list[bytes]:
    """The frames of onboard log ``path`` in order; a truncated last record is left out.
    Raises OSError if it cannot be read and ValueError if it is not an onboard log."""
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC):
        raise ValueError(f"{path} is not an onboard log (no {MAGIC.decode()} magic)")
    out, pos = [], len(MAGIC)
    while pos + _LEN.size <= len(data):
        (n,) = _LEN.unpack_from(data, pos)
        if pos + _LEN.size + n > len(data):
            break
        out.append(data[pos + _LEN.size : pos + _LEN.size + n])
        pos += _LEN.size + n
    return out
