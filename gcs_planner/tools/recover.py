"""Recovery of a recording a killed or starved process left behind (``gcs-planner recover``).

:func:`recover` rewrites every readable record (schemas, channels, messages, metadata,
attachments) of a possibly truncated or damaged MCAP file into a new, valid, indexed file, with
the states the vehicle's onboard log (:mod:`sitl_aircraft.onboard_log`) holds after the last
one recorded.  The source is never modified.  It reads the file the way
:mod:`gcs_planner.log.reader` does (stopping cleanly at the first incomplete record, skipping
damaged chunks).
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import struct
from collections.abc import Iterator
from typing import Any, Final

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, McapRecord, Message, Metadata, Schema
from mcap.writer import CompressionType, IndexType, Writer

from gcs_planner.link import BadTelemetry, state_from_msg
from gcs_planner.log.encoding import dumps, frame_payload, to_jsonable
from gcs_planner.log.reader import RecordingError, _check_file, _read_summary, _Scan
from gcs_planner.log.schemas import FRAME_SCHEMA, KNOWN_TOPICS
from gcs_planner.log.topics import DOWNLINK_TOPIC
from sitl_aircraft.dialect import hale

__all__ = ["RecoveryReport", "recover"]


@dataclasses.dataclass(frozen=True)
class RecoveryReport:
    """Outcome of :func:`recover`.

    Attributes:
        src, dst: source and written file.
        source_truncated: the source had no valid summary/footer or ended in a partial record.
        messages_recovered: messages written to ``dst``.
        bytes_lost: bytes at the end of ``src`` that could not be read (partial or corrupt records,
            including a damaged summary section, which holds only redundant index data).
        channels, schemas, metadata_records, attachments: records written to ``dst``.
        skipped_records: readable records that could not be carried over (a message whose channel
            or a channel whose schema is not in the readable part of the file).
        stop_reason: why reading ``src`` stopped early, or None.
        damaged: the corrupt spans skipped in the middle of ``src``, each ``"bytes A-B: why"``
            (reading went on at the next intact chunk after each).
        bytes_damaged: bytes in those spans (also in ``bytes_lost``).
        messages_lost: messages of ``src`` not recovered, when its intact summary says how many
            it holds; else None.
        onboard: the vehicle's onboard log merged, or None.
        onboard_states: states taken from it (those after the last recorded one), each written
            on ``/telemetry/state`` with its frame on ``/mavlink/downlink``.
    """

    src: pathlib.Path
    dst: pathlib.Path
    source_truncated: bool
    messages_recovered: int
    bytes_lost: int
    channels: int
    schemas: int
    metadata_records: int
    attachments: int
    skipped_records: int
    stop_reason: str | None
    damaged: tuple[str, ...] = ()
    bytes_damaged: int = 0
    messages_lost: int | None = None
    onboard: pathlib.Path | None = None
    onboard_states: int = 0


def recover(
    src: pathlib.Path | str,
    dst: pathlib.Path | str,
    *,
    overwrite: bool = False,
    compression: CompressionType = CompressionType.ZSTD,
    onboard: pathlib.Path | str | None = None,
) -> RecoveryReport:
    """Rewrite the readable part of ``src`` (possibly truncated) into a valid, indexed ``dst``.

    ``onboard``: the vehicle's onboard log (:mod:`sitl_aircraft.onboard_log`; default
    ``src`` with the suffix ``.onboard`` when that exists): its HALE_STATEs after the last state
    recorded in ``src`` are added (``/telemetry/state`` and their frames on
    ``/mavlink/downlink``, log time the state's time, publish time 0: the ground station never
    received them) with an ``/events`` record saying so; an unreadable or foreign log is
    reported in ``stop_reason`` terms by :class:`RecordingError`.

    Schemas, channels, messages (in file order, with their log/publish times and sequence numbers),
    metadata and attachments are carried over; the header profile is kept and the library string
    notes the recovery. ``src`` is never modified. ``dst`` is written to a temporary file next to
    it and renamed into place when complete.

    Raises:
        RecordingError: ``src`` is missing/empty/not MCAP, ``dst`` is ``src`` or exists (unless
            ``overwrite``), or writing ``dst`` failed.
    """
    src_path, dst_path = pathlib.Path(src), pathlib.Path(dst)
    size = _check_file(src_path)
    try:
        same = dst_path.exists() and os.path.samefile(src_path, dst_path)
    except OSError:
        same = False
    if same or src_path.resolve() == dst_path.resolve():
        raise RecordingError(f"recover: destination {dst_path} is the source file; choose another")
    if dst_path.exists() and not overwrite:
        raise RecordingError(f"recover: destination {dst_path} exists; pass overwrite=True")

    onboard_path = pathlib.Path(onboard) if onboard is not None else src_path.with_suffix(".onboard")
    onboard_frames = _onboard_frames(onboard_path) if onboard is not None or onboard_path.exists() else None
    scan = _Scan(src_path, size)
    summary = _read_summary(src_path, size)  # an intact summary's channels and schemas fill in damaged ones
    tmp_path = dst_path.with_name(dst_path.name + ".recovering")
    counts = {"messages": 0, "channels": 0, "schemas": 0, "metadata": 0, "attachments": 0}
    skipped = 0
    try:
        dst_path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp_path, "wb") as out:
            writer = Writer(
                out,
                compression=compression,
                index_types=IndexType.ALL,
                enable_crcs=True,
                enable_data_crcs=True,
            )
            records = iter(scan)
            first = next(records, None)
            header = scan.header
            profile = header.profile if header else ""
            library = header.library if header else "unknown"
            library += "; recovered by gcs_planner.log.reader"
            writer.start(profile=profile, library=library)
            schema_map: dict[int, int] = {0: 0}
            channel_map: dict[int, int] = {}
            topic_ids: dict[str, int] = {}  # topic -> channel id in dst
            last_state_ns = -1
            pending = [] if first is None else [first]
            for record in _chain(pending, records):
                if isinstance(record, Schema):
                    if record.id not in schema_map:
                        schema_map[record.id] = writer.register_schema(record.name, record.encoding, bytes(record.data))
                        counts["schemas"] += 1
                elif isinstance(record, Channel):
                    if record.id in channel_map:
                        continue
                    if record.schema_id not in schema_map:
                        skipped += 1
                        continue
                    channel_map[record.id] = writer.register_channel(
                        record.topic,
                        record.message_encoding,
                        schema_map[record.schema_id],
                        dict(record.metadata),
                    )
                    topic_ids.setdefault(record.topic, channel_map[record.id])
                    counts["channels"] += 1
                elif isinstance(record, Message):
                    channel_id = channel_map.get(record.channel_id)
                    if channel_id is None and summary is not None and record.channel_id in summary.channels:
                        # its Channel record was in a damaged chunk: the intact summary repeats it
                        ch = summary.channels[record.channel_id]
                        sc = summary.schemas.get(ch.schema_id)
                        if ch.schema_id not in schema_map and sc is not None:
                            schema_map[sc.id] = writer.register_schema(sc.name, sc.encoding, bytes(sc.data))
                            counts["schemas"] += 1
                        if ch.schema_id in schema_map:
                            channel_id = channel_map[ch.id] = writer.register_channel(
                                ch.topic, ch.message_encoding, schema_map[ch.schema_id], dict(ch.metadata)
                            )
                            topic_ids.setdefault(ch.topic, channel_id)
                            counts["channels"] += 1
                    if channel_id is None:
                        skipped += 1
                        continue
                    writer.add_message(
                        channel_id,
                        record.log_time,
                        bytes(record.data),
                        record.publish_time,
                        record.sequence,
                    )
                    counts["messages"] += 1
                    if channel_id == topic_ids.get(_STATE_TOPIC):
                        last_state_ns = max(last_state_ns, record.log_time)
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                    counts["metadata"] += 1
                elif isinstance(record, Attachment):
                    writer.add_attachment(
                        record.create_time,
                        record.log_time,
                        record.name,
                        record.media_type,
                        bytes(record.data),
                    )
                    counts["attachments"] += 1
            merged = 0
            if onboard_frames:
                merged = _merge_onboard(writer, topic_ids, onboard_frames, last_state_ns, onboard_path)
                counts["messages"] += 2 * merged + (1 if merged else 0)  # states, their frames, one event
            writer.finish()
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp_path, dst_path)
    except (McapError, OSError) as exc:
        tmp_path.unlink(missing_ok=True)
        raise RecordingError(f"recover: writing {dst_path} from {src_path} failed: {exc}") from exc
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    return RecoveryReport(
        src=src_path,
        dst=dst_path,
        source_truncated=not (scan.complete or (summary is not None and scan.stop_reason is None)),
        messages_recovered=counts["messages"],
        bytes_lost=size - scan.end_offset + scan.bytes_damaged,
        channels=counts["channels"],
        schemas=counts["schemas"],
        metadata_records=counts["metadata"],
        attachments=counts["attachments"],
        skipped_records=skipped,
        stop_reason=scan.stop_reason,
        damaged=tuple(f"bytes {a}-{b}: {why}" for a, b, why in scan.damaged),
        bytes_damaged=scan.bytes_damaged,
        messages_lost=(
            max(0, summary.statistics.message_count - (counts["messages"] - 2 * merged - (1 if merged else 0)))
            if summary is not None and summary.statistics is not None
            else None
        ),
        onboard=onboard_path if onboard_frames is not None else None,
        onboard_states=merged,
    )


_STATE_TOPIC: Final = "/telemetry/state"


def _onboard_frames(path: pathlib.Path) -> list[bytes]:
    """The frames of the onboard log ``path`` (:func:`sitl_aircraft.onboard_log.read_frames`)."""
    from sitl_aircraft.onboard_log import read_frames

    try:
        return read_frames(path)
    except (OSError, ValueError) as exc:
        raise RecordingError(f"recover: cannot read the onboard log {path}: {exc}") from exc


def _merge_onboard(
    writer: Writer, topic_ids: dict[str, int], frames: list[bytes], last_state_ns: int, path: pathlib.Path
) -> int:
    """Add the onboard log's HALE_STATEs after ``last_state_ns`` (ns of vehicle time) to
    ``writer``; the number added.  Frames that do not parse or hold no plausible state are
    skipped."""

    def channel(topic: str, schema: Any, metadata: dict[str, str]) -> int:
        if topic not in topic_ids:
            sid = writer.register_schema(schema.name, "jsonschema", schema.encoded())
            topic_ids[topic] = writer.register_channel(topic, "json", sid, metadata)
        return topic_ids[topic]

    parser = hale.MAVLink(None, 255, 190)
    parser.robust_parsing = True
    states = []
    for raw in frames:
        parser.buf, parser.buf_index, parser.expected_length = bytearray(), 0, hale.HEADER_LEN_V1 + 2
        try:
            msgs = parser.parse_buffer(raw) or []
        except (hale.MAVError, struct.error):
            continue
        for m in msgs:
            if m.get_msgId() != hale.MAVLINK_MSG_ID_HALE_STATE:
                continue
            try:
                st = state_from_msg(m)
            except BadTelemetry:
                continue
            t_ns = int(round(st.t * 1e9))
            if t_ns > last_state_ns:
                states.append((t_ns, st, raw))
    if not states:
        return 0
    sc = channel(_STATE_TOPIC, KNOWN_TOPICS[_STATE_TOPIC], {})
    dc = channel(DOWNLINK_TOPIC, FRAME_SCHEMA, {"dialect": "hale", "direction": "downlink", "mavlink_version": "2"})
    last, n = last_state_ns, 0
    for t_ns, st, raw in states:
        if t_ns <= last:  # a held state repeated (or a restart's earlier times): once, in order
            continue
        last, n = t_ns, n + 1
        writer.add_message(sc, t_ns, dumps(to_jsonable(st.as_dict())), 0)
        writer.add_message(dc, t_ns, frame_payload(raw), 0)
    ec = channel("/events", KNOWN_TOPICS["/events"], {})
    text = (
        f"{n} states up to {(last - states[0][0]) / 1e9:.0f} s of vehicle time after the recording's last from the "
        f"vehicle's onboard log {path.name} (flown after the last state this recording held)"
    )
    writer.add_message(ec, last, dumps({"kind": "recover", "text": text, "severity": "warning", "data": {}}), 0)
    return n


def _chain(first: list[McapRecord], rest: Iterator[McapRecord]) -> Iterator[McapRecord]:
    """``first`` then ``rest`` (keeps the already-pulled first record in the stream)."""
    yield from first
    yield from rest
