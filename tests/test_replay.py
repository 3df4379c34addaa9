"""Tests of gcs_planner.tools.replay: Rerun conversion (checked with ``rerun rrd verify``) and MAVLink
playback over UDP."""

from __future__ import annotations

import math
import pathlib
import socket
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np
import pytest
from test_export import truncate_copy, write_synthetic_recording

from gcs_planner.tools.replay import (
    ReplayError,
    body_to_enu_quaternion,
    parse_url,
    replay_mavlink,
    replay_rerun,
)

RERUN = pathlib.Path(sys.executable).with_name("rerun")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, dict[str, Any]]:
    path = tmp_path_factory.mktemp("rec") / "nmpc_winter.mcap"
    return path, write_synthetic_recording(path, hours=1.0)


@pytest.fixture()
def strict_rerun() -> Any:
    """Make Rerun raise instead of warning on bad data, for the test only."""
    import rerun as rr

    before = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(before)


def _verify(rrd: pathlib.Path) -> None:
    assert RERUN.exists(), f"rerun CLI not found next to {sys.executable}"
    res = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "verified without error" in res.stdout + res.stderr


def _entities(rrd: pathlib.Path) -> str:
    res = subprocess.run([str(RERUN), "rrd", "stats", str(rrd)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return res.stdout


def _rotate(q: np.ndarray, v: Any) -> np.ndarray:
    u, w = q[:3], q[3]
    v = np.asarray(v, dtype=float)
    return 2 * np.dot(u, v) * u + (w * w - np.dot(u, u)) * v + 2 * w * np.cross(u, v)


def test_attitude_quaternion() -> None:
    """Body axes (forward, right, down) in east-north-up for heading, pitch and bank."""
    q = body_to_enu_quaternion
    np.testing.assert_allclose(_rotate(q(0, 0, 0)[0], [1, 0, 0]), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(_rotate(q(math.pi / 2, 0, 0)[0], [1, 0, 0]), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(_rotate(q(0, 0, 0)[0], [0, 0, 1]), [0, 0, -1], atol=1e-12)
    nose = _rotate(q(0, 0.2, 0)[0], [1, 0, 0])
    assert nose[2] == pytest.approx(math.sin(0.2))  # pitch up: nose up
    wing = _rotate(q(math.pi / 2, 0, 0.5)[0], [0, 1, 0])  # heading east, bank right
    np.testing.assert_allclose(wing, [0, -math.cos(0.5), -math.sin(0.5)], atol=1e-12)
    assert q(np.zeros(5), np.zeros(5), np.zeros(5)).shape == (5, 4)


@pytest.mark.slow
def test_rrd_verifies(
    recording: tuple[pathlib.Path, dict[str, Any]], tmp_path: pathlib.Path, strict_rerun: Any
) -> None:
    path, _ = recording
    out = replay_rerun(path, tmp_path / "flight.rrd", progress=False)
    assert out == tmp_path / "flight.rrd" and out.stat().st_size > 10_000
    _verify(out)
    stats = _entities(out)
    for entity in (
        "/world/aircraft",
        "/world/path/flown",
        "/world/station",
        "/world/sun",
        "/world/horizon",
        "/map/track",
        "/plots/energy/battery",
        "/plots/thrust",
        "/plots/solver/solve_time",
        "/plots/solver/iterations",
        "/events",
    ):
        assert entity in stats, entity


@pytest.mark.slow  # about 2.2 s
def test_truncated_replays(
    recording: tuple[pathlib.Path, dict[str, Any]], tmp_path: pathlib.Path, strict_rerun: Any
) -> None:
    path, _ = recording
    cut = truncate_copy(path, tmp_path / "cut.mcap", 0.55)
    out = replay_rerun(cut, tmp_path / "cut.rrd", progress=False)
    assert out is not None
    _verify(out)


def test_bad_input(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ReplayError, match="does not exist"):
        replay_rerun(tmp_path / "nope.mcap", tmp_path / "x.rrd")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x00" * 100)
    with pytest.raises(ReplayError, match="junk.mcap"):
        replay_rerun(junk, tmp_path / "x.rrd")
    with pytest.raises(ReplayError, match="junk.mcap"):
        replay_mavlink(junk, "udpout:127.0.0.1:14550")
    with pytest.raises(ReplayError, match="unsupported MAVLink URL"):
        parse_url("serial:/dev/ttyUSB0")
    with pytest.raises(ReplayError, match="port"):
        parse_url("udpout:127.0.0.1:abc")
    assert parse_url("udp:0.0.0.0:14550") == ("udpin", "0.0.0.0", 14550)


def test_mavlink_udp_in_order(tmp_path: pathlib.Path) -> None:
    """The downlink frames arrive at a local UDP socket in order and unchanged, paced."""
    path = tmp_path / "short.mcap"
    written = write_synthetic_recording(path, hours=10.0 / 3600.0)  # 11 states, 33 frames
    frames = [raw for _, raw in written["downlink"]]
    span_s = written["downlink"][-1][0] - written["downlink"][0][0]
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    port = rx.getsockname()[1]
    got: list[bytes] = []

    def receive() -> None:
        try:
            while len(got) < len(frames):
                got.append(rx.recv(65535))
        except TimeoutError:
            pass

    th = threading.Thread(target=receive)
    th.start()
    speed = 40.0
    t0 = time.monotonic()
    n = replay_mavlink(path, f"udpout:127.0.0.1:{port}", speed, progress=False)
    wall = time.monotonic() - t0
    th.join(10.0)
    rx.close()
    assert n == len(frames)
    assert got == frames
    assert wall >= 0.9 * span_s / speed  # paced by vehicle time / speed

    from pymavlink.dialects.v20 import common

    parser = common.MAVLink(None)
    types = [parser.parse_char(g).get_type() for g in got[:3]]
    assert types == ["HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE"]


def test_mavlink_udpin_waits_for_peer(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "short.mcap"
    write_synthetic_recording(path, hours=2.0 / 3600.0)
    with pytest.raises(ReplayError, match="no ground station"):
        replay_mavlink(path, "udpin:127.0.0.1:0", math.inf, wait_peer_s=0.2, progress=False)
    with pytest.raises(ReplayError, match="speed"):
        replay_mavlink(path, "udpout:127.0.0.1:9", 0.0)


def test_mavlink_udpin_serves_the_peer(tmp_path: pathlib.Path) -> None:
    """With udpin the frames go to whoever sent a packet first (a GCS heartbeat)."""
    path = tmp_path / "short.mcap"
    written = write_synthetic_recording(path, hours=3.0 / 3600.0)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.2)
    result: dict[str, int] = {}
    th = threading.Thread(
        target=lambda: result.update(
            n=replay_mavlink(path, f"udpin:127.0.0.1:{port}", math.inf, wait_peer_s=5.0, progress=False)
        )
    )
    th.start()
    got: list[bytes] = []
    deadline = time.monotonic() + 5.0
    while not got and time.monotonic() < deadline:
        gcs.sendto(b"\xfd heartbeat", ("127.0.0.1", port))
        try:
            got.append(gcs.recv(65535))
        except TimeoutError:
            continue  # the replay was not listening yet: say hello again
    gcs.settimeout(5.0)
    while len(got) < len(written["downlink"]):
        got.append(gcs.recv(65535))
    th.join(10.0)
    gcs.close()
    assert result["n"] == len(written["downlink"])
    assert got == [raw for _, raw in written["downlink"]]


def test_cli_hook(recording: tuple[pathlib.Path, dict[str, Any]], tmp_path: pathlib.Path) -> None:
    from gcs_planner.cli import main  # the real command line, with the module's add_cli hook

    path, _ = recording
    assert (
        main(["replay", str(path), "--rrd", str(tmp_path / "c.rrd")]) == 0 and (tmp_path / "c.rrd").stat().st_size > 0
    )
    with pytest.raises(SystemExit):
        main(["replay", str(path), "--rrd", "a.rrd", "--mavlink", "udpout:1.2.3.4:5"])
    assert main(["replay", str(path), "--rrd", str(tmp_path / "d.rrd"), "--speed", "3"]) == 2  # ReplayError: --speed


def test_viewer_without_display_says_so(
    recording: tuple[pathlib.Path, dict[str, Any]], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    from gcs_planner.cli import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path, _ = recording
    assert main(["replay", str(path)]) == 2
    assert "--rrd" in capsys.readouterr().err
