"""``gcs-planner dialect install`` makes the hale dialect available to stock pymavlink tools and
MAVProxy (gcs_planner/tools/dialect.py), tested through the tools themselves: the console
scripts of the installed pymavlink and MAVProxy in the environment's bin directory.

The install goes into a throwaway copy of the environment's pymavlink package (a tree of
symbolic links with real ``dialects/v20`` directories), put first on the tools' PYTHONPATH, so
the real environment is never changed and tests running at the same time see nothing of it.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import threading
import time

import pytest
from helpers import free_udp_port

from gcs_planner.cli import main
from gcs_planner.log import topics as tp
from gcs_planner.log.reader import open_recording
from gcs_planner.tools import dialect
from sitl_aircraft.dialect import hale

BIN = pathlib.Path(sys.executable).parent


@pytest.fixture
def pymavlink_copy(tmp_path: pathlib.Path) -> pathlib.Path:
    """A copy of the active pymavlink package: directories real, files linked to the originals."""
    root = tmp_path / "site"
    shutil.copytree(
        dialect.pymavlink_dir(),
        root / "pymavlink",
        copy_function=os.symlink,
        ignore=shutil.ignore_patterns("__pycache__"),
    )
    return root


def _env(site: pathlib.Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(site), "PYTHONDONTWRITEBYTECODE": "1"}


@pytest.fixture(scope="module")
def tlog(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, pathlib.Path]:
    """A short orbit rehearsal (3 planning periods) and its tlog as ``gcs-planner export`` writes it."""
    from gcs_planner.run_settings import RehearsalConfig
    from gcs_planner.runs.rehearse import rehearse

    out = tmp_path_factory.mktemp("tlog")
    summary = rehearse(RehearsalConfig(planner="orbit", season="winter", hours=0.07, out_dir=out, progress=False))
    mcap = pathlib.Path(summary["mcap"])
    assert main(["export", str(mcap), "--tlog", str(out / "run.tlog")]) == 0
    return mcap, out / "run.tlog"


def _mavlogdump(site: pathlib.Path, tlog: pathlib.Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(BIN / "mavlogdump.py"), "--dialect", "hale", "--format", "json", *args, str(tlog)],
        env=_env(site),
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


@pytest.mark.slow
def test_mavlogdump_decodes_an_exported_tlog_after_install(
    pymavlink_copy: pathlib.Path, tlog: tuple[pathlib.Path, pathlib.Path], capsys: pytest.CaptureFixture[str]
) -> None:
    mcap, tlog_path = tlog
    before = _mavlogdump(pymavlink_copy, tlog_path, "--types", "HALE_STATE")
    assert before.returncode != 0 and "hale" in before.stderr  # stock pymavlink has no hale dialect

    assert main(["dialect", "install", "--pymavlink", str(pymavlink_copy / "pymavlink")]) == 0
    said = capsys.readouterr().out
    v20 = pymavlink_copy / "pymavlink" / "dialects" / "v20"
    assert f"created   {v20 / 'hale.py'}" in said and f"created   {v20 / 'hale.xml'}" in said
    assert not (v20 / "hale.py").is_symlink() and (v20 / "hale.py").read_bytes() == dialect.shipped()["py"].read_bytes()

    res = _mavlogdump(pymavlink_copy, tlog_path)
    assert res.returncode == 0, res.stderr[-2000:]
    msgs = [json.loads(line) for line in res.stdout.splitlines() if line.startswith("{")]
    frames = [m for m in msgs if m["meta"]["type"] == "HALE_STATE"]
    # every frame is in the tlog; the recording's states hold a held state the lockstep vehicle
    # repeated while it waited once
    states = [
        m for i, m in enumerate(frames) if i == 0 or m["data"]["time_unix_us"] != frames[i - 1]["data"]["time_unix_us"]
    ]
    recorded = [m.json() for m in open_recording(mcap).iter_messages([tp.STATE_TOPIC])]
    assert len(frames) >= len(states) == len(recorded) > 200
    for m in states:  # a HALE_STATE frame is stamped with its own vehicle time
        assert m["meta"]["timestamp"] == pytest.approx(m["data"]["time_unix_us"] * 1e-6, abs=1e-3)
    assert [m["data"]["h"] for m in states] == pytest.approx(
        [s["h"] for s in recorded], abs=1e-3
    )  # float32 on the wire

    # the frames of one 80 s planning period carry the vehicle's 1 Hz clock, not one stamp
    plans = [m.json() for m in open_recording(mcap).iter_messages([tp.PLAN_TOPIC])]
    assert len(plans) >= 3
    for plan in plans[1:3]:
        stamps = {
            round(m["meta"]["timestamp"], 3) for m in msgs if plan["t0"] <= m["meta"]["timestamp"] < plan["next_due"]
        }
        assert plan["next_due"] - plan["t0"] == pytest.approx(80.0)
        assert len(stamps) >= 75, sorted(stamps)

    assert main(["dialect", "uninstall", "--pymavlink", str(pymavlink_copy / "pymavlink")]) == 0
    assert "removed" in capsys.readouterr().out
    assert not (v20 / "hale.py").exists() and not (v20 / "hale.xml").exists()
    assert _mavlogdump(pymavlink_copy, tlog_path, "--types", "HALE_STATE").returncode != 0


def test_install_is_idempotent_and_keeps_foreign_files(pymavlink_copy: pathlib.Path) -> None:
    target = pymavlink_copy / "pymavlink"
    v20 = target / "dialects" / "v20"
    assert [c.action for c in dialect.install(target)] == ["created", "created"]
    assert [c.action for c in dialect.install(target)] == ["unchanged", "unchanged"]
    assert [c.action for c in dialect.uninstall(target)] == ["removed", "removed"]
    assert [c.action for c in dialect.uninstall(target)] == ["absent", "absent"]
    (v20 / "hale.py").write_text("# someone else's hale dialect\n")
    with pytest.raises(dialect.DialectError, match="not this project's hale.py; pass --force"):
        dialect.install(target)
    with pytest.raises(dialect.DialectError, match="not removed"):
        dialect.uninstall(target)
    assert (v20 / "hale.py").read_text() == "# someone else's hale dialect\n"
    assert [c.action for c in dialect.install(target, force=True)] == ["replaced", "created"]
    # another version of the project's own files (an older install) is replaced without --force
    (v20 / "hale.xml").write_text(dialect.shipped()["xml"].read_text().replace("<version>", "<!-- old --><version>"))
    assert [c.action for c in dialect.install(target)] == ["unchanged", "replaced"]
    (v20 / "hale.py").write_text(dialect.shipped()["py"].read_text() + "\n# older\n")
    assert [c.action for c in dialect.uninstall(target)] == ["removed", "removed"]
    # the originals the copy links to were never touched
    assert not (dialect.pymavlink_dir() / "dialects" / "v20" / "hale.xml").exists()


def test_cli_errors_are_one_line(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["dialect", "install", "--pymavlink", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("gcs-planner: ") and "not a pymavlink package" in err and len(err.splitlines()) == 1
    assert main(["dialect", "xml"]) == 0
    assert capsys.readouterr().out == dialect.shipped()["xml"].read_text(encoding="utf-8")
    assert main(["dialect", "path"]) == 0
    assert str(dialect.shipped()["py"]) in capsys.readouterr().out
    assert dialect.target_dir() == dialect.pymavlink_dir() / "dialects" / "v20"  # default: the active pymavlink


@pytest.mark.slow
def test_mavproxy_decodes_hale_state_after_install(pymavlink_copy: pathlib.Path) -> None:
    """``mavproxy.py --dialect hale`` starts and shows a HALE_STATE it receives (``status``)."""
    dialect.install(pymavlink_copy / "pymavlink")
    port = free_udp_port()
    proc = subprocess.Popen(
        [
            str(BIN / "mavproxy.py"),
            f"--master=udpin:127.0.0.1:{port}",
            "--dialect",
            "hale",
            "--default-modules=",
            "--state-basedir",
            str(pymavlink_copy),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=_env(pymavlink_copy),
        cwd=pymavlink_copy,
    )
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()  # type: ignore[arg-type]
    mav = hale.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [
        mav.heartbeat_encode(hale.MAV_TYPE_FIXED_WING, hale.MAV_AUTOPILOT_GENERIC, 0, 0, 4).pack(mav),
        mav.hale_state_encode(
            1_482_329_710_000_000,
            0,
            1.0,
            2.0,
            18_288.0,
            32.5,
            0.0,
            0.0,
            3.4e7,
            0.0,
            2863.0,
            0.0,
            0.0,
            0.0,
            74.4,
            0.068,
            0.036,
            74.4,
            0.068,
            0.036,
            15,
            7,
            0,
            0,
            0,
        ).pack(mav),
    ]
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline and proc.poll() is None and "HALE_STATE {" not in "".join(lines):
                for raw in frames:
                    sock.sendto(raw, ("127.0.0.1", port))
                proc.stdin.write("status HALE_STATE\n")  # type: ignore[union-attr]
                proc.stdin.flush()  # type: ignore[union-attr]
                time.sleep(0.5)
    finally:
        proc.kill()
        proc.wait(10)
    out = "".join(lines)
    assert "HALE_STATE {" in out and "active_plan_id : 7" in out, out[-3000:]


def test_the_xml_generates_c_headers_as_documented(tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    """docs/recording.md: ``gcs-planner dialect xml > hale.xml`` beside the standard common.xml and
    ``mavgen.py --lang C --wire-protocol 2.0 hale.xml`` (what QGroundControl builds from)."""
    assert main(["dialect", "xml"]) == 0
    (tmp_path / "hale.xml").write_text(capsys.readouterr().out, encoding="utf-8")
    for name in ("common.xml", "standard.xml", "minimal.xml"):
        shutil.copyfile(dialect.target_dir() / name, tmp_path / name)
    res = subprocess.run(
        [str(BIN / "mavgen.py"), "--lang", "C", "--wire-protocol", "2.0", "--output", "c", "hale.xml"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    header = (tmp_path / "c" / "hale" / "mavlink_msg_hale_state.h").read_text()
    assert "#define MAVLINK_MSG_ID_HALE_STATE 54002" in header
    doc = (pathlib.Path(__file__).parents[1] / "docs" / "recording.md").read_text(encoding="utf-8")
    assert "gcs-planner dialect xml > hale.xml" in doc and "mavgen.py --lang C --wire-protocol 2.0 hale.xml" in doc
    ids = ", ".join(
        f"{m} ({getattr(hale, 'MAVLINK_MSG_ID_' + m)})" for m in ("HALE_PLAN_CHUNK", "HALE_PLAN_ACK", "HALE_STATE")
    )
    assert f"`common.xml` plus {ids}" in doc
