"""Reading MCAP recordings written by :mod:`gcs_planner.log.writer`, complete or truncated.

* :func:`open_recording` opens a file. A *complete* file (trailing magic, footer and summary with a
  valid CRC) is read through its summary and chunk indexes. Any other file (the process was killed:
  no summary, maybe a partial last chunk; or a damaged tail) is read by streaming its records from
  the start and stopping cleanly at the first incomplete or corrupt record; the reader then reports
  ``truncated=True`` and the number of bytes it could not use.
* :func:`gcs_planner.tools.recover.recover` rewrites every readable record of a possibly
  truncated file into a new, valid, indexed MCAP file (the source is never modified).

Message order: :meth:`RecordingReader.iter_messages` yields messages in *file order* (the order
they were written), not sorted by log time.  It can be limited to a span of log time: a complete
file then reads only the chunks whose span (chunk index) meets it, and
:meth:`RecordingReader.message_times` lists a topic's log times from the chunks' message indexes
without decompressing any chunk (together: one message near a given time in milliseconds). Log time is vehicle time,
which can go backwards on a vehicle restart; sort by ``log_time_ns`` yourself if you need vehicle-time order.

Times: ``log_time_ns`` is vehicle time, ``publish_time_ns`` wall time, both integer nanoseconds
since the UNIX epoch.
"""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import mmap
import pathlib
import struct
import zlib
from collections.abc import Iterable, Iterator, Mapping
from typing import IO, Any, Final

import zstandard
from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.reader import SeekingReader
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary

from gcs_planner.errors import RunError
from gcs_planner.log.topics import FRAME_SCHEMA_NAME

__all__ = [
    "MAVLINK2_ENCODING",
    "ChannelInfo",
    "RecordedMessage",
    "RecordingError",
    "RecordingReader",
    "open_recording",
]

#: The 8 magic bytes that start and end every MCAP file.
MCAP_MAGIC: Final = b"\x89MCAP0\r\n"
_MAGIC_SIZE: Final = len(MCAP_MAGIC)
_FOOTER_OPCODE: Final = 0x02
_FOOTER_BODY_SIZE: Final = 8 + 8 + 4
_FOOTER_RECORD_SIZE: Final = 1 + 8 + _FOOTER_BODY_SIZE
_MESSAGE_INDEX_OPCODE: Final = 0x07
_CHUNK_OPCODE: Final = 0x06
_DATA_END_OPCODE: Final = 0x0F
#: A Chunk record's fixed head: opcode, record length, message start/end time, uncompressed
#: size and CRC, then the compression string's length.
_CHUNK_HEAD: Final = struct.Struct("<BQQQQII")
_COMPRESSIONS: Final = (b"", b"zstd", b"lz4")
#: Opcode, length, channel id and records length of a MessageIndex record [bytes].
_MESSAGE_INDEX_HEAD: Final = struct.Struct("<BQHI")

#: Exceptions the mcap readers raise on short or corrupt input. mcap 1.6 raises ``EndOfFile`` only
#: when a read returns nothing at all; a short read surfaces as ``struct.error`` (short integer),
#: ``UnicodeDecodeError`` (a ValueError; cut string), ``CRCValidationError`` (a ValueError),
#: ``RecordLengthLimitExceeded``/``InvalidMagic`` (McapError) or a decompression error.
_CORRUPTION_ERRORS: Final = (McapError, EndOfFile, struct.error, ValueError, zstandard.ZstdError)
#: Decompressing a chunk can also raise these (lz4.frame raises RuntimeError on a bad frame).
_CHUNK_ERRORS: Final = (*_CORRUPTION_ERRORS, RuntimeError, IndexError, KeyError)


#: Message encoding of the raw-frame channels of older recordings: each message the frame itself.
MAVLINK2_ENCODING: Final = "mavlink2"


class RecordingError(RunError):
    """A recording cannot be read or recovered; the message names the file and the reason."""


@dataclasses.dataclass(frozen=True)
class RecordedMessage:
    """One message of a recording.

    Attributes:
        topic: channel topic, e.g. ``"/mavlink/downlink"``.
        log_time_ns: vehicle time [ns since the UNIX epoch].
        publish_time_ns: wall time [ns since the UNIX epoch].
        data: the payload bytes (JSON text for ``json`` channels, a raw frame for the
            ``mavlink2`` channels of older recordings).
        message_encoding: channel message encoding (``"json"``, or ``"mavlink2"``).
        channel_metadata: channel metadata (e.g. ``dialect`` and ``direction`` of frame channels).
        schema_name: schema name (``""`` for schema-less channels).
        sequence: per-channel sequence number assigned by the recorder.
    """

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    message_encoding: str
    channel_metadata: Mapping[str, str]
    schema_name: str = ""
    sequence: int = 0

    @property
    def raw(self) -> bytes:
        """The payload bytes as recorded."""
        return self.data

    @property
    def frame(self) -> bytes:
        """The complete MAVLink frame of a raw-frame channel message: the ``frame`` of a
        ``hale.MavlinkFrame`` message, base64-decoded, or the bytes of an older recording's
        ``mavlink2`` message.

        Raises:
            RecordingError: the message is not on a frame channel, or its frame is not base64.
        """
        if self.message_encoding == MAVLINK2_ENCODING:
            return self.data
        if self.schema_name != FRAME_SCHEMA_NAME:
            raise RecordingError(f"message on {self.topic} is not a MAVLink frame ({self.schema_name or 'no schema'})")
        try:
            return base64.b64decode(json.loads(self.data)["frame"], validate=True)
        except (ValueError, KeyError, TypeError) as exc:  # bad JSON or base64 (binascii.Error), no frame
            raise RecordingError(
                f"message on {self.topic} at {self.log_time_ns} ns holds no base64 MAVLink frame: {exc}"
            ) from None

    @property
    def log_time_s(self) -> float:
        """Vehicle time [s since the UNIX epoch] (float; loses sub-microsecond precision)."""
        return self.log_time_ns * 1e-9

    def json(self) -> Any:
        """Decode the JSON payload (``null`` stays ``None``; NaN was written as null).

        Raises:
            RecordingError: the channel is not JSON-encoded or the payload is not valid JSON.
        """
        if self.message_encoding != "json":
            raise RecordingError(f"message on {self.topic} is {self.message_encoding!r}-encoded, not JSON; use .frame")
        try:
            return json.loads(self.data)
        except ValueError as exc:
            raise RecordingError(f"message on {self.topic} is not valid JSON: {exc}") from exc


@dataclasses.dataclass(frozen=True)
class ChannelInfo:
    """Description of one channel: topic, encodings, schema and metadata."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    metadata: Mapping[str, str]


# ---------------------------------------------------------------------------------------- helpers
class _BoundedReader:
    """File wrapper for ``StreamReader``: never reads past ``limit`` and tracks the position.

    Caps huge record lengths (from a cut or corrupt length field) to what is in the file, and
    refuses negative lengths (which ``file.read`` would take as "read everything").
    """

    def __init__(self, stream: IO[bytes], limit: int) -> None:
        self._stream = stream
        self._remaining = limit
        self.pos = 0

    def read(self, size: int = -1) -> bytes:
        if size < 0:
            raise ValueError(f"negative record length at offset {self.pos}")
        data = self._stream.read(min(size, self._remaining))
        self.pos += len(data)
        self._remaining -= len(data)
        return data


def _check_file(path: pathlib.Path) -> int:
    """Validate that ``path`` is a readable file starting with the MCAP magic; return its size."""
    try:
        size = path.stat().st_size
        if not path.is_file():
            raise RecordingError(f"recording {path} is not a regular file")
        with open(path, "rb") as f:
            head = f.read(_MAGIC_SIZE)
    except FileNotFoundError as exc:
        raise RecordingError(f"recording {path} does not exist") from exc
    except OSError as exc:
        raise RecordingError(f"cannot read recording {path}: {exc}") from exc
    if size == 0:
        raise RecordingError(f"recording {path} is empty (0 bytes)")
    if size < _MAGIC_SIZE:
        if MCAP_MAGIC.startswith(head):
            raise RecordingError(f"recording {path} is only {size} bytes, shorter than the MCAP magic; nothing to read")
        raise RecordingError(f"{path} is not an MCAP file (bad magic, {size} bytes)")
    if head != MCAP_MAGIC:
        raise RecordingError(f"{path} is not an MCAP file (bad magic {head!r})")
    return size


def _read_record_at(f: IO[bytes], offset: int, size: int) -> McapRecord:
    """Read the one record starting at ``offset`` (chunks are returned whole, not broken up).

    The record must lie entirely within the first ``size`` bytes. Its bytes are read into memory
    first, so a corrupt length field inside it can never make the parser allocate or read more
    than the record (unlike mcap's SeekingReader, which reads straight from the file).

    Raises:
        McapError, struct.error, ValueError, EndOfFile: the record is incomplete or corrupt.
    """
    if not _MAGIC_SIZE <= offset <= size - 9:
        raise McapError(f"record offset {offset} outside the file")
    f.seek(offset)
    head = f.read(9)
    _opcode, length = struct.unpack("<BQ", head)
    if offset + 9 + length > size:
        raise McapError(f"record at byte {offset} ({length} bytes) reaches beyond the end of file")
    body = f.read(length)
    stream = io.BytesIO(head + body)
    record = next(StreamReader(stream, skip_magic=True, emit_chunks=True).records)
    if stream.tell() != 9 + length:
        raise McapError(f"record at byte {offset} does not match its length field")
    return record


def _read_summary(path: pathlib.Path, size: int) -> Summary | None:
    """The summary of a complete file, or None if the file has no intact footer and summary.

    Intact means: trailing magic, a Footer record just before it, and (if the footer carries a
    CRC) a summary section whose CRC matches.
    """
    if size < 2 * _MAGIC_SIZE + _FOOTER_RECORD_SIZE:
        return None
    footer_start = size - _MAGIC_SIZE - _FOOTER_RECORD_SIZE
    try:
        with open(path, "rb") as f:
            f.seek(footer_start)
            tail = f.read(_FOOTER_RECORD_SIZE + _MAGIC_SIZE)
            if len(tail) != _FOOTER_RECORD_SIZE + _MAGIC_SIZE or tail[-_MAGIC_SIZE:] != MCAP_MAGIC:
                return None
            opcode, length, summary_start, summary_offset_start, summary_crc = struct.unpack(
                "<BQQQI", tail[:_FOOTER_RECORD_SIZE]
            )
            if opcode != _FOOTER_OPCODE or length != _FOOTER_BODY_SIZE:
                return None
            if summary_start == 0 or not _MAGIC_SIZE < summary_start <= footer_start:
                return None
            if summary_offset_start and not summary_start <= summary_offset_start <= footer_start:
                return None
            if summary_crc != 0:
                f.seek(summary_start)
                crc = zlib.crc32(f.read(footer_start - summary_start))
                crc = zlib.crc32(tail[: 1 + 8 + 8 + 8], crc)
                if crc != summary_crc:
                    return None
            f.seek(0)
            summary = SeekingReader(f, record_size_limit=size).get_summary()
    except (*_CORRUPTION_ERRORS, OSError):
        return None
    if summary is None or summary.statistics is None:
        return None
    return summary


class _Scan:
    """One streaming pass over a (possibly truncated or damaged) file, yielding its data-section
    records.

    Chunks are validated (CRC) and broken up; their records are yielded.  A corrupt chunk or
    record in the middle is skipped: reading goes on at the next intact chunk (a Chunk record
    whose head is consistent, which reads whole and passes its CRC, found by scanning forward
    from the damage), and the span is noted in ``damaged``.  Iteration stops at the end of the
    file or at damage with no intact chunk after it. After iteration:

    * ``end_offset``: bytes from the start of the file up to where reading stopped.
    * ``complete``: the trailing magic after the footer was read.
    * ``stop_reason``: why reading stopped early, or None.
    * ``damaged``: (start, end, why) of each span skipped; ``bytes_damaged`` their sum.
    * ``header``: the Header record, if read.
    """

    def __init__(self, path: pathlib.Path, size: int) -> None:
        self._path = path
        self._size = size
        self.end_offset = 0
        self.complete = False
        self.stop_reason: str | None = None
        self.header: Header | None = None
        self.damaged: list[tuple[int, int, str]] = []

    @property
    def bytes_damaged(self) -> int:
        return sum(end - start for start, end, _ in self.damaged)

    def __iter__(self) -> Iterator[McapRecord]:
        # The magic was checked by _check_file; the first record starts right after it.
        self.end_offset = _MAGIC_SIZE
        self.complete = False
        self.stop_reason = None
        self.damaged = []
        in_data_section = True
        try:
            f = open(self._path, "rb")
        except OSError as exc:
            raise RecordingError(f"cannot read recording {self._path}: {exc}") from exc
        with f:
            base, resumed = 0, False
            while True:  # one stretch of intact records; after damage, the next from the next chunk
                f.seek(base)
                bounded = _BoundedReader(f, self._size - base)
                reader = StreamReader(
                    bounded,  # type: ignore[arg-type]  # only .read() is used
                    skip_magic=resumed,
                    emit_chunks=True,
                    validate_crcs=True,
                    record_size_limit=self._size,
                )
                records = iter(reader.records)
                damage: tuple[int, str] | None = None
                while damage is None:
                    start = self.end_offset  # start of the record about to be read
                    try:
                        record = next(records)
                    except StopIteration:  # footer and trailing magic read: the file is intact
                        self.complete = True
                        self.end_offset = base + bounded.pos
                        return
                    except _CORRUPTION_ERRORS as exc:
                        damage = (start, _describe_stop(exc, start, self._size))
                        break
                    end = base + bounded.pos
                    if isinstance(record, Chunk):
                        try:
                            inner = breakup_chunk(record, validate_crc=True)
                        except _CHUNK_ERRORS as exc:  # the chunk read whole: go on right after it
                            self.damaged.append((start, end, f"corrupt chunk at byte {start}: {exc}"))
                            self.end_offset = end
                            continue
                        self.end_offset = end
                        if in_data_section:
                            yield from inner
                        continue
                    self.end_offset = end
                    if isinstance(record, Header):
                        self.header = record
                    if isinstance(record, DataEnd):
                        in_data_section = False  # what follows is the (redundant) summary section
                    elif in_data_section:
                        yield record
                at, why = damage
                f.seek(at)
                if self.damaged and f.read(1) == bytes([_DATA_END_OPCODE]):
                    # the data section's CRC covers the damage skipped: all of it was read, and
                    # the summary section after it holds only indexes of it
                    self.end_offset = self._size
                    return
                nxt = self._next_chunk(f, at + 1) if in_data_section else None
                if nxt is None:
                    self.stop_reason = why
                    return
                self.damaged.append((at, nxt, why))
                self.end_offset = base = nxt
                resumed = True

    def _next_chunk(self, f: IO[bytes], offset: int) -> int | None:
        """The offset of the first intact Chunk record at or after ``offset``, or None."""
        size = self._size
        try:
            data = mmap.mmap(f.fileno(), size, access=mmap.ACCESS_READ)
        except (OSError, ValueError):
            return None
        with data:
            pos = offset
            while True:
                pos = data.find(b"\x06", pos)
                if pos < 0 or pos + _CHUNK_HEAD.size > size:
                    return None
                _op, length, t0, t1, _usize, _crc, clen = _CHUNK_HEAD.unpack_from(data, pos)
                head = pos + _CHUNK_HEAD.size
                body_fixed = 8 + 8 + 8 + 4 + 4 + clen + 8
                if (
                    clen <= 4
                    and data[head : head + clen] in _COMPRESSIONS
                    and t0 <= t1
                    and body_fixed <= length
                    and pos + 9 + length <= size
                    and head + clen + 8 <= size
                    and struct.unpack_from("<Q", data, head + clen)[0] == length - body_fixed
                ):
                    try:
                        chunk = _read_record_at(f, pos, size)
                        if isinstance(chunk, Chunk):
                            breakup_chunk(chunk, validate_crc=True)
                            return pos
                    except _CHUNK_ERRORS:
                        pass
                pos += 1


def _describe_stop(exc: BaseException, offset: int, size: int) -> str:
    """A user-facing reason for stopping at ``offset``."""
    if isinstance(exc, (EndOfFile, struct.error)):
        if offset >= size:
            return f"file ends at byte {size} without a footer"
        return f"incomplete record at byte {offset} (file ends at byte {size})"
    if isinstance(exc, RecordLengthLimitExceeded):
        return (
            f"incomplete record at byte {offset}: its length field reaches beyond the end of the "
            f"file at byte {size} (truncated, or a corrupt length)"
        )
    text = str(exc) or type(exc).__name__
    return f"unreadable record at byte {offset}: {text}"


def _channel_info(channel: Channel, schemas: Mapping[int, Schema]) -> ChannelInfo:
    schema = schemas.get(channel.schema_id)
    return ChannelInfo(
        topic=channel.topic,
        message_encoding=channel.message_encoding,
        schema_name=schema.name if schema else "",
        schema_encoding=schema.encoding if schema else "",
        schema_data=bytes(schema.data) if schema else b"",
        metadata=dict(channel.metadata),
    )


def _message(channel: ChannelInfo, message: Message) -> RecordedMessage:
    return RecordedMessage(
        topic=channel.topic,
        log_time_ns=message.log_time,
        publish_time_ns=message.publish_time,
        data=bytes(message.data),
        message_encoding=channel.message_encoding,
        channel_metadata=channel.metadata,
        schema_name=channel.schema_name,
        sequence=message.sequence,
    )


# ---------------------------------------------------------------------------------------- reader
class RecordingReader:
    """Read access to one recording; create it with :func:`open_recording`.

    Holds no open file: every query opens the file afresh, so the reader needs no closing.

    Attributes:
        path: the file.
        size_bytes: its size when opened [bytes]; reads never go beyond it.
        indexed: the summary and indexes are used (the file is complete).
        truncated: the file has no intact summary/footer, or ends in a partial or corrupt record.
        bytes_unreadable: bytes at the end of the file that could not be read [bytes].
        stop_reason: why streaming stopped early, or None.
        profile, library: from the Header record (``""`` if unreadable).
    """

    def __init__(self, path: pathlib.Path) -> None:
        self.path = pathlib.Path(path)
        self.size_bytes = _check_file(self.path)
        self._summary = _read_summary(self.path, self.size_bytes)
        self.profile = ""
        self.library = ""
        self.truncated = False
        self.bytes_unreadable = 0
        self.stop_reason: str | None = None
        self._topic_counts: dict[str, int] = {}
        self._channels: dict[str, ChannelInfo] = {}
        self._metadata: dict[str, dict[str, str]] = {}
        self.skipped_records = 0
        if self._summary is not None and not self._init_indexed(self._summary):
            self._summary = None  # summary intact but data damaged: stream what is readable
        self.indexed = self._summary is not None
        if self._summary is None:
            self._init_streamed()

    # --------------------------------------------------------------------------- set-up
    def _init_indexed(self, summary: Summary) -> bool:
        """Set up from the summary; False (nothing set) if header or metadata are unreadable."""
        metadata: dict[str, dict[str, str]] = {}
        try:
            with open(self.path, "rb") as f:
                header = _read_record_at(f, _MAGIC_SIZE, self.size_bytes)
                if not isinstance(header, Header):
                    return False
                for index in summary.metadata_indexes:
                    record = _read_record_at(f, index.offset, self.size_bytes)
                    if not isinstance(record, Metadata):
                        return False
                    metadata[record.name] = dict(record.metadata)
        except (*_CORRUPTION_ERRORS, OSError):
            return False
        self.profile, self.library = header.profile, header.library
        self._metadata = metadata
        stats = summary.statistics
        counts = stats.channel_message_counts if stats is not None else {}
        for channel_id, channel in summary.channels.items():
            info = _channel_info(channel, summary.schemas)
            self._channels.setdefault(channel.topic, info)
            count = counts.get(channel_id, 0)
            self._topic_counts[channel.topic] = self._topic_counts.get(channel.topic, 0) + count
        return True

    def _init_streamed(self) -> None:
        scan = _Scan(self.path, self.size_bytes)
        for _ in self._iter_streamed(scan, None, collect=True):
            pass
        self.truncated = not scan.complete
        self.bytes_unreadable = self.size_bytes - scan.end_offset
        self.stop_reason = scan.stop_reason
        if scan.header is not None:
            self.profile, self.library = scan.header.profile, scan.header.library

    def _iter_streamed(self, scan: _Scan, topics: frozenset[str] | None, *, collect: bool) -> Iterator[RecordedMessage]:
        """Stream the file's records; with ``collect`` fill counts, channels and metadata."""
        schemas: dict[int, Schema] = {}
        channels: dict[int, ChannelInfo] = {}
        for record in scan:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                if record.schema_id != 0 and record.schema_id not in schemas:
                    if collect:
                        self.skipped_records += 1
                    continue
                info = _channel_info(record, schemas)
                channels[record.id] = info
                if collect:
                    self._channels.setdefault(record.topic, info)
                    self._topic_counts.setdefault(record.topic, 0)
            elif isinstance(record, Message):
                info = channels.get(record.channel_id)
                if info is None:
                    if collect:
                        self.skipped_records += 1
                    continue
                if collect:
                    self._topic_counts[info.topic] += 1
                if topics is None or info.topic in topics:
                    yield _message(info, record)
            elif isinstance(record, Metadata) and collect:
                self._metadata[record.name] = dict(record.metadata)

    # --------------------------------------------------------------------------- queries
    def iter_messages(
        self,
        topics: Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RecordedMessage]:
        """Yield the messages (all, or of the given topics) in file order (not log-time order).

        ``start_ns`` / ``end_ns`` (log time, vehicle ns since the UNIX epoch, both inclusive)
        keep only the messages logged within them; a complete file then reads only the chunks
        whose span of log time (chunk index) meets them, a truncated one is still read whole.
        For a truncated file only the readable part is yielded, the same every time.

        Raises:
            RecordingError: a complete file turned out to have a corrupt chunk, or I/O failed.
        """
        wanted: frozenset[str] | None = None
        if topics is not None:
            wanted = frozenset([topics] if isinstance(topics, str) else topics)
        if self._summary is None:
            streamed = self._iter_streamed(_Scan(self.path, self.size_bytes), wanted, collect=False)
            if start_ns is None and end_ns is None:
                yield from streamed
                return
            lo = -1 if start_ns is None else start_ns
            hi = 2**64 if end_ns is None else end_ns
            yield from (m for m in streamed if lo <= m.log_time_ns <= hi)
            return
        yield from self._iter_indexed(self._summary, wanted, start_ns, end_ns)

    def message_times(self, topic: str) -> list[int] | None:
        """The log times [ns, vehicle time since the UNIX epoch] of every message on ``topic``,
        sorted, read from the chunks' message indexes alone (no chunk is decompressed).

        None when the file has no usable index for it: a truncated file (no summary), chunks
        written without message indexes, or a message index that does not check out (wrong
        record, channel or length); read the messages themselves then.  ``[]``: no message
        on ``topic``.
        """
        summary = self._summary
        if summary is None:
            return None
        ids = {cid for cid, ch in summary.channels.items() if ch.topic == topic}
        times: list[int] = []
        if not ids:
            return times
        try:
            with open(self.path, "rb") as f:
                for chunk_index in summary.chunk_indexes:
                    offsets = chunk_index.message_index_offsets
                    if not offsets:
                        return None  # a chunk without message indexes: it may hold the topic
                    for cid in ids & offsets.keys():
                        got = self._index_times(f, offsets[cid], cid)
                        if got is None:
                            return None
                        times.extend(got)
        except OSError:
            return None
        times.sort()
        return times

    def _index_times(self, f: IO[bytes], offset: int, channel_id: int) -> list[int] | None:
        """The log times of the MessageIndex record at ``offset`` for ``channel_id`` [ns], or
        None if there is no such intact record there."""
        head_size = _MESSAGE_INDEX_HEAD.size
        if not _MAGIC_SIZE <= offset <= self.size_bytes - head_size:
            return None
        f.seek(offset)
        head = f.read(head_size)
        if len(head) != head_size:
            return None
        opcode, length, cid, records_len = _MESSAGE_INDEX_HEAD.unpack(head)
        if (
            opcode != _MESSAGE_INDEX_OPCODE
            or cid != channel_id
            or records_len % 16
            or length != 2 + 4 + records_len
            or offset + head_size + records_len > self.size_bytes
        ):
            return None
        body = f.read(records_len)
        if len(body) != records_len:
            return None
        pairs = struct.unpack(f"<{records_len // 8}Q", body)  # (log time, offset in the chunk) each
        return list(pairs[0::2])

    def _iter_indexed(
        self,
        summary: Summary,
        wanted: frozenset[str] | None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[RecordedMessage]:
        """Messages of a complete file, chunk by chunk through the chunk indexes (file order);
        chunks without a wanted topic (per their message indexes) or outside the span of log
        time [start_ns, end_ns] (per their chunk index) are skipped unread."""
        infos = {cid: _channel_info(ch, summary.schemas) for cid, ch in summary.channels.items()}
        chunk_indexes = sorted(summary.chunk_indexes, key=lambda ci: ci.chunk_start_offset)
        lo = -1 if start_ns is None else start_ns
        hi = 2**64 if end_ns is None else end_ns
        timed = start_ns is not None or end_ns is not None
        try:
            with open(self.path, "rb") as f:
                for chunk_index in chunk_indexes:
                    ids = chunk_index.message_index_offsets
                    if (
                        wanted is not None
                        and ids
                        and not any(cid in infos and infos[cid].topic in wanted for cid in ids)
                    ):
                        continue
                    if timed and (chunk_index.message_end_time < lo or chunk_index.message_start_time > hi):
                        continue
                    chunk = _read_record_at(f, chunk_index.chunk_start_offset, self.size_bytes)
                    if not isinstance(chunk, Chunk):
                        raise McapError(f"no chunk at byte {chunk_index.chunk_start_offset} (index is stale)")
                    for record in breakup_chunk(chunk, validate_crc=True):
                        if not isinstance(record, Message):
                            continue
                        info = infos[record.channel_id]
                        if (wanted is None or info.topic in wanted) and lo <= record.log_time <= hi:
                            yield _message(info, record)
        except (*_CHUNK_ERRORS, OSError) as exc:
            raise RecordingError(
                f"recording {self.path} has a corrupt chunk ({exc}); `gcs-planner recover "
                f"{self.path}` keeps every intact chunk"
            ) from exc

    def topics(self) -> dict[str, int]:
        """Topic -> number of (readable) messages."""
        return dict(self._topic_counts)

    def channels(self) -> dict[str, ChannelInfo]:
        """Topic -> channel description (encodings, schema, metadata)."""
        return dict(self._channels)

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata record name -> key/values (the last record of a name wins)."""
        return {name: dict(values) for name, values in self._metadata.items()}

    @property
    def message_count(self) -> int:
        """Number of readable messages."""
        return sum(self._topic_counts.values())

    def __repr__(self) -> str:
        return (
            f"RecordingReader({str(self.path)!r}, messages={self.message_count}, "
            f"indexed={self.indexed}, truncated={self.truncated}, "
            f"bytes_unreadable={self.bytes_unreadable})"
        )


def open_recording(path: pathlib.Path | str) -> RecordingReader:
    """Open a recording for reading; complete files via the index, others by streaming.

    Raises:
        RecordingError: the file is missing, empty, shorter than the MCAP magic or not MCAP.
    """
    return RecordingReader(pathlib.Path(path))
