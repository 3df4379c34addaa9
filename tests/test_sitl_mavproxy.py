"""Standard tools see a vehicle: ``sitl-aircraft`` (the console script, a real process) against
MAVProxy (installed without GUI dependencies), and the CLI's clean exits."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import free_udp_port

from sitl_aircraft.vehicle import PARAM_SPECS

BIN = Path(sys.executable).parent


class _Reader:
    """Collects a process's stdout in a thread; :meth:`wait_for` a text to appear."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc, self.text, self._lock = proc, "", threading.Lock()
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        for line in self.proc.stdout:  # type: ignore[union-attr]
            with self._lock:
                self.text += line

    def wait_for(self, needle: str, timeout: float = 60.0, start: int = 0) -> int:
        """The end of ``needle`` in the output after ``start``; ``timeout`` (wall s) only guards
        against a hang: MAVProxy answers within a second idle, over 15 s with the suite's other
        worker loading the cores."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                i = self.text.find(needle, start)
            if i >= 0:
                return i + len(needle)
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"{needle!r} not seen; output so far:\n{self.text[-3000:]}")


def _stop(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            return proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
            return -9
    return proc.returncode


@pytest.fixture
def procs():
    started: list[subprocess.Popen] = []
    yield started
    for p in started:  # always clean up, whatever happened
        if p.stdin and p.poll() is None:
            try:
                p.stdin.write("exit\nexit\n")
                p.stdin.flush()
                p.wait(2)
            except (OSError, subprocess.TimeoutExpired):
                p.kill()  # MAVProxy does not always exit on request
                p.wait(5)
        _stop(p)
        if p.stdout:
            p.stdout.close()
        if p.stdin:
            p.stdin.close()


@pytest.mark.wall_clock
@pytest.mark.slow  # ~10 s with start-up and teardown of two processes
def test_mavproxy_connects_names_mode_lists_params_and_changes_mode(procs, tmp_path):
    port = free_udp_port()
    mavproxy = subprocess.Popen(
        [
            str(BIN / "mavproxy.py"),
            f"--master=udpin:127.0.0.1:{port}",
            "--default-modules=param,mode,cmdlong,ftp,fence,wp",
            "--state-basedir",
            str(tmp_path),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
    )
    procs.append(mavproxy)
    out = _Reader(mavproxy)
    sitl = subprocess.Popen(
        [
            str(BIN / "sitl-aircraft"),
            "--gcs",
            f"udpout:127.0.0.1:{port}",
            "--speedup",
            "5",
            "--hours",
            "1",
            "--season",
            "summer",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    procs.append(sitl)

    def cmd(line: str) -> None:
        mavproxy.stdin.write(line + "\n")  # type: ignore[union-attr]
        mavproxy.stdin.flush()  # type: ignore[union-attr]

    out.wait_for("Detected vehicle 1:1")
    pos = out.wait_for("Mode GUIDED")  # the mode is named from HEARTBEAT.custom_mode
    # MAVProxy asks for the parameter file by MAVFTP first; the vehicle's NAK sends it to the list
    pos = max(pos, out.wait_for(f"Received {len(PARAM_SPECS)} parameters"))
    cmd("fence list")  # the station, downloaded by the mission protocol as one circle
    pos = out.wait_for("Requesting 1 fence items", start=pos)
    pos = out.wait_for("5003", start=pos)  # MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, as MAVProxy lists it
    cmd("param show STN_RADIUS")
    pos = out.wait_for("STN_RADIUS       3300.0", start=pos)
    cmd("mode LOITER")
    # the ack and the new mode (HEARTBEAT, STATUSTEXT) come in either order
    pos = max(out.wait_for("DO_SET_MODE: ACCEPTED", start=pos), out.wait_for("Mode LOITER", start=pos))
    cmd("param set STN_RADIUS 4000")
    for _ in range(50):  # "param show" prints MAVProxy's cache: repeat until the vehicle's echo arrived
        cmd("param show STN_RADIUS")
        time.sleep(0.1)
        if "STN_RADIUS       4000.0" in out.text[pos:]:
            break
    pos = out.wait_for("STN_RADIUS       4000.0", start=pos)
    cmd("mode GUIDED")
    out.wait_for("Mode GUIDED", start=pos)
    # SYS_STATUS has the GEOFENCE bits: the station is a fence, on station it is healthy
    assert "fence present" in out.text and "fence enabled" in out.text and "fence breach" not in out.text
    assert _stop(sitl) == 0, sitl.stderr.read()  # type: ignore[union-attr]
    assert "stopped after" in sitl.stderr.read()  # type: ignore[union-attr]


def test_cli_config_error_names_the_key(tmp_path):
    bad = tmp_path / "vehicle.toml"
    bad.write_text("[station]\nradius_km = 3\n")
    r = subprocess.run(
        [str(BIN / "sitl-aircraft"), "--config", str(bad), "--hours", "0.01"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "station.radius_km" in r.stderr


@pytest.mark.slow  # ~2 s: a vehicle process starts (casadi, trim, sun table)
def test_cli_sigint_exits_cleanly_in_lockstep(tmp_path):
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", port))
        gcs.settimeout(30.0)
        p = subprocess.Popen(
            [str(BIN / "sitl-aircraft"), "--gcs", f"udpout:127.0.0.1:{port}", "--lockstep"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            gcs.recv(65535)  # the vehicle is up (it holds, waiting for a plan, heartbeating)
            assert _stop(p, signal.SIGINT) == 0
        finally:
            _stop(p, signal.SIGKILL)
            p.stderr.close()  # type: ignore[union-attr]
