"""MAVFTP (https://mavlink.io/en/services/ftp.html) for a vehicle without a file system: every
request gets its answer at once, so MAVProxy and QGroundControl fall back to the parameter
protocol without waiting for their timeouts.

The FILE_TRANSFER_PROTOCOL payload (251 bytes, little-endian): seq_number u16, session u8,
opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8, offset u32, data[239].
The answer carries seq_number + 1, the request's session and opcode (as req_opcode) and

* ACK (opcode 128, no data) to None (0) and ResetSessions (2): there is nothing to reset;
* NAK (opcode 129, size 1, data[0] the error) to everything else: FileNotFound (10) for the
  operations on a path (ListDirectory, OpenFileRO, CreateFile, RemoveFile, CreateDirectory,
  RemoveDirectory, OpenFileWO, TruncateFile, Rename, CalcFileCRC32), InvalidSession (4) for the
  operations on a session (TerminateSession, ReadFile, WriteFile, BurstReadFile; none is ever
  open), UnknownCommand (7) for other opcodes and InvalidDataSize (3) for a payload shorter
  than its 12-byte header.

The vehicle does not advertise MAV_PROTOCOL_CAPABILITY_FTP.
"""

from __future__ import annotations

import struct

__all__ = [
    "ACK",
    "NAK",
    "ERR_FILE_NOT_FOUND",
    "ERR_INVALID_SESSION",
    "ERR_UNKNOWN_COMMAND",
    "ERR_INVALID_DATA_SIZE",
    "answer",
    "PAYLOAD_LEN",
]

PAYLOAD_LEN = 251
_HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst_complete, padding, offset

ACK, NAK = 128, 129
ERR_INVALID_DATA_SIZE, ERR_INVALID_SESSION, ERR_UNKNOWN_COMMAND, ERR_FILE_NOT_FOUND = 3, 4, 7, 10

_OP_NONE, _OP_RESET_SESSIONS = 0, 2
_PATH_OPS = frozenset((3, 4, 6, 8, 9, 10, 11, 12, 13, 14))
_SESSION_OPS = frozenset((1, 5, 7, 15))


def answer(payload: bytes | bytearray | list[int]) -> bytes:
    """The 251-byte answer payload to a request payload (see the module docstring)."""
    raw = bytes(payload)
    if len(raw) < _HEADER.size:
        seq = int.from_bytes(raw[:2].ljust(2, b"\0"), "little")
        return _pack(seq, 0, NAK, 0, ERR_INVALID_DATA_SIZE)
    seq, session, opcode, *_ = _HEADER.unpack_from(raw)
    if opcode in (_OP_NONE, _OP_RESET_SESSIONS):
        return _pack(seq, session, ACK, opcode, None)
    if opcode in _PATH_OPS:
        err = ERR_FILE_NOT_FOUND
    elif opcode in _SESSION_OPS:
        err = ERR_INVALID_SESSION
    else:
        err = ERR_UNKNOWN_COMMAND
    return _pack(seq, session, NAK, opcode, err)


def _pack(seq: int, session: int, opcode: int, req_opcode: int, err: int | None) -> bytes:
    data = b"" if err is None else bytes((err,))
    head = _HEADER.pack((seq + 1) & 0xFFFF, session, opcode, len(data), req_opcode, 0, 0, 0)
    return (head + data).ljust(PAYLOAD_LEN, b"\0")
