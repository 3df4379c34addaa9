"""Input checked before anything starts, in one line and without a traceback: a UDP
port already in use, numbers out of range or not finite, unreadable files and directories."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from gcs_planner.cli import main as gcs_main
from sitl_aircraft.link import Link, LinkError


def _listening() -> tuple[socket.socket, int]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s, s.getsockname()[1]


def test_a_second_listener_on_a_port_is_an_error_naming_the_port():
    first = Link("udpin:127.0.0.1:0", source_system=255, source_component=190)
    port = first.local_address[1]
    try:
        with pytest.raises(LinkError) as ei:
            Link(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        assert f"UDP port {port}" in str(ei.value) and "in use" in str(ei.value)
    finally:
        first.close()


def test_fly_on_a_port_in_use_is_one_line_and_exit_1(capsys, tmp_path):
    s, port = _listening()
    try:
        assert (
            gcs_main(
                [
                    "fly",
                    "--connect",
                    f"udpin:127.0.0.1:{port}",
                    "--no-signing",
                    "--hours",
                    "0.1",
                    "--out",
                    str(tmp_path),
                ]
            )
            == 1
        )
    finally:
        s.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"UDP port {port}" in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize(
    "args",
    [
        ["--start", "1000-01-01"],
        ["--start", "9999-12-31T00:00:00"],
        ["--start", "1970-01-01"],
        ["--date", "1000-01-01"],
        ["--date", "2100-06-01"],
    ],
)
def test_vehicle_start_out_of_range_is_refused_at_once(args):
    r = subprocess.run(
        [sys.executable, "-m", "sitl_aircraft.cli", "--gcs", "udpout:127.0.0.1:9", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "out of range" in r.stderr and "Traceback" not in r.stderr


def test_start_range_of_the_planner(capsys):
    from sitl_aircraft.mission import START_RANGE, check_start, parse_start
    from sitl_aircraft.params import ConfigError

    assert parse_start("2026-06-21T12:00:00") == pytest.approx(1782043200.0)
    for bad in (START_RANGE[0] - 1.0, START_RANGE[1] + 1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError):
            check_start(bad)
    assert gcs_main(["rehearse", "--start", "1000-01-01"]) == 2
    assert gcs_main(["baseline", "--start", "1000-01-01", "--kind", "orbit"]) == 2
    err = capsys.readouterr().err
    assert err.count("out of range") == 2 and "Traceback" not in err


@pytest.mark.parametrize(
    "args",
    [
        ["--hours", "0"],
        ["--hours", "nan"],
        ["--hours", "-1"],
        ["--hours", "1e9"],
        ["--speedup", "nan"],
        ["--speedup", "-3"],
        ["--start-hours", "1e9"],
        ["--start-hours", "nan"],
        ["--radius", "nan"],
    ],
)
def test_rehearse_numbers_are_checked_before_anything_starts(capsys, tmp_path, args):
    assert gcs_main(["rehearse", *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert not list(tmp_path.iterdir())  # no stub recording


@pytest.mark.slow  # about 6 s
def test_a_rehearsal_whose_every_plan_is_refused_exits_1_with_its_summary(tmp_path):
    import json

    # every plan (15 min) is longer than the vehicle accepts: TOO_LONG; its failsafe orbit flies
    # the rest of the 6 min at 100x wall time
    vcfg = tmp_path / "refuse.toml"
    vcfg.write_text("[failsafe]\nplan_max_duration = 60.0\n[lockstep]\ngrace = 2.0\nfailsafe_speedup = 100.0\n")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--planner",
            "orbit",
            "--hours",
            "0.1",
            "--out",
            str(tmp_path),
            "--vehicle-config",
            str(vcfg),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 1, r.stderr[-2000:]
    s = json.loads(r.stdout)
    assert s["plans_flown"] == 0 and s["n_plans"] == 0 and s["n_rejected"] > 0 and s["failsafe_s"] > 0.0
    # the vehicle flies its failsafe orbit for the rest of the run, or holds for a plan it never
    # accepts and the run ends as wedged: either way the summary says why (which one depends on
    # wall-clock timing: the lockstep grace against the ground station's waits)
    assert s["failsafe_share"] > 0.1 or "wedged" in (s["aborted"] or ""), s
    assert "Traceback" not in r.stderr


def test_an_nmpc_table_without_its_ipopt_table_takes_the_defaults():
    from gcs_planner.nmpc import NmpcConfig
    from gcs_planner.planning_config import planning_config_from_dict

    cfg = planning_config_from_dict({"nmpc": {"transcription": "radau"}})
    assert cfg.nmpc.transcription == "radau" and cfg.nmpc.ipopt == NmpcConfig().ipopt
