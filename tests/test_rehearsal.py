"""Short rehearsals in the loop: the vehicle subprocess, the planner, the recording.

Minutes of vehicle time at dawn and at noon, the failure policy with injected solver
failures, a lost plan chunk, model mismatch, a vehicle restart, and the recovery of a
recording cut short.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from helpers import free_udp_port

from gcs_planner.cli import main
from gcs_planner.link import VehicleLink
from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import EVENT_TOPIC, PLAN_TOPIC, SOLVE_TOPIC, STATE_TOPIC
from gcs_planner.log.writer import Recorder
from gcs_planner.loop import PlannerLoop
from gcs_planner.run_settings import LoopConfig, RehearsalConfig
from gcs_planner.runs.planners import make_planner
from gcs_planner.runs.rehearse import rehearse
from gcs_planner.testing.faults import FaultInjection
from gcs_planner.tools.recover import recover

pytestmark = pytest.mark.slow

MINUTES = 12.0 / 60.0  # 12 minutes of vehicle time: 9 plans


def _vehicle_pid(path: Path) -> int:
    """The vehicle subprocess of a rehearsal, from the event that recorded its start."""
    return next(e["data"]["pid"] for e in _events(path) if e["kind"] == "vehicle")


def _alive(pid: int) -> bool:
    """True while process ``pid`` runs (Linux: /proc; an exited zombie does not count)."""
    try:
        done, _ = os.waitpid(pid, os.WNOHANG)
        if done:
            return False
    except ChildProcessError:
        pass
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False


def _events(path: Path) -> list[dict]:
    return [m.json() for m in open_recording(path).iter_messages([EVENT_TOPIC])]


@pytest.fixture(scope="module")
def dawn_nmpc(dawn_nmpc_run):
    """The NMPC for 12 min from the winter dawn (conftest.py: flown once for the whole test run)."""
    assert dawn_nmpc_run["hours"] == pytest.approx(MINUTES, abs=1.0 / 3600.0)
    return dawn_nmpc_run


def test_dawn_nmpc_rehearsal(dawn_nmpc, params):
    s = dawn_nmpc
    assert s["hours"] == pytest.approx(MINUTES, abs=1.0 / 3600.0)
    assert s["n_solves"] == 9 and s["n_failed"] == 0 and s["n_rejected"] == 0
    assert s["max_radius_m"] <= params.limits.station_radius_hard
    assert s["solve_s_max"] < 5.0
    # the link's own CPU is measured: some microseconds a frame, less than the run's wall time
    assert 0.0 < s["link_cpu_s"] < s["wall_s"] and 1e-6 < s["link_cpu_s"] / s["frames_rx"] < 1e-3
    # at dawn the battery pays for the flight: about 2.9 kW for 12 min, minus a little sun
    spent = params.battery.initial_energy / 1e6 - s["E_end_MJ"]
    assert 0.5 < spent < 2.5
    rec = open_recording(Path(s["mcap"]))
    topics = rec.topics()
    assert not rec.truncated
    for t in (
        "/mavlink/downlink",
        "/mavlink/uplink",
        STATE_TOPIC,
        PLAN_TOPIC,
        SOLVE_TOPIC,
        "/config",
        "/params",
        "/summary",
        "/telemetry/location",
    ):
        assert topics.get(t, 0) > 0, t
    assert topics[STATE_TOPIC] >= MINUTES * 3600 - 5
    assert topics[PLAN_TOPIC] == 9
    assert "versions" in rec.metadata()
    plan = next(m.json() for m in rec.iter_messages([PLAN_TOPIC]))
    assert len(plan["states"]) == 113 and len(plan["controls"]) == 112


def test_noon_nmpc_gains_over_orbit(tmp_path, noon_nmpc_run):
    """At winter noon the NMPC collects more energy than the orbit over the same 12 minutes
    (the NMPC's run is conftest.py's, shared with test_repeatable.py)."""
    common = dict(season="winter", hours=MINUTES, start_offset_h=4.0, out_dir=tmp_path, progress=False)
    nmpc = noon_nmpc_run
    assert (nmpc["planner"], nmpc["hours"]) == ("nmpc", pytest.approx(MINUTES, abs=1.0 / 3600.0))
    orbit = rehearse(RehearsalConfig(planner="orbit", **common))
    assert nmpc["t_start_utc"] == orbit["t_start_utc"]
    assert nmpc["n_failed"] == 0
    assert nmpc["TE_end_MJ"] > orbit["TE_end_MJ"]
    assert orbit["E_end_MJ"] > 40.0  # charging since dawn (initial 34.4 MJ)


@pytest.fixture(scope="session")
def faulty_nmpc(tmp_path_factory):
    """12 min of the NMPC with both faults injected: solver failures (calls 2, 3, 5) and a first
    send lost of chunk 7 of the 3rd and chunk 18 of the 5th plan uplinked (one rehearsal for
    the two tests below: each fault is looked for in what the run recorded of it)."""
    return rehearse(
        RehearsalConfig(planner="nmpc", hours=MINUTES, out_dir=tmp_path_factory.mktemp("faulty"), progress=False),
        FaultInjection(fail_solves=(2, 3, 5), drop_chunks=((3, 7), (5, 18))),
    )


def test_injected_solver_failures_are_recovered(faulty_nmpc):
    s = faulty_nmpc
    assert s["n_solves"] == 9 and s["n_failed"] == 3 and s["n_rejected"] == 0
    solves = [m.json() for m in open_recording(Path(s["mcap"])).iter_messages([SOLVE_TOPIC])]
    assert [x["policy"] for x in solves][2:6] == ["previous-tail", "previous-tail", "warm", "previous-tail"]
    kinds = [e["kind"] for e in _events(Path(s["mcap"]))]
    assert kinds.count("solver-failure") == 3
    assert "mode" not in kinds  # the vehicle stayed in GUIDED: no failsafe


def test_lost_plan_chunk_is_resent(faulty_nmpc):
    s = faulty_nmpc
    assert s["n_rejected"] == 0 and s["n_solves"] == 9
    resent = [e for e in _events(Path(s["mcap"])) if e["kind"] == "chunk-resent"]
    ids = [m.json()["plan_id"] for m in open_recording(Path(s["mcap"])).iter_messages([PLAN_TOPIC])]
    assert {e["data"]["plan_id"] for e in resent} == {ids[2], ids[4]}
    assert ids == sorted(ids) and len(set(ids)) == len(ids)


def test_model_mismatch(tmp_path):
    """The planner's model believes in a 5 % lighter aircraft and a better motor: the loop
    still runs without failures and stays on station."""
    model = tmp_path / "optimistic.toml"
    model.write_text('base = "martin2018"\nmass = 332.2\n[propulsion]\nmotor_efficiency = 0.97\n')
    s = rehearse(
        RehearsalConfig(planner="nmpc", hours=MINUTES, out_dir=tmp_path, progress=False, planner_aircraft=str(model))
    )
    assert s["n_failed"] == 0 and s["n_rejected"] == 0
    assert s["max_radius_m"] < 3300.0


def test_a_5_km_station_from_the_aircraft_file_is_flown_by_the_nmpc(tmp_path):
    """The station of the aircraft TOML reaches the NMPC's constraints, the orbit fallback and
    the vehicle's fence: the plans use the 5 km circle, nothing fails, nothing is breached."""
    wide = tmp_path / "wide.toml"
    wide.write_text('base = "martin2018"\n[limits]\nstation_radius = 5000.0\nstation_radius_hard = 5500.0\n')
    s = rehearse(RehearsalConfig(planner="nmpc", hours=MINUTES, out_dir=tmp_path, progress=False, aircraft=str(wide)))
    assert s["n_failed"] == 0 and s["n_rejected"] == 0 and s["vehicle_breaches"] == 0
    radii = [
        max(math.hypot(row["x"], row["y"]) for row in m.json()["states"])
        for m in open_recording(Path(s["mcap"])).iter_messages([PLAN_TOPIC])
    ]
    assert 4500.0 < max(radii) <= 5500.0 + 1.0  # beyond the 3.3 km of the default station
    assert s["max_radius_m"] <= 5500.0


def _udp_ports_held() -> set[int]:
    """The UDP ports this process's sockets are bound to on 127.0.0.1 (Linux: /proc)."""
    inodes = set()
    for fd in Path("/proc/self/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        f = line.split()
        host, port = f[1].split(":")
        if f[9] in inodes and host == "0100007F":
            ports.add(int(port, 16))
    return ports


def test_the_ground_station_holds_its_port_before_it_names_it(tmp_path, monkeypatch):
    """The port the vehicle is told to send to is bound by this process from before the
    planner is built (seconds for the NMPC) to the end: no other process can take it between
    choosing it and listening on it (it once did, in a suite of 780 tests: "port already in
    use")."""
    import contextlib

    from gcs_planner.log.topics import CONFIG_TOPIC
    from gcs_planner.runs import rehearse as rehearse_mod

    held: list[set[int]] = []
    build = rehearse_mod._planner_model

    @contextlib.contextmanager
    def watched(*args, **kw):
        held.append(_udp_ports_held())
        with build(*args, **kw) as model:
            yield model

    monkeypatch.setattr(rehearse_mod, "_planner_model", watched)
    s = rehearse(RehearsalConfig(planner="orbit", hours=MINUTES, out_dir=tmp_path, progress=False))
    cmd = next(open_recording(Path(s["mcap"])).iter_messages([CONFIG_TOPIC])).json()["vehicle_command"]
    port = int(cmd[cmd.index("--gcs") + 1].rsplit(":", 1)[1])
    assert held and port in held[0]


def test_vehicle_restart_is_detected_and_flown_through(tmp_path):
    """The restarted vehicle comes from a new port: with signing its signed heartbeat moves the
    binding (an unsigned link never moves it: anyone could send that heartbeat)."""
    port = free_udp_port()
    key = bytes(range(32))
    (tmp_path / "key").write_bytes(key)
    cmd = [
        sys.executable,
        "-m",
        "sitl_aircraft.cli",
        "--gcs",
        f"udpout:127.0.0.1:{port}",
        "--lockstep",
        "--hours",
        "1",
        "--signing-key",
        str(tmp_path / "key"),
    ]
    from sitl_aircraft.mission import dawn_utc, season
    from sitl_aircraft.params import load_params
    from sitl_aircraft.sun import SunTable

    p = load_params()
    t0 = dawn_utc(season("winter"), p.site)
    sun = SunTable.compute(p.site, p.solar, t0 - 3600, t0 + 3 * 3600)
    mcap = tmp_path / "restart.mcap"
    first = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    second = None
    try:
        with Recorder(mcap) as rec, VehicleLink(f"udpin:127.0.0.1:{port}", recorder=rec, signing_key=key) as link:
            link.wait_heartbeat(60)
            loop = PlannerLoop(link, make_planner("orbit", p, sun), p, sun, recorder=rec, config=LoopConfig())
            done: dict = {}
            runner = threading.Thread(target=lambda: done.update(r=loop.run(t0 + 600.0)))
            runner.start()
            link.wait_state(after=t0 + 300.0, timeout_s=60)
            first.kill()
            first.wait()
            second = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            runner.join(timeout=120)
            assert not runner.is_alive()
            res = done["r"]
            assert link.restarts == 1 and link.link.stats.rebinds == 1
            assert res.final_state is not None and res.final_state.t >= t0 + 600.0
            kinds = [e.kind for e in link.events()]
            assert "vehicle-restart" in kinds and "resync" in kinds
    finally:
        for proc in (first, second):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()


def test_truncated_recording_is_recovered(dawn_nmpc, tmp_path):
    src = Path(dawn_nmpc["mcap"])
    cut = tmp_path / "cut.mcap"
    data = src.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    reader = open_recording(cut)
    assert reader.truncated
    n_states = sum(1 for _ in reader.iter_messages([STATE_TOPIC]))
    assert n_states > 100
    assert main(["recover", str(cut), "-o", str(tmp_path / "fixed.mcap")]) == 0
    fixed = open_recording(tmp_path / "fixed.mcap")
    assert not fixed.truncated and fixed.topics()[STATE_TOPIC] == n_states
    times = np.array([m.json()["t"] for m in fixed.iter_messages([STATE_TOPIC])])
    assert np.all(np.diff(times) >= 0)  # a lockstep hold repeats its instant


def test_killed_rehearsal_is_readable_and_recoverable(tmp_path):
    """SIGKILL the ground station mid-run: the recording on disk reads up to its last flush
    (the recorder test checks that bound), with no gap in the states, and recovers; the
    vehicle subprocess goes with its parent."""
    import time

    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--planner",
            "orbit",
            "--hours",
            "2",
            "--out",
            str(out),
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        files: list[Path] = []
        while time.monotonic() < deadline:
            files = list(out.glob("*.mcap"))
            if files and files[0].stat().st_size > 300_000:
                break
            time.sleep(0.1)
        assert files, "no recording appeared"
        proc.kill()
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    reader = open_recording(files[0])
    assert reader.truncated
    times = np.array([m.json()["t"] for m in reader.iter_messages([STATE_TOPIC])])
    assert times.size > 100
    assert np.all(np.diff(times) <= 1.0 + 1e-6)
    rep = recover(files[0], tmp_path / "fixed.mcap")
    # every recorded state, and the vehicle's own record of what it flew after them (its onboard log, merged)
    assert (
        rep.source_truncated
        and open_recording(tmp_path / "fixed.mcap").topics()[STATE_TOPIC] == times.size + rep.onboard_states
    )
    pid = _vehicle_pid(files[0])
    deadline = time.monotonic() + 10.0
    while _alive(pid) and time.monotonic() < deadline:  # it gets SIGTERM when its parent dies
        time.sleep(0.2)
    if _alive(pid):  # don't leak it either way
        os.kill(pid, signal.SIGKILL)
        raise AssertionError("the vehicle outlived the killed ground station")


def test_ctrl_c_ends_both_cleanly(tmp_path):
    """SIGINT: the loop stops at its next period, the recording is finished (with its
    summary), the vehicle is stopped, and the exit status says interrupted (130)."""
    import time

    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--planner",
            "orbit",
            "--hours",
            "24",
            "--out",
            str(tmp_path),
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(f.stat().st_size > 200_000 for f in tmp_path.glob("*.mcap")):
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 130, out
    assert "(interrupted)" in out
    rec = open_recording(next(tmp_path.glob("*.mcap")))
    assert not rec.truncated and rec.topics()["/summary"] == 1
    assert not _alive(_vehicle_pid(next(tmp_path.glob("*.mcap"))))


def test_ctrl_c_at_the_terminal_reaches_no_worker(tmp_path):
    """Ctrl-C at a terminal signals the whole process group: the NMPC's solver process ignores it
    (no traceback of its reaches the user), the run ends with its summary and 130, and no child
    is left."""
    import time

    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--planner",
            "nmpc",
            "--hours",
            "24",
            "--out",
            str(tmp_path),
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not any(f.stat().st_size > 600_000 for f in tmp_path.glob("*.mcap")):
        time.sleep(0.1)  # half an hour flown, a few forecasts done
    children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
    os.killpg(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert "(interrupted)" in out and "Traceback" not in out, out
    assert len(children) >= 2  # the vehicle and the solver process (and the resource tracker)
    time.sleep(1.0)
    assert not [c for c in children if _alive(int(c))]


def test_the_planning_grid_reaches_the_loop_and_the_nmpc(tmp_path):
    """A planning file's [grid] is the grid flown: 40 s re-plans of a 10 min horizon at 8 s."""
    planning = tmp_path / "grid.toml"
    planning.write_text("[grid]\nshift_s = 40.0\nhorizon_s = 600.0\n")
    out = tmp_path / "run"
    assert (
        main(
            [
                "rehearse",
                "--planner",
                "nmpc",
                "--hours",
                "0.1",
                "--out",
                str(out),
                "--planning-config",
                str(planning),
                "--quiet",
                "--json",
            ]
        )
        == 0
    )
    plans = [m.json() for m in open_recording(next(out.glob("*.mcap"))).iter_messages([PLAN_TOPIC])]
    assert len(plans) == 9  # 360 s / 40 s
    assert all(p["next_due"] - p["t0"] == 40.0 and len(p["controls"]) == 75 for p in plans)


def test_hostile_conditions_are_flown_recorded_and_repeated(tmp_path, orbit_cli_run):
    """A rehearsal in wind and gusts with noisy sensors (the vehicle's [disturbances]): the
    vehicle's configuration is recorded in full, and --like flies it again identically (the
    vehicle file gone); the calm run from the same dawn (conftest.py's) is elsewhere by then."""
    from helpers import flight_content

    from gcs_planner.log.run_config import RecordedConfig

    windy = tmp_path / "windy.toml"
    windy.write_text("[disturbances]\nwind_north = 6.0\ngust_std = 1.5\nsensor_noise = true\nseed = 11\n")
    runs = []
    for args in (["--vehicle-config", str(windy)], None):
        out = tmp_path / f"run{len(runs)}"
        like = [] if args is not None else ["--like", str(runs[0])]
        assert (
            main(
                [
                    "rehearse",
                    "--planner",
                    "orbit",
                    "--hours",
                    "0.05",
                    "--out",
                    str(out),
                    "--quiet",
                    "--json",
                    *(args or []),
                    *like,
                ]
            )
            == 0
        )
        runs.append(next(out.glob("*.mcap")))
        if args is not None:
            windy.unlink()
    a, b = (RecordedConfig.from_recording(p).vehicle_config for p in runs)
    assert a.disturbances.wind_north == 6.0 and a.disturbances.sensor_noise and a.disturbances == b.disturbances
    assert a.station.radius == 3300.0  # the fence is the station's hard radius
    fa, fb = (flight_content(p, (STATE_TOPIC,))[STATE_TOPIC] for p in runs)
    assert len(fa) > 150 and fa == fb
    calm = orbit_cli_run  # the same orbit from the same dawn, calm, 0.1 h
    assert calm["planner"] == "orbit"
    assert RecordedConfig.from_recording(Path(calm["mcap"])).t_start == RecordedConfig.from_recording(runs[0]).t_start
    fc = dict(flight_content(Path(calm["mcap"]), (STATE_TOPIC,))[STATE_TOPIC])
    t_end, windy_end = fa[-1]
    assert fc[t_end]["t"] == windy_end["t"] and fc[t_end]["x"] != windy_end["x"]  # the wind moved the aircraft


@pytest.mark.parametrize(
    "option, value, says",
    [
        ("--hours", "-1", "hours = -1.0 is out of range"),
        ("--hours", "nan", "hours = nan"),
        ("--hours", "1e9", "hours = 1000000000.0"),
        ("--hours", "0", "hours = 0.0"),
        ("--speedup", "-3", "speedup = -3.0"),
        ("--speedup", "nan", "speedup = nan"),
        ("--start-hours", "nan", "start_offset_h = nan"),
        ("--start-hours", "1e9", "start_offset_h = 1000000000.0"),
        ("--aircraft", "/bin/ls", "cannot read an aircraft TOML file"),
        ("--vehicle-config", "/bin/ls", "cannot read a vehicle TOML file"),
    ],
)
def test_absurd_options_are_refused_at_once_in_one_line(option, value, says, tmp_path, capsys):
    """No vehicle is started, no recording is left, no traceback: one line and exit status 2.
    The first case as a process of its own (what a user runs), the others through the same
    command line in this process (the refusal is the same code; no interpreter to start)."""
    args = ["rehearse", "--planner", "orbit", "--quiet", "--out", str(tmp_path), option, value]
    if (option, value) == ("--hours", "-1"):
        res = subprocess.run(
            [sys.executable, "-m", "gcs_planner.cli", *args], capture_output=True, text=True, timeout=60
        )
        status, err = res.returncode, res.stderr
    else:
        status = main(args)
        err = capsys.readouterr().err
    assert status == 2 and says in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and not list(tmp_path.glob("*.mcap"))


@pytest.mark.wall_clock
@pytest.mark.slow
def test_a_plan_that_never_got_through_is_not_a_tail_to_fall_back_on(tmp_path):
    """The 3rd plan uplinked is lost (no chunk arrives) and the solves around its loss fail: the
    failure policy falls back on the tail of a plan the vehicle accepted or on the orbit, never
    on the lost plan (or on one planned after it): a vehicle flying the lost plan's orbit
    replacement chased such a tail out of its station (bench_soak, a 47 s pause in the first
    uplink: 4086 m against the 3300 m fence)."""
    s = rehearse(
        RehearsalConfig(planner="nmpc", hours=MINUTES, out_dir=tmp_path, progress=False),
        FaultInjection(fail_solves=(3, 4, 5), lose_plans=(3,)),
    )
    solves = [m.json() for m in open_recording(Path(s["mcap"])).iter_messages([SOLVE_TOPIC])]
    plans = [m.json()["plan_id"] for m in open_recording(Path(s["mcap"])).iter_messages([PLAN_TOPIC])]
    lost = solves[2]["plan_id"]
    assert lost not in plans and s["n_rejected"] >= 1
    after = [x for x in solves[3:] if x["policy"] != "warm"]
    assert after and all(x["policy"] == "orbit" for x in after), [(x["policy"], x["status"]) for x in solves]
    assert s["vehicle_breaches"] == 0 and s["max_radius_m"] < 3300.0


def test_a_run_that_ends_between_two_vehicle_steps_ends_on_the_hold(tmp_path):
    """``--hours 0.023`` ends at 82.8 s, between two of the vehicle's 1 s steps: the lockstep
    vehicle holds on the last plan at 82 s, and the run ends there (it used to wait the whole
    state timeout, 30 s, for a state at 82.8 s that never comes, then end silently)."""
    s = rehearse(RehearsalConfig(planner="orbit", hours=0.023, out_dir=tmp_path, progress=False))
    ends = [e for e in _events(Path(s["mcap"])) if e["kind"] == "end"]
    assert ends == []
    states = [m.json() for m in open_recording(Path(s["mcap"])).iter_messages([STATE_TOPIC])]
    assert states[-1]["t"] - states[0]["t"] == pytest.approx(82.0, abs=1e-6)
