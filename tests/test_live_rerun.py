"""``--live rerun``: the replay's entities streamed as the run goes (to a file here: no viewer)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_planner.live import LiveError, open_live, parse_live
from gcs_planner.live.rerun import parse_rerun_spec, viewer_command

GCS = [sys.executable, "-m", "gcs_planner.cli"]
RERUN = Path(sys.executable).with_name("rerun")


def test_specs() -> None:
    assert parse_rerun_spec(None) == ("spawn", None)
    assert parse_rerun_spec("rerun+http://127.0.0.1:9876/proxy") == ("connect", "rerun+http://127.0.0.1:9876/proxy")
    assert parse_rerun_spec("out/live.rrd") == ("save", "out/live.rrd")
    with pytest.raises(LiveError, match="rerun\\+http") as e:
        parse_live("rerun:localhost")
    assert "\n" not in str(e.value)


def test_spawn_without_a_display_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """``open_live`` and the command line (in this process: the environment without a display)."""
    from gcs_planner.cli import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(LiveError, match="no display") as e:
        with open_live(["rerun"]):
            pass
    assert "\n" not in str(e.value)
    capsys.readouterr()
    status = main(
        ["rehearse", "--planner", "orbit", "--hours", "0.1", "--live", "rerun", "--quiet", "--out", str(tmp_path)]
    )
    err = capsys.readouterr().err
    assert status == 2 and err.strip().count("\n") == 0 and "no display" in err
    assert not list(tmp_path.glob("*.mcap"))  # refused before a vehicle or a recording started


@pytest.mark.slow
def test_rehearsal_streams_the_replay_entities(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The command line in this process (the stream to a server below is a process of its own)."""
    from gcs_planner.cli import main

    rrd = tmp_path / "live.rrd"
    capsys.readouterr()
    status = main(
        [
            "rehearse",
            "--planner",
            "orbit",
            "--hours",
            "0.1",
            "--out",
            str(tmp_path),
            "--json",
            "--quiet",
            "--live",
            f"rerun:{rrd}",
        ]
    )
    out, err = capsys.readouterr()
    assert status == 0, err
    s = json.loads(out)
    assert s["live"]["rerun"]["failed"] == 0 and s["live_dropped"] == 0 and s["live_sent"] > 1000
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0 and "verified without error" in verify.stdout + verify.stderr
    stats = subprocess.run([str(RERUN), "rrd", "stats", str(rrd)], capture_output=True, text=True, timeout=120).stdout
    for entity in (
        "/world/aircraft",
        "/world/path/flown",
        "/world/horizon",
        "/world/station",
        "/map/track",
        "/events",
        "/plots/energy/battery",
        "/plots/altitude",
        "/plots/airspeed",
        "/plots/solver/solve_time",
    ):
        assert f"{entity}:" in stats, entity


def test_the_spawned_viewer_listens_on_loopback_only() -> None:
    cmd = viewer_command(9876)
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1" and cmd[cmd.index("--port") + 1] == "9876"


def _listening(port: int) -> set[str]:
    import socket as so

    found = set()
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(name) as f:
            for line in f.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, p = local.split(":")
                if int(p, 16) == port and state == "0A" and len(addr) == 8:
                    found.add(so.inet_ntop(so.AF_INET, bytes.fromhex(addr)[::-1]))
                elif int(p, 16) == port and state == "0A":
                    found.add(addr)
    return found


@pytest.mark.slow
def test_rehearsal_streams_to_a_running_rerun_server(tmp_path: Path) -> None:
    """``--live rerun:URL``: a Rerun gRPC server (``rerun --serve-grpc``, headless) takes the stream."""
    import socket as so
    import time

    with so.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen(
        [str(RERUN), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        while not _listening(port) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _listening(port) == {"127.0.0.1"}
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
                "--json",
                "--quiet",
                "--live",
                f"rerun:rerun+http://127.0.0.1:{port}/proxy",
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        server.terminate()
        server.wait(10)
    assert run.returncode == 0, run.stderr
    s = json.loads(run.stdout)
    assert s["live"]["rerun"]["failed"] == 0 and s["live_sent"] > 1000 and s["live_dropped"] == 0
