"""Tests of the MCAP recorder (gcs_planner.log.writer) and reader/recovery (gcs_planner.log.reader).

Write-read-compare in the style of pyulog: write known frames and payloads, read them back and
compare; then kill (do not close) a recorder, chop files at many offsets and corrupt them, and
check that reading never fails unexpectedly and recovery yields valid files.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import pathlib
import threading

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Message
from mcap.stream_reader import breakup_chunk

from gcs_planner.log.reader import RecordingError, _read_record_at, open_recording
from gcs_planner.log.writer import (
    DOWNLINK_TOPIC,
    KNOWN_TOPICS,
    LOCATION_TOPIC,
    UPLINK_TOPIC,
    Recorder,
    RecorderClosedError,
    RecorderError,
    to_jsonable,
)
from gcs_planner.tools.recover import recover

T0_S = 1_750_000_000.0  # vehicle time of the first message [s since the UNIX epoch]


def frame(i: int) -> bytes:
    """A fake MAVLink 2 frame (content is opaque to the recorder)."""
    return bytes([0xFD, 9, 0, 0, i % 256, 1, 1, 0, 0, 0]) + i.to_bytes(4, "little") + b"\x00" * 11


@dataclasses.dataclass(frozen=True)
class SolveStats:
    status: str
    iterations: int
    cost: float


def write_sample(path: pathlib.Path, n: int = 300, **kwargs: object) -> dict[str, list[object]]:
    """Write a closed recording with frames, JSON topics and locations; return what was written
    as topic -> list of (log_time_ns, payload)."""
    expected: dict[str, list[object]] = {}
    with Recorder(path, **kwargs) as rec:  # type: ignore[arg-type]
        for i in range(n):
            t = T0_S + 0.1 * i
            rec.write_frame("downlink", frame(i), t, t_wall_ns=1_000 + i)
            expected.setdefault(DOWNLINK_TOPIC, []).append((round(t * 1e9), frame(i)))
            if i % 3 == 0:
                rec.write_frame("uplink", frame(10_000 + i), t)
                expected.setdefault(UPLINK_TOPIC, []).append((round(t * 1e9), frame(10_000 + i)))
            if i % 10 == 0:
                payload = {"V": 25.0 + i, "alpha": float("nan"), "h": np.float64(18e3), "i": i}
                rec.write("/telemetry/state", payload, t)
                expected.setdefault("/telemetry/state", []).append(
                    (round(t * 1e9), {"V": 25.0 + i, "alpha": None, "h": 18e3, "i": i})
                )
                rec.write_location(47.0 + 1e-4 * i, 8.5, 18_000.0, t)
                expected.setdefault(LOCATION_TOPIC, []).append((round(t * 1e9), 47.0 + 1e-4 * i))
    return expected


# ------------------------------------------------------------------------------ write-read-compare
def test_write_read_compare(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "sub" / "run.mcap"  # parent directory is created
    n_solve = 3
    with Recorder(path, dialect="hale_test") as rec:
        t = T0_S
        rec.write_frame("downlink", frame(1), t, t_wall_ns=123)
        rec.write_frame("uplink", frame(2), t + 0.5, t_wall_ns=456)
        rec.write(
            "/telemetry/state",
            {
                "V": np.float32(25.5),
                "gamma": float("nan"),
                "E_kWh": float("inf"),
                "x": np.array([1.0, np.nan, 3.0]),
                "n": np.int64(7),
                "ok": np.bool_(True),
                "nested": {"a": (1, 2), "b": None},
            },
            t + 1.0,
        )
        for k in range(n_solve):
            rec.write("/planner/solve", SolveStats("Solve_Succeeded", 20 + k, 1.5), t + 2.0 + k)
        rec.write("/custom/thing", {"hello": "world"}, t + 3.0)
        rec.write_location(47.25, 8.5, 18_000.0, t + 4.0)
        rec.add_metadata("run", {"preset": "table1"})
        stats = rec.stats
        assert stats.messages_by_topic["/planner/solve"] == n_solve
        assert stats.messages_total == 5 + n_solve

    rr = open_recording(path)
    assert rr.indexed and not rr.truncated and rr.bytes_unreadable == 0
    assert rr.topics() == {
        DOWNLINK_TOPIC: 1,
        UPLINK_TOPIC: 1,
        "/telemetry/state": 1,
        "/planner/solve": n_solve,
        "/custom/thing": 1,
        LOCATION_TOPIC: 1,
    }
    assert "hale-gcs" in rr.library
    md = rr.metadata()
    assert md["run"] == {"preset": "table1"}
    for key in ("python", "numpy", "pymavlink", "mcap", "hale-gcs"):
        assert md["versions"][key]

    msgs = {}
    for m in rr.iter_messages():
        msgs.setdefault(m.topic, []).append(m)
    down, up = msgs[DOWNLINK_TOPIC][0], msgs[UPLINK_TOPIC][0]
    assert down.frame == frame(1) and up.frame == frame(2)
    assert down.log_time_ns == round(T0_S * 1e9) and down.publish_time_ns == 123
    assert up.log_time_ns == round((T0_S + 0.5) * 1e9) and up.publish_time_ns == 456
    assert down.message_encoding == "json" and down.schema_name == "hale.MavlinkFrame"
    assert set(down.json()) == {"frame", "msgid", "sysid", "compid"}  # the frame base64, its header's ids
    assert down.channel_metadata["dialect"] == "hale_test"
    assert down.channel_metadata["direction"] == "downlink"
    assert up.channel_metadata["direction"] == "uplink"

    state = msgs["/telemetry/state"][0]
    assert state.message_encoding == "json"
    assert state.schema_name == KNOWN_TOPICS["/telemetry/state"].name
    assert state.json() == {
        "V": 25.5,
        "gamma": None,
        "E_kWh": None,
        "x": [1.0, None, 3.0],
        "n": 7,
        "ok": True,
        "nested": {"a": [1, 2], "b": None},
    }
    assert [m.json()["iterations"] for m in msgs["/planner/solve"]] == [20, 21, 22]
    assert msgs["/planner/solve"][0].schema_name == "hale.SolveStats"
    assert msgs["/custom/thing"][0].schema_name == "hale.Untyped"
    assert (
        json.loads(rr.channels()["/custom/thing"].schema_data)["properties"] == {}
    )  # Foxglove reads an object with properties

    loc = msgs[LOCATION_TOPIC][0]
    assert loc.schema_name == "foxglove.LocationFix"
    fix = loc.json()
    assert fix["latitude"] == 47.25 and fix["longitude"] == 8.5 and fix["altitude"] == 18_000.0
    assert fix["timestamp"] == {"sec": int(T0_S) + 4, "nsec": 0}
    assert fix["position_covariance"] == [0.0] * 9 and fix["position_covariance_type"] == 0

    channels = rr.channels()
    assert channels[LOCATION_TOPIC].schema_encoding == "jsonschema"
    schema = json.loads(channels[LOCATION_TOPIC].schema_data)
    assert set(schema["properties"]) >= {
        "timestamp",
        "frame_id",
        "latitude",
        "longitude",
        "altitude",
        "position_covariance",
        "position_covariance_type",
    }  # fmt: skip  (the published definition's fields; tests/test_foxglove_schemas.py validates)

    # topic filter
    assert [m.topic for m in rr.iter_messages([UPLINK_TOPIC])] == [UPLINK_TOPIC]
    assert [m.topic for m in rr.iter_messages(LOCATION_TOPIC)] == [LOCATION_TOPIC]


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_valid_for_official_reader(tmp_path: pathlib.Path, compression: str) -> None:
    path = tmp_path / "run.mcap"
    expected = write_sample(path, compression=compression, chunk_size_bytes=2048)
    n_expected = sum(len(v) for v in expected.values())
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == n_expected
        assert len(summary.chunk_indexes) > 1  # chunks were cut
        assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
        encodings = {ch.topic: ch.message_encoding for ch in summary.channels.values()}
        assert encodings[DOWNLINK_TOPIC] == "json" and encodings[LOCATION_TOPIC] == "json"
        assert {s.name for s in summary.schemas.values()} == {
            "hale.MavlinkFrame",
            "hale.VehicleState",
            "foxglove.LocationFix",
        }
        got = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages()]
    assert len(got) == n_expected
    frames = [(t, base64.b64decode(json.loads(d)["frame"])) for topic, t, d in got if topic == DOWNLINK_TOPIC]
    assert frames == expected[DOWNLINK_TOPIC]
    # a linear read validating chunk and data-section CRCs also works
    with open(path, "rb") as f:
        assert sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages()) == n_expected


def test_vehicle_time_going_backwards(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "restart.mcap"
    times = [T0_S + 100.0, T0_S + 101.0, T0_S + 3.0, T0_S + 4.0]  # vehicle restarted after 101 s
    with Recorder(path, flush_period_s=1.0) as rec:
        for i, t in enumerate(times):
            rec.write("/events", {"i": i}, t)
            rec.write_frame("downlink", frame(i), t)
    rr = open_recording(path)
    events = [(m.log_time_ns, m.json()["i"]) for m in rr.iter_messages(["/events"])]
    assert events == [(round(t * 1e9), i) for i, t in enumerate(times)]  # file order is kept
    frames = [m.log_time_ns for m in rr.iter_messages([DOWNLINK_TOPIC])]
    assert frames == [round(t * 1e9) for t in times]


# ------------------------------------------------------------------------------ flushing / kill
def test_killed_process_loses_at_most_flush_period(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "killed.mcap"
    flush_period_s, margin_s, rate_hz = 5.0, 0.5, 10.0
    rec = Recorder(path, flush_period_s=flush_period_s)
    try:
        n = int(62.3 * rate_hz)  # ends between two flushes (one is due every 5 s)
        written = []
        for i in range(n + 1):
            t = T0_S + i / rate_hz
            rec.write_frame("downlink", frame(i), t)
            rec.write("/telemetry/state", {"i": i}, t)
            written.append(round(t * 1e9))
        # simulate a kill: the recorder is not closed, take the bytes that reached the OS as-is
        copy = tmp_path / "copy.mcap"
        copy.write_bytes(path.read_bytes())
    finally:
        rec.close()

    rr = open_recording(copy)
    assert rr.truncated and not rr.indexed
    t_last_ns = written[-1]
    horizon_ns = t_last_ns - round((flush_period_s + margin_s) * 1e9)
    must_have = {t for t in written if t <= horizon_ns}
    got_frames = {m.log_time_ns for m in rr.iter_messages([DOWNLINK_TOPIC])}
    got_state = {m.log_time_ns for m in rr.iter_messages(["/telemetry/state"])}
    assert must_have <= got_frames and must_have <= got_state
    assert len(got_frames) < len(written)  # the unflushed tail is indeed missing
    assert rr.metadata()["versions"]["mcap"]
    # the copy recovers into a valid indexed file
    fixed = tmp_path / "fixed.mcap"
    report = recover(copy, fixed)
    assert report.source_truncated and report.messages_recovered == rr.message_count
    assert open_recording(fixed).indexed


def test_cadence_is_vehicle_time(tmp_path: pathlib.Path) -> None:
    with Recorder(tmp_path / "cad.mcap", flush_period_s=5.0) as rec:
        for i in range(201):  # 20 s of vehicle time at 10 Hz, written in far less wall time
            rec.write_frame("downlink", frame(i), T0_S + 0.1 * i)
        flushes = rec.stats.flushes
        assert rec.stats.last_flush_vehicle_s == pytest.approx(T0_S + 20.0)
    assert 3 <= flushes <= 5


# ------------------------------------------------------------------------------ truncation
def test_truncation_at_many_offsets(tmp_path: pathlib.Path) -> None:
    src = tmp_path / "full.mcap"
    write_sample(src, n=200, chunk_size_bytes=1024)
    data = src.read_bytes()
    full = [(m.topic, m.log_time_ns, m.data) for m in open_recording(src).iter_messages()]
    offsets = sorted({*range(0, 10), *np.linspace(10, len(data) - 1, 20).astype(int).tolist()})
    previous, fewer = 0, False
    for k, cut in enumerate(offsets):
        chopped = tmp_path / f"cut_{cut}.mcap"
        chopped.write_bytes(data[:cut])
        if cut < 8:
            with pytest.raises(RecordingError, match=str(chopped)):
                open_recording(chopped)
            continue
        rr = open_recording(chopped)
        assert rr.truncated and not rr.indexed
        assert 0 <= rr.bytes_unreadable <= cut - 8
        streamed = [(m.topic, m.log_time_ns, m.data) for m in rr.iter_messages()]
        assert streamed == full[: len(streamed)]  # a prefix of the original, in file order
        assert len(streamed) >= previous  # more bytes never give fewer messages
        assert len(streamed) == rr.message_count == sum(rr.topics().values())
        previous = len(streamed)
        fewer = fewer or len(streamed) < len(full)

        fixed = tmp_path / f"fixed_{k}.mcap"
        report = recover(chopped, fixed)
        assert report.source_truncated and report.messages_recovered == len(streamed)
        assert report.bytes_lost == rr.bytes_unreadable
        with open(fixed, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            messages = reader.iter_messages(log_time_order=False)
            got = [(ch.topic, m.log_time, m.data) for _, ch, m in messages]
        assert got == streamed
        assert chopped.read_bytes() == data[:cut]  # source untouched
    assert fewer and previous == len(full)  # a cut in the summary loses no message


def test_a_corrupt_chunk_costs_only_its_own_messages(tmp_path: pathlib.Path) -> None:
    src = tmp_path / "full.mcap"
    write_sample(src, n=200, chunk_size_bytes=1024)
    total = open_recording(src).message_count
    with open(src, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[len(summary.chunk_indexes) // 2]
    data = bytearray(src.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 5] ^= 0xFF  # in its compressed data
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    rr = open_recording(bad)  # the summary is intact: opened through the index
    assert rr.indexed
    with pytest.raises(RecordingError, match="recover"):
        list(rr.iter_messages())  # the chunk fails its CRC
    report = recover(bad, tmp_path / "fixed.mcap")
    with open(src, "rb") as f:  # the messages of the damaged chunk, read from the intact original
        lost = sum(
            1
            for r in breakup_chunk(_read_record_at(f, chunk.chunk_start_offset, src.stat().st_size))
            if isinstance(r, Message)
        )
    assert not report.source_truncated and report.stop_reason is None
    assert len(report.damaged) == 1 and "chunk" in report.damaged[0] and report.bytes_damaged == chunk.chunk_length
    assert report.messages_recovered == total - lost and report.messages_lost == lost > 0
    assert open_recording(tmp_path / "fixed.mcap").message_count == report.messages_recovered


def test_recover_complete_file_is_lossless(tmp_path: pathlib.Path) -> None:
    src = tmp_path / "full.mcap"
    write_sample(src, n=50)
    report = recover(src, tmp_path / "copy.mcap")
    assert not report.source_truncated and report.bytes_lost == 0
    a, b = open_recording(src), open_recording(tmp_path / "copy.mcap")
    assert a.topics() == b.topics() and a.metadata() == b.metadata()
    assert [m.data for m in a.iter_messages()] == [m.data for m in b.iter_messages()]
    with pytest.raises(RecordingError, match="exists"):
        recover(src, tmp_path / "copy.mcap")
    with pytest.raises(RecordingError, match="source"):
        recover(src, src, overwrite=True)


# ------------------------------------------------------------------------------ bad files
def test_not_mcap_files(tmp_path: pathlib.Path) -> None:
    missing = tmp_path / "missing.mcap"
    with pytest.raises(RecordingError, match=f"{missing}.*does not exist"):
        open_recording(missing)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(RecordingError, match=f"{empty}.*empty"):
        open_recording(empty)
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an mcap file at all" * 10)
    with pytest.raises(RecordingError, match=f"{garbage}.*not an MCAP file"):
        open_recording(garbage)
    with pytest.raises(RecordingError, match=str(garbage)):
        recover(garbage, tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()
    with pytest.raises(RecordingError, match=str(missing)):
        recover(missing, tmp_path / "out.mcap")


# ------------------------------------------------------------------------------ recorder API
def test_recorder_errors_and_idempotent_close(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "r.mcap"
    rec = Recorder(path)
    with pytest.raises(RecorderError, match="direction"):
        rec.write_frame("sideways", frame(0), T0_S)  # type: ignore[arg-type]
    with pytest.raises(RecorderError, match="t_vehicle_s"):
        rec.write("/events", {"a": 1}, float("nan"))
    with pytest.raises(RecorderError, match="t_vehicle_s"):
        rec.write("/events", {"a": 1}, -1.0)
    with pytest.raises(RecorderError, match="reserved"):
        rec.write(DOWNLINK_TOPIC, {"a": 1}, T0_S)
    with pytest.raises(RecorderError, match="cannot serialize"):
        rec.write("/events", {"a": object()}, T0_S)
    with pytest.raises(RecorderError, match="latitude|lat_deg"):
        rec.write_location(float("nan"), 8.0, 0.0, T0_S)
    with pytest.raises(RecorderError, match="strings"):
        rec.add_metadata("bad", {"k": 1})  # type: ignore[dict-item]
    rec.write("/events", {"a": 1}, T0_S)
    rec.close()
    rec.close()  # idempotent
    assert rec.closed and rec.stats.closed
    with pytest.raises(RecorderClosedError, match=str(path)):
        rec.write("/events", {"a": 2}, T0_S)
    with pytest.raises(RecorderClosedError):
        rec.write_frame("uplink", frame(0), T0_S)
    with pytest.raises(RecorderError, match="exists"):
        Recorder(path)
    assert open_recording(path).topics() == {"/events": 1}
    with Recorder(path, overwrite=True) as rec2:
        rec2.write("/events", {"a": 3}, T0_S)
    with pytest.raises(RecorderError, match="compression"):
        Recorder(tmp_path / "x.mcap", compression="gzip")  # type: ignore[arg-type]


def test_two_threads(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "threads.mcap"
    n = 500
    with Recorder(path, flush_period_s=0.5, chunk_size_bytes=4096) as rec:

        def worker(direction: str) -> None:
            for i in range(n):
                rec.write_frame(direction, frame(i), T0_S + 0.01 * i)  # type: ignore[arg-type]
                rec.write(f"/thread/{direction}", {"i": i}, T0_S + 0.01 * i)

        threads = [threading.Thread(target=worker, args=(d,)) for d in ("downlink", "uplink")]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    rr = open_recording(path)
    assert rr.topics() == {
        DOWNLINK_TOPIC: n, UPLINK_TOPIC: n, "/thread/downlink": n, "/thread/uplink": n,
    }  # fmt: skip
    seqs = [m.sequence for m in rr.iter_messages(["/thread/uplink"])]
    assert seqs == list(range(n))


def test_to_jsonable() -> None:
    @dataclasses.dataclass
    class Inner:
        a: float
        b: np.ndarray

    out = to_jsonable({"x": Inner(math.inf, np.array([[1, 2], [3, 4]])), 3: np.float32(-np.inf)})
    assert out == {"x": {"a": None, "b": [[1, 2], [3, 4]]}, "3": None}
    assert json.dumps(out, allow_nan=False)


def test_frame_messages_carry_the_frame_and_its_header_ids(tmp_path: pathlib.Path) -> None:
    """docs/recording.md, "The raw MAVLink frames": the bytes exactly, base64, with the ids of
    the frame's header; the channel metadata names the dialect, direction and MAVLink version."""
    from pymavlink.dialects.v20 import common

    mav = common.MAVLink(None, srcSystem=7, srcComponent=190)
    raw = bytes(mav.global_position_int_encode(1, 2, 3, 4, 5, 6, 7, 8, 9).pack(mav))
    with Recorder(tmp_path / "f.mcap") as rec:
        rec.write_frame("uplink", raw, T0_S)
        rec.write_frame("uplink", b"\x01\x02", T0_S)  # not a MAVLink frame: kept, without ids
    msgs = list(open_recording(tmp_path / "f.mcap").iter_messages([UPLINK_TOPIC]))
    assert msgs[0].json() == {"frame": base64.b64encode(raw).decode(), "msgid": 33, "sysid": 7, "compid": 190}
    assert msgs[0].frame == raw and msgs[1].frame == b"\x01\x02" and set(msgs[1].json()) == {"frame"}
    assert msgs[0].channel_metadata == {"dialect": "hale", "direction": "uplink", "mavlink_version": "2"}


# ------------------------------------------------------------------------------ disk full
def test_disk_full_stops_the_recorder_names_the_file_and_keeps_what_was_flushed(tmp_path: pathlib.Path) -> None:
    """The file object's writes fail with ENOSPC from the 40th second of vehicle time
    on: the write that meets it raises RecorderIOError naming the file and the error, every
    later one RecorderStoppedError without touching the file, close() neither finishes the file
    nor raises, and what was flushed before (every 5 s) is recovered."""
    import errno

    from gcs_planner.log.writer import RecorderIOError, RecorderStoppedError

    path = tmp_path / "full.mcap"
    rec = Recorder(path, flush_period_s=5.0)
    real_write = rec._file.write
    full = {"on": False}

    def write(b):  # a disk that fills up
        if full["on"]:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(b)

    rec._file.write = write  # type: ignore[method-assign]
    failed_at = None
    for i in range(600):
        t = T0_S + 0.1 * i
        full["on"] = t >= T0_S + 40.0
        try:
            rec.write("/telemetry/state", {"i": i}, t)
        except RecorderStoppedError:
            assert failed_at is not None
        except RecorderIOError as exc:
            assert failed_at is None and str(path) in str(exc) and "No space left on device" in str(exc)
            failed_at = t
    assert failed_at is not None and rec.failure is not None and str(path) in rec.failure
    size = path.stat().st_size
    rec.close()  # no error: the failure is already said
    assert rec.closed and path.stat().st_size == size
    report = recover(path, tmp_path / "fixed.mcap")
    got = [json.loads(m.data)["i"] for m in open_recording(tmp_path / "fixed.mcap").iter_messages(["/telemetry/state"])]
    assert report.messages_recovered >= len(got) > 0
    assert got == list(range(len(got))) and (T0_S + 0.1 * got[-1]) >= failed_at - 5.0 - 0.5


@pytest.mark.parametrize("hit_length", [False, True], ids=["chunk-data", "chunk-length-field"])
def test_recover_keeps_every_intact_chunk_after_a_corrupt_first_one(
    tmp_path: pathlib.Path, capsys, hit_length: bool
) -> None:
    """16 flipped bytes in chunk 0 (also its length field): ``gcs-planner recover
    --json`` keeps every message of the other chunks, says which span it skipped and how many
    messages were lost; the tools' hint names the command."""
    from gcs_planner.cli import main

    src = tmp_path / "good.mcap"
    write_sample(src, n=600, chunk_size_bytes=2048)
    with open(src, "rb") as f:
        summary = make_reader(f).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    c0 = chunks[0]
    size = src.stat().st_size
    with open(src, "rb") as f:
        lost = sum(1 for r in breakup_chunk(_read_record_at(f, c0.chunk_start_offset, size)) if isinstance(r, Message))
    total = summary.statistics.message_count
    data = bytearray(src.read_bytes())
    rng = np.random.default_rng(16)
    for k in rng.choice(
        np.arange(c0.chunk_start_offset + 60, c0.chunk_start_offset + c0.chunk_length), 16, replace=False
    ):
        data[int(k)] ^= 0xFF
    if hit_length:
        data[c0.chunk_start_offset + 3] ^= 0x40  # the record length: the stream reader loses its place
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=f"gcs-planner recover {bad}"):
        list(open_recording(bad).iter_messages())
    assert main(["recover", str(bad), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(chunks) > 20 and 0 < lost < total / 10
    assert out["messages"] == total - lost and out["messages_lost"] == lost
    assert len(out["damaged"]) == 1 and out["damaged"][0].startswith(f"bytes {c0.chunk_start_offset}-")
    fixed = open_recording(out["dst"])
    assert fixed.indexed and fixed.message_count == total - lost
