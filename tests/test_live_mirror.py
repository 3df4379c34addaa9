"""``--mirror udpout:HOST:PORT``: a pymavlink ground station sees the vehicle during a rehearsal;
its commands are refused (read-only, or unsigned on a signed link)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import free_udp_port
from pymavlink import mavutil

from gcs_planner.live import LiveError, open_live
from gcs_planner.live.mirror import parse_mirror_url, signature_ok, split_frames
from gcs_planner.log.reader import open_recording
from sitl_aircraft.dialect import hale

GCS = [sys.executable, "-m", "gcs_planner.cli"]


def test_urls_and_frames() -> None:
    assert parse_mirror_url("udpout:127.0.0.1:14551") == ("127.0.0.1", 14551)
    for bad in ("udpin:127.0.0.1:14551", "udpout:qgc:14551", "udpout:127.0.0.1:0", "tcp:127.0.0.1:5760"):
        with pytest.raises(LiveError) as e:
            parse_mirror_url(bad)
        assert "\n" not in str(e.value)
    mav = hale.MAVLink(None, 255, 190)
    a = mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)
    b = mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
    assert split_frames(a + b + b"\x00junk") == [a, b]
    key = bytes(range(32))
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id, mav.signing.timestamp = key, True, 0, 1
    signed = mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)
    assert signature_ok(signed, key) and not signature_ok(signed, bytes(32)) and not signature_ok(a, key)


def _listen(port: int, out: dict, stop: threading.Event) -> None:
    """A pymavlink ground station on udpin:127.0.0.1:PORT: counts what it receives and, once it
    has heard the vehicle, sends an (unsigned) arm command back every second."""
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
    last = 0.0
    try:
        while not stop.is_set():
            msg = m.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            t = msg.get_type()
            out[t] = out.get(t, 0) + 1
            if t == "HEARTBEAT" and time.monotonic() - last > 1.0:
                last = time.monotonic()
                m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                out["commands_sent"] = out.get("commands_sent", 0) + 1
    finally:
        m.close()


@pytest.mark.slow
@pytest.mark.parametrize(
    "control, signing",
    [(False, True), (True, True), (True, False)],
    ids=["read-only", "control-signed-link", "control-unsigned-link"],
)
def test_rehearsal_mirror(tmp_path: Path, control: bool, signing: bool, capsys: pytest.CaptureFixture[str]) -> None:
    """The read-only mirror through the command's own process; the controlled ones (the same
    command line) through ``gcs_planner.cli.main`` in this process: the vehicle is a process of
    its own all the same, and the mirror's socket the same."""
    port = free_udp_port()
    got: dict = {}
    stop = threading.Event()
    th = threading.Thread(target=_listen, args=(port, got, stop), daemon=True)
    th.start()
    cmd = [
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
        "--mirror",
        f"udpout:127.0.0.1:{port}",
        *(["--mirror-control"] if control else []),
        *([] if signing else ["--no-signing"]),
    ]
    if control:
        from gcs_planner.cli import main

        capsys.readouterr()
        status = main(cmd[len(GCS) :])
        out, err = capsys.readouterr()
        run = subprocess.CompletedProcess(cmd, status, out, err)
    else:
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    stop.set()
    th.join(5)
    assert run.returncode == 0, run.stderr
    s = json.loads(run.stdout)
    assert (
        got.get("HEARTBEAT", 0) > 5 and got.get("GLOBAL_POSITION_INT", 0) > 100 and got.get("BATTERY_STATUS", 0) > 5
    ), got
    m = s["live"][f"mirror udpout:127.0.0.1:{port}"]
    assert m["sent"] > 1000 and m["dropped"] == 0 and m["signed"] is signing and m["control"] is control
    assert got.get("commands_sent", 0) >= 1 and m["rx"] >= 1
    mirrored = [
        f for f in open_recording(Path(s["mcap"])).iter_messages(["/mavlink/uplink"]) if f.json().get("sysid") == 250
    ]
    if control and not signing:  # forwarded to the vehicle through the planner's link, and recorded as sent
        assert m["forwarded"] >= 1 and m["refused"] == 0 and len(mirrored) == m["forwarded"]
    else:  # read-only, or unsigned on a signed link: never to the vehicle
        assert m["forwarded"] == 0 and m["refused"] == m["rx"] and not mirrored
    assert s["rx_bad_signature"] == 0 and s["frames_tx"] > 0


def test_a_mirror_nobody_listens_to_costs_the_run_nothing(tmp_path: Path) -> None:
    port = free_udp_port()
    with open_live(None, mirrors=[f"udpout:127.0.0.1:{port}"]) as live:
        assert live is not None
        mirror = live.outputs[0]
        for k in range(200):
            mirror.tee("/mavlink/downlink", None, None, b'{"frame":"/QkAAAAB"}', k, k)
        time.sleep(0.3)
        st = mirror.stats()
    assert st["sent"] + st["send_errors"] == 200 and st["dropped"] == 0
