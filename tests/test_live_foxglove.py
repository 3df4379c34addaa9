"""``--live foxglove``: the recorder teed into a Foxglove WebSocket server (gcs_planner.live).

A real client (``websockets`` with the SDK server's subprotocol) connects, subscribes and
decodes what it receives with the advertised schemas; what it gets is what the MCAP holds.
"""

from __future__ import annotations

import json
import os
import re
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import pytest
from test_foxglove_schemas import _nullable_validator
from websockets.sync.client import connect

from gcs_planner.live import LiveError, LiveOutputs, open_live, parse_live
from gcs_planner.live.foxglove import SUBPROTOCOL, FoxgloveLive, parse_foxglove_spec
from gcs_planner.live.tee import LiveTee
from gcs_planner.log.reader import open_recording
from gcs_planner.log.writer import Recorder

pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used as a context manager:DeprecationWarning")

GCS = [sys.executable, "-m", "gcs_planner.cli"]


class FoxgloveClient:
    """A minimal client of the Foxglove WebSocket protocol (serverInfo, advertise, subscribe,
    binary messageData: op 1, subscription id u32, log time u64, payload)."""

    def __init__(self, url: str) -> None:
        self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5, max_size=None)
        self.channels: dict[int, dict] = {}  # channel id -> advertised channel
        self.subs: dict[int, int] = {}  # subscription id -> channel id
        self.messages: list[tuple[str, int, bytes]] = []  # (topic, log time ns, payload)
        self.server_info: dict | None = None
        self.other: list[dict] = []  # other text ops (status, unadvertise, ...)
        self.retried = 0  # subscriptions sent again after the server refused them as unknown
        self.advertised_at: dict[str, float] = {}  # topic -> monotonic time of its advertisement [s]

    def subscribe(self, ids: list[int]) -> None:
        subs = []
        for cid in ids:
            self._next_sid = sid = getattr(self, "_next_sid", 0) + 1
            self.subs[sid] = cid
            subs.append({"id": sid, "channelId": cid})
        if subs:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def pump(self, seconds: float, topics: set[str] | None = None) -> None:
        """Read for ``seconds``, subscribing to each advertised channel of ``topics`` (None: all)."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                msg = self.ws.recv(timeout=min(left, 0.5))
            except TimeoutError:
                continue
            except Exception:  # the server stopped with the run
                self.ended_at = time.monotonic()
                return
            if isinstance(msg, str):
                op = json.loads(msg)
                if op["op"] == "serverInfo":
                    self.server_info = op
                elif op["op"] == "advertise":
                    new = []
                    for ch in op["channels"]:
                        self.channels[ch["id"]] = ch
                        self.advertised_at[ch["topic"]] = time.monotonic()
                        if topics is None or ch["topic"] in topics:
                            new.append(ch["id"])
                    self.subscribe(new)
                else:
                    self.other.append(op)
                    m = re.fullmatch(r"Unknown channel ID: (\d+)", op.get("message", ""))
                    if m:  # the SDK server's race: a subscribe right after the advertisement may be refused; once more
                        cid = int(m.group(1))
                        self.subs = {s: c for s, c in self.subs.items() if c != cid}
                        self.retried += 1
                        time.sleep(0.05)
                        self.subscribe([cid])
            elif msg[0] == 1:
                sid, log_ns = struct.unpack_from("<IQ", msg, 1)
                self.messages.append((self.channels[self.subs[sid]]["topic"], log_ns, bytes(msg[13:])))

    def topic_of(self) -> dict[str, dict]:
        return {ch["topic"]: ch for ch in self.channels.values()}

    def close(self) -> None:
        self.ws.close()


def _listening_address(port: int) -> str:
    """The local address of the TCP socket listening on ``port`` (from /proc/net/tcp{,6})."""
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(name) as f:
            for line in f.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, p = local.split(":")
                if int(p, 16) == port and state == "0A":  # LISTEN
                    if len(addr) == 8:
                        return socket.inet_ntop(socket.AF_INET, bytes.fromhex(addr)[::-1])
                    return socket.inet_ntop(
                        socket.AF_INET6, b"".join(bytes.fromhex(addr[i : i + 8])[::-1] for i in range(0, 32, 8))
                    )
    raise AssertionError(f"nothing listens on port {port}")


def _validator(channel: dict) -> jsonschema.protocols.Validator:
    """The validator of an advertised channel's schema: foxglove.* strictly, hale.* with null
    standing for an absent or non-finite value (as tests/test_foxglove_schemas.py reads them)."""
    schema = json.loads(channel["schema"])
    if channel["schemaName"].startswith("foxglove."):
        return jsonschema.Draft202012Validator(schema)
    return _nullable_validator(schema)


# ------------------------------------------------------------------ the server and the tee, in process


def test_specs_are_parsed_and_bad_ones_are_one_line() -> None:
    assert parse_foxglove_spec(None) == ("127.0.0.1", 8765)
    assert parse_foxglove_spec("9000") == ("127.0.0.1", 9000)
    assert parse_foxglove_spec("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_live("foxglove") == ("foxglove", None)
    for bad, words in (
        ("foxglove:http", "port"),
        ("foxglove:70000", "port"),
        ("foxglove:somehost:1", "IP address"),
        ("grafana", "unknown output"),
    ):
        with pytest.raises(LiveError, match=words) as e:
            parse_live(bad)
        assert "\n" not in str(e.value)


def test_a_busy_port_is_one_line() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(LiveError, match=f"cannot listen on 127.0.0.1:{port}: .*in use") as e:
            FoxgloveLive("127.0.0.1", port)
        assert "\n" not in str(e.value)


def test_server_binds_loopback_only() -> None:
    live = FoxgloveLive("127.0.0.1", 0)
    try:
        assert _listening_address(live.port) == "127.0.0.1"
    finally:
        live.close()


def test_another_address_is_warned_about(caplog: pytest.LogCaptureFixture) -> None:
    live = FoxgloveLive("0.0.0.0", 0)
    try:
        assert _listening_address(live.port) == "0.0.0.0"
    finally:
        live.close()
    assert any("not only on this machine" in r.getMessage() for r in caplog.records)


@pytest.mark.wall_clock
@pytest.mark.slow
def test_live_equals_recorded_and_late_clients_get_config(tmp_path: Path) -> None:
    """Every message a subscribed client receives is the recorded one (topic, log time, bytes),
    the schemas advertised are the recorded ones, and a client that connects after /config and
    /params were written receives them when it subscribes."""
    path = tmp_path / "run.mcap"
    with open_live(["foxglove:0"]) as live, Recorder(path) as rec:
        assert isinstance(live, LiveOutputs)
        live.attach(rec)
        fox = live.outputs[0]
        t0 = 1.7e9
        rec.write("/config", {"planner": "orbit", "hours": 0.1}, t0)
        rec.write("/params", {"FENCE_RADIUS": 3300.0}, t0)
        early = FoxgloveClient(fox.url)
        early.pump(1.0)
        for k in range(50):
            rec.write("/telemetry/state", {"t": t0 + k, "h": 18000.0 + k, "V": 25.0}, t0 + k)
            rec.write_location(35.0, -106.6, 18000.0 + k, t0 + k)
            rec.write_frame("downlink", bytes([0xFD, 9, 0, 0, k, 1, 1, 0, 0, 0]) + bytes(11), t0 + k)
            early.pump(0.02)
        early.pump(1.0)
        late = FoxgloveClient(fox.url)
        late.pump(1.5, topics={"/config", "/params"})
        stats = live.summary()
    early.close()
    late.close()
    recorded = {(m.topic, m.log_time_ns, m.data) for m in open_recording(path).iter_messages()}
    schemas = {t: c for t, c in open_recording(path).channels().items()}
    got = early.messages
    assert {t for t, _, _ in got} >= {
        "/telemetry/state",
        "/telemetry/location",
        "/mavlink/downlink",
        "/config",
        "/params",
    }
    assert len(got) >= 100
    assert set(got) <= recorded  # live is what is recorded, byte for byte
    advertised = early.topic_of()
    assert set(advertised) <= set(schemas) and "/telemetry/location" in advertised
    for topic, _, data in got:
        ch = advertised[topic]
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        assert ch["schemaName"] == schemas[topic].schema_name
        assert ch["schema"].encode() == schemas[topic].schema_data
        if topic in (
            "/config",
            "/params",
            "/telemetry/state",
        ):  # made-up payloads here; the rehearsal's are validated below
            continue
        _validator(ch).validate(json.loads(data))
    assert advertised["/telemetry/location"]["schemaName"] == "foxglove.LocationFix"
    assert advertised["/mavlink/downlink"]["metadata"]["dialect"] == "hale"
    late_topics = sorted(t for t, _, _ in late.messages)
    assert late_topics == ["/config", "/params"]
    assert json.loads(dict((t, d) for t, _, d in late.messages)["/config"]) == {"planner": "orbit", "hours": 0.1}
    assert stats["live_dropped"] == 0 and stats["live_sent"] >= len(got)


def test_a_full_queue_drops_and_counts_without_blocking() -> None:
    gate = threading.Event()
    tee = LiveTee("stuck", lambda m: gate.wait(), maxsize=4)
    tic = time.monotonic()
    for k in range(100):
        tee("/x", None, None, b"{}", k, k)
    assert time.monotonic() - tic < 0.5
    assert tee.dropped >= 95 and tee.queued + tee.dropped == 100
    gate.set()
    tee.close()
    assert tee.delivered == tee.queued


def test_a_viewer_that_stops_reading_is_named_as_behind_with_what_it_was_offered() -> None:
    """The SDK drops a lagging client's oldest messages and keeps no count; the server names the
    client it said so for (its log record) with the messages offered on its channels."""
    from gcs_planner.log.schemas import KNOWN_TOPICS

    live = FoxgloveLive(port=0, backlog=64)
    schema = KNOWN_TOPICS["/events"]
    live.tee("/events", schema, None, b'{"t": 0}', 1, 1)
    stuck = FoxgloveClient(live.url)
    try:
        stuck.pump(0.5)
        assert live.subscriptions == 1 and not live.stats()["lagging_clients"]
        stuck_addr = "%s:%d" % stuck.ws.socket.getsockname()[:2]
        payload = json.dumps({"t": 1, "text": "x" * 2000}).encode()
        for k in range(20_000):  # 40 MB: more than the sockets hold for a client that reads nothing
            live.tee("/events", schema, None, payload, 10 + k, 10 + k)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and (live.tee.pending() or not live.stats()["lagging_clients"]):
            time.sleep(0.1)
        st = live.stats()
    finally:
        tic = time.monotonic()
        live.close()  # with the stuck client still connected: the SDK's stop may wait for it, the run does not
        closed_s = time.monotonic() - tic
        stuck.ws.socket.close()  # gone without a close handshake behind 40 MB it never read
    assert closed_s < 6.0  # the queue (2 s at most), the linger and the stop's 2 s
    assert [c["client"] for c in st["lagging_clients"]] == [stuck_addr], st["lagging_clients"]
    assert st["lagging_clients"][0]["notices"] >= 1
    assert st["clients"] == [{"client_id": st["clients"][0]["client_id"], "offered": st["delivered"] - 1}]


# ------------------------------------------------------------------ a rehearsal, live


def _start(out: Path, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [*GCS, "rehearse", "--planner", "orbit", "--hours", "0.1", "--out", str(out), "--json", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _url(proc: subprocess.Popen) -> str:
    for line in proc.stderr:
        m = re.search(r"(ws://127\.0\.0\.1:\d+)", line)
        if m:
            return m.group(1)
    raise AssertionError("no live line on stderr")


@pytest.mark.slow
def test_rehearsal_live_client_receives_the_recorded_channels(tmp_path: Path) -> None:
    proc = _start(tmp_path, "--live", "foxglove:0")
    url = _url(proc)
    client = FoxgloveClient(url)
    watched = {"/telemetry/location", "/planner/plan", "/planner/forecast", "/config", "/params"}
    client.pump(120.0 if proc.poll() is None else 0, topics=watched)  # returns when the server stops with the run
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    s = json.loads(out)
    path = Path(s["mcap"])
    rec = open_recording(path)
    recorded = {(m.topic, m.log_time_ns, m.data) for m in rec.iter_messages()}
    assert set(client.topic_of()) <= set(rec.channels())
    assert {
        "/telemetry/location",
        "/planner/plan",
        "/planner/forecast",
        "/config",
        "/telemetry/state",
        "/mavlink/downlink",
    } <= set(client.topic_of())
    got = {t for t, _, _ in client.messages}
    why = (client.subs, client.other, s["live"])
    assert {"/telemetry/location", "/planner/plan", "/planner/forecast", "/config", "/params"} <= got, why
    assert set(client.messages) <= recorded
    for topic, _, data in client.messages:
        _validator(client.topic_of()[topic]).validate(json.loads(data))
    assert s["live_dropped"] == 0 and s["live_sent"] > 1000


@pytest.mark.wall_clock
@pytest.mark.slow
def test_a_client_that_never_reads_does_not_change_the_run(tmp_path: Path, orbit_cli_run: dict) -> None:
    """The run without a live output is conftest.py's (``rehearse --planner orbit --hours 0.1``, as ``_start``)."""
    plain = orbit_cli_run
    proc = _start(tmp_path / "b", "--live", "foxglove:0")
    url = _url(proc)
    stuck = FoxgloveClient(url)
    deadline = (
        time.monotonic() + 60.0
    )  # reads until the frames and states flow, subscribed to everything, then never again
    while (
        not {"/mavlink/downlink", "/telemetry/state"} <= {t for t, _, _ in stuck.messages}
        and time.monotonic() < deadline
    ):
        stuck.pump(0.05)
    out, err = proc.communicate(timeout=300)
    stuck.close()
    assert proc.returncode == 0, err
    live = json.loads(out)
    assert live["E_end_MJ"] == plain["E_end_MJ"]
    assert live["hours"] == plain["hours"] and live["n_plans"] == plain["n_plans"]
    assert "live_dropped" in live and live["live"]["foxglove"]["subscriptions"] > 0


def test_cli_busy_port_is_one_line_before_anything_starts(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        run = subprocess.run(
            [
                *GCS,
                "rehearse",
                "--planner",
                "orbit",
                "--hours",
                "0.1",
                "--out",
                str(tmp_path),
                "--quiet",
                "--live",
                f"foxglove:{port}",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert run.returncode == 2
    assert (
        run.stderr.strip().count("\n") == 0
        and f"cannot listen on 127.0.0.1:{port}" in run.stderr
        and "in use" in run.stderr
    )
    assert not list(tmp_path.glob("*.mcap"))  # no vehicle, no recording


@pytest.mark.wall_clock
@pytest.mark.slow
def test_fly_live(tmp_path: Path) -> None:
    """``fly --live foxglove``: a running (paced) vehicle's channels reach a client as recorded."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    veh = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_aircraft.cli",
            "--gcs",
            f"udpout:127.0.0.1:{port}",
            "--speedup",
            "20",  # at 40x the 0.03 h flight can end before the client has subscribed to the plan
            "--hours",
            "1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        gcs = subprocess.Popen(
            [
                *GCS,
                "fly",
                "--connect",
                f"udpin:127.0.0.1:{port}",
                "--no-signing",
                "--hours",
                "0.03",
                "--planner",
                "orbit",
                "--out",
                str(tmp_path),
                "--quiet",
                "--json",
                "--live",
                "foxglove:0",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        client = FoxgloveClient(_url(gcs))
        client.pump(120.0, topics={"/telemetry/location", "/telemetry/state", "/config", "/params", "/planner/plan"})
        out, err = gcs.communicate(timeout=60)
    finally:
        veh.terminate()
        veh.wait(10)
    # the orbit planner picks up a freshly started vehicle off its circle and may breach once (exit 1):
    # what matters here is that the run finished with its summary and what the client saw
    assert gcs.returncode in (0, 1) and out.strip(), err
    s = json.loads(out)
    assert not s["aborted"] and s["hours"] > 0.02
    recorded = {(m.topic, m.log_time_ns, m.data) for m in open_recording(Path(s["mcap"])).iter_messages()}
    got = {t for t, _, _ in client.messages}
    assert {"/telemetry/location", "/telemetry/state", "/config", "/params", "/planner/plan"} <= got, (
        got,
        client.other,
    )
    assert set(client.messages) <= recorded and s["live_dropped"] == 0
