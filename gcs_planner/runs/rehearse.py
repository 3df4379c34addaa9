"""A SITL mission rehearsal: start the vehicle, plan for it over loopback, record, summarise.

``gcs-planner rehearse`` starts ``sitl-aircraft`` as a subprocess (lockstep by default) that
sends to a UDP port this process listens on, runs :class:`~gcs_planner.loop.PlannerLoop`
until the requested vehicle time, and ends both cleanly (also on Ctrl-C: the recording is
finished and the vehicle stopped).  ``gcs-planner fly`` runs the same loop for a vehicle that
is already running.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import functools
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Iterator, TextIO

from gcs_planner.child_process import die_with_parent
from gcs_planner.errors import RunError
from gcs_planner.link import LinkTimeout, StateEnvelope, VehicleLink
from gcs_planner.log.run_config import config_record, write_aircraft_toml, write_vehicle_toml
from gcs_planner.log.topics import CONFIG_TOPIC, EVENT_TOPIC, SUMMARY_TOPIC, EventRecord, SolveRecord, VehicleState
from gcs_planner.log.writer import Recorder, RecorderError, RecorderStoppedError
from gcs_planner.loop import LoopResult, PlannerLoop
from gcs_planner.run_settings import LoopConfig, RehearsalConfig
from gcs_planner.runs.planners import make_planner
from gcs_planner.runs.standalone import nmpc_seed
from gcs_planner.runs.summary import objective_of, summarise
from gcs_planner.testing.faults import NO_FAULTS, FaultInjection
from sitl_aircraft.dialect import hale
from sitl_aircraft.mission import Station, utc_iso
from sitl_aircraft.params import PRESETS, AircraftParams, ConfigError
from sitl_aircraft.signals import StopFlag
from sitl_aircraft.sun import SunTable
from sitl_aircraft.vehicle import VehicleConfig, load_vehicle_config, with_station
from sitl_aircraft.vehicle.config import StartConfig
from sitl_aircraft.wind import parse_wind

__all__ = ["RehearsalConfig", "rehearse", "fly", "summarise", "RehearsalError"]


#: Vehicle seconds between recording flushes: a killed run loses at most about this much.
FLUSH_PERIOD_S = 10.0
#: The vehicle's onboard log beside the recording (``LOG.onboard``; sitl_aircraft.onboard_log),
#: removed when the recording was finished without a failed write.
ONBOARD_SUFFIX = ".onboard"
#: The UDP port on 127.0.0.1 the rehearsal's ground station listens on for its vehicle; 0: one
#: the kernel picks when the link opens (a flood test sets a port it knows beforehand).
LISTEN_PORT = 0


class RehearsalError(RunError, RuntimeError):
    """The rehearsal could not run (vehicle did not start, link lost)."""


#: The surveillance mission's start (Hosseini & Mesbahi Table 1): 2012-04-01 01:00 local time.
SURVEY_DATE, SURVEY_START_LOCAL_H = "2012-04-01", 1.0


def survey_start(params: AircraftParams) -> str:
    """The surveillance mission's start at the aircraft's site, ISO 8601 UTC: 01:00 local time
    (the site's ``utc_offset_h``, -7 h at the seed's San Diego) on 2012-04-01."""
    local = dt.datetime.fromisoformat(SURVEY_DATE) + dt.timedelta(hours=SURVEY_START_LOCAL_H)
    return (local - dt.timedelta(hours=params.site.utc_offset_h)).isoformat()


def surveillance_nmpc(base: Any, objective: str, params: AircraftParams, from_file: bool) -> Any:
    """The NMPC configuration of a surveillance rehearsal: ``base`` with ``objective``
    (:data:`gcs_planner.nmpc.config.OBJECTIVES`).  Unless the planning file (``from_file``)
    sets them, an aircraft whose least-power trim speed lies below ``base.v_min`` (the
    published runs' 15 m/s: the small hosseini2013 flies at 10 m/s) gets the speed range of the
    survey's envelope (:class:`gcs_planner.survey.mission.Mission`: 10 to 25 m/s, the seed's
    V_0 and V_max)."""
    from gcs_planner.survey.mission import Mission
    from sitl_aircraft.trim import TrimSolver

    if params.sensor.model == "none":
        raise ConfigError(
            f"objective {objective!r} needs an aircraft with a [sensor]; {params.name} has none "
            "(martin2018-surveillance is martin2018 with an example sensor)"
        )
    cfg = base.replace(objective=objective)
    if not from_file and TrimSolver(params).min_power_orbit().V < cfg.v_min:
        m = Mission()
        cfg = cfg.replace(v_min=m.v_min, v_max=m.v_max)
    return cfg


class Progress:
    """One status line on stderr: vehicle time, battery, altitude, last solve time."""

    def __init__(self, t0: float, hours: float, stream: TextIO | None = None, enabled: bool = True) -> None:
        """``stream``: where the line goes (default: ``sys.stderr`` as it is when the run starts)."""
        self.t0, self.hours = t0, hours
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = enabled and self.stream.isatty()
        self._last_wall = 0.0
        self._last_hour = -1
        self.wall0 = time.monotonic()
        self.margin: str = "   -   "

    def set_forecast(self, forecast: dict[str, Any]) -> None:
        """Show the latest forecast's night margin (``/planner/forecast``) on the line."""
        self.margin = f"{forecast['margin_MJ']:+6.1f} MJ" + ("" if forecast["survives"] else " !")

    def __call__(self, st: VehicleState | None, rec: SolveRecord | None) -> None:
        if not self.enabled or st is None:
            return
        el_h = (st.t - self.t0) / 3600.0
        frac = min(max(el_h / self.hours, 0.0), 1.0)
        solve = f"{rec.solve_s * 1e3:5.0f} ms" if rec is not None else "   -"
        line = (
            f"[{'#' * int(frac * 30):<30}] {el_h:5.2f}/{self.hours:g} h  battery {st.E / 1e6:6.2f} MJ  "
            f"h {st.h:7.0f} m  night margin {self.margin}  {st.mode:<7} solve {solve}  wall "
            f"{time.monotonic() - self.wall0:5.0f} s"
        )
        now = time.monotonic()
        if self.tty:
            if now - self._last_wall > 0.2:
                self.stream.write("\r" + line)
                self.stream.flush()
                self._last_wall = now
        elif int(el_h) != self._last_hour:
            self._last_hour = int(el_h)
            self.stream.write(line + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _start_speed(cfg: RehearsalConfig, params: AircraftParams) -> float:
    """The airspeed of an origin start, m/s: the NMPC's v_min when the least-power speed lies
    below it (hosseini2013: 10 m/s, the seed's V_0, instead of 5.9), else 0 (that speed)."""
    from sitl_aircraft.trim import TrimSolver

    if cfg.planner != "nmpc" or cfg.nmpc_config is None:
        return 0.0
    return float(cfg.nmpc_config.v_min) if TrimSolver(params).min_power_orbit().V < cfg.nmpc_config.v_min else 0.0


def _meters_coverage(cfg: RehearsalConfig, params: AircraftParams) -> bool:
    """Whether the run records ``/mission/coverage``: an NMPC with a coverage objective for an
    aircraft with a sensor."""
    return cfg.planner == "nmpc" and objective_of(cfg) != "energy" and params.sensor.model != "none"


#: Telemetry the ground station asks for (vehicle-time seconds between messages): the full
#: state every second for the planner and the recording, position and attitude every second
#: for standard tools watching a replay, the rest every 10 s.
STREAM_INTERVALS_S = {
    hale.MAVLINK_MSG_ID_HALE_STATE: 1.0,
    hale.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1.0,
    hale.MAVLINK_MSG_ID_ATTITUDE: 1.0,
    hale.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    hale.MAVLINK_MSG_ID_SYS_STATUS: 10.0,
    hale.MAVLINK_MSG_ID_BATTERY_STATUS: 10.0,
    hale.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
    hale.MAVLINK_MSG_ID_SYSTEM_TIME: 10.0,
}


def _setup_link(link: VehicleLink, rec: Recorder | None, t_wait: float = 60.0) -> dict[str, float]:
    link.wait_heartbeat(timeout_s=t_wait)
    for msg_id, interval in STREAM_INTERVALS_S.items():
        link.set_message_interval(msg_id, interval)
    return link.fetch_params()


@contextlib.contextmanager
def _planner_model(
    cfg: RehearsalConfig, params_truth: AircraftParams, station: Station
) -> Iterator[tuple[AircraftParams, Any]]:
    """The planner's parameters and, for the NMPC, its solver for ``station`` in a process of its
    own (:mod:`gcs_planner.nmpc.worker`: the link is handled on this process while it solves),
    started once the link holds its port and ended with the block."""
    params_model = cfg.planner_params(params_truth)
    if cfg.planner != "nmpc":
        yield params_model, None
        return
    from gcs_planner.nmpc import NmpcConfig
    from gcs_planner.nmpc.worker import SolverProcess

    def compiling(where: str) -> None:
        print(
            f"gcs-planner: compiling the NMPC's functions for this machine into {where} (once; about 1-2 min)",
            file=sys.stderr,
            flush=True,
        )

    with SolverProcess(
        params_model,
        cfg.nmpc_config or NmpcConfig(),
        grid=cfg.grid,
        station=station,
        compile=cfg.compile_nmpc,
        on_compile=compiling,
    ) as solver:
        yield params_model, solver


def _flown_nmpc(model: tuple[AircraftParams, Any]) -> Any:
    """The NMPC configuration the run's solver flies (fitted to the planner's aircraft,
    :func:`gcs_planner.nmpc.fit.fit_to_aircraft`), for /config; None without an NMPC."""
    return getattr(model[1], "config", None)


def _loop_config(cfg: RehearsalConfig) -> LoopConfig:
    """The loop's configuration for a rehearsal or flight (the one recorded and the one flown):
    ``hide_wind`` hides the vehicle's wind reports from the planner too."""
    return LoopConfig(grid=cfg.grid, lockstep=cfg.lockstep, wind_from_telemetry=not cfg.hide_wind)


def _stderr_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _day_sun(params: AircraftParams, t_start: float, hours: float) -> SunTable:
    """The sun table the loop flies: an hour before the start to two after the end, on whole UTC
    days (kept on disk by :mod:`sitl_aircraft.sun`: every run of the same days reads the one
    table, sampled at the run's own instants as if computed for its span)."""
    return SunTable.of_days(params.site, params.solar, t_start - 3600.0, t_start + (hours + 2.0) * 3600.0)


def _loop(
    link: VehicleLink,
    model: tuple[AircraftParams, Any],
    cfg: RehearsalConfig,
    rec: Recorder,
    t_start: float,
    stop: StopFlag,
    station: Station,
    faults: FaultInjection = NO_FAULTS,
) -> LoopResult:
    params_model, solver = model
    sun = _day_sun(params_model, t_start, cfg.hours)
    wind = (
        None
        if cfg.hide_wind
        else parse_wind(cfg.wind, site=params_model.site, t_start=t_start, t_end=t_start + cfg.hours * 3600.0)
    )
    planner = make_planner(
        cfg.planner,
        params_model,
        sun,
        cfg.nmpc_config,
        nmpc_solver=solver,
        grid=cfg.grid,
        station=station,
        t_end=t_start + cfg.hours * 3600.0,
        log=_stderr_line if cfg.progress else None,
        wind=wind,
        fly_seed=nmpc_seed,
    )
    progress = Progress(t_start, cfg.hours, enabled=cfg.progress)
    loop = PlannerLoop(
        link,
        planner,
        params_model,
        sun,
        recorder=rec,
        progress=progress,
        station=station,
        config=_loop_config(cfg),
        faults=faults,
        on_forecast=progress.set_forecast,
        wind=wind,
    )
    try:
        # a failed write to the recording (disk full) ends the run too, with its summary
        res = loop.run(t_start + cfg.hours * 3600.0, should_stop=lambda: stop.is_set() or rec.failure is not None)
    finally:
        progress.close()
    if rec.failure is not None:
        res.aborted = res.aborted or f"recording failed: {rec.failure}"
        res.interrupted = stop.is_set()
    return res


def reserve_name(out_dir: Path, stem: str) -> Path:
    """``out_dir/stem.mcap``, or ``stem-2.mcap``, ``stem-3.mcap``, ... when taken: created empty
    and exclusively, so two runs started in the same second in one directory never share a file."""
    for k in range(1, 10000):
        path = out_dir / (f"{stem}.mcap" if k == 1 else f"{stem}-{k}.mcap")
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
            return path
        except FileExistsError:
            continue
    raise RehearsalError(f"no free recording name like {stem}.mcap in {out_dir}")


@contextlib.contextmanager
def _unlink_if_empty(path: Path) -> Iterator[None]:
    """Remove ``path`` afterwards if it is still empty (reserved by :func:`reserve_name` for a
    recording that never started)."""
    try:
        yield
    finally:
        try:
            if path.stat().st_size == 0:
                path.unlink()
        except OSError:
            pass


def _write_summary(rec: Recorder, summary: dict[str, Any], t: float) -> None:
    """Record the summary on /summary; after a failed write to the file (disk full) it is not
    recorded (the summary says why in ``aborted``; printed either way)."""
    try:
        rec.write(SUMMARY_TOPIC, summary, t)
    except RecorderStoppedError:
        pass
    except RecorderError as exc:
        _stderr_line(f"summary not recorded: {exc}")


@contextlib.contextmanager
def signing_key_file() -> Iterator[tuple[bytes, Path]]:
    """A fresh 32-byte signing key and the file holding it (raw bytes, mode 0600, in a private
    temporary directory of mode 0700), both removed afterwards (a rehearsal removes the file as
    soon as its vehicle has read it: :func:`_rehearse`).  The key is never recorded."""
    key = secrets.token_bytes(32)
    d = Path(tempfile.mkdtemp(prefix="hale-signing-"))
    try:
        path = d / "signing.key"
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key)
        yield key, path
    finally:
        shutil.rmtree(d, ignore_errors=True)


def rehearse(cfg: RehearsalConfig, faults: FaultInjection = NO_FAULTS, live: Any = None) -> dict[str, Any]:
    """Run one rehearsal end to end; returns the summary (see :func:`summarise`).  ``faults``:
    test hooks (:mod:`gcs_planner.testing.faults`); ``live``: the run's live outputs
    (:class:`gcs_planner.live.LiveOutputs`), teed from its recorder, their counters in the summary."""
    from sitl_aircraft.trim import TrimSolver

    params = cfg.vehicle_params()
    station = cfg.station.resolve(params)  # the one station: planners, NMPC, the vehicle's fence and orbit
    # the vehicle starts on the station's orbit at h_min: too tight a circle is one line naming
    # the smallest radius (StationRadiusError) now, not a vehicle that never comes up
    TrimSolver(params).station_orbit(station.radius)
    t_start = cfg.t_start(params)  # on the node grid from dawn (or the exact start)
    vehicle_cfg = load_vehicle_config(cfg.vehicle_config) if cfg.vehicle_config else VehicleConfig()
    if cfg.wind is not None:  # validated here (one line), before the vehicle starts
        vehicle_cfg = dataclasses.replace(
            vehicle_cfg, disturbances=dataclasses.replace(vehicle_cfg.disturbances, wind=cfg.wind)
        )
        parse_wind(cfg.wind, site=params.site, t_start=t_start, t_end=t_start + cfg.hours * 3600.0)
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    mcap = (
        cfg.out_dir / cfg.mcap_name
        if cfg.mcap_name
        else reserve_name(cfg.out_dir, f"rehearsal-{cfg.case}-{cfg.planner}-{stamp}")
    )
    vehicle_log = mcap.with_suffix(".vehicle.log")
    with contextlib.ExitStack() as keys:
        keys.enter_context(_unlink_if_empty(mcap))  # a run that never started recording leaves no file
        key, key_path = None, None
        if cfg.signing:  # a fresh key for this run, handed to the vehicle in a file only the user can read
            key, key_path = keys.enter_context(signing_key_file())
        # the link first, on a port the kernel picks and this process holds from now on: no other
        # process can take it between choosing it and listening on it (the recorder is attached
        # before the vehicle starts, so no frame goes unrecorded)
        link = keys.enter_context(
            VehicleLink(
                f"udpin:127.0.0.1:{LISTEN_PORT}",
                chunk_filter=faults.chunk_filter(),
                signing_key=key,
                heartbeat_period_s=1.0 if cfg.lockstep else max(0.02, min(1.0, 1.0 / cfg.speedup)),
                envelope=StateEnvelope.of(params, station.radius_hard),
            )
        )
        if cfg.start_offset_h == 0 and cfg.start is None:
            when = ["--date", cfg.date] if cfg.date is not None else ["--season", cfg.season]
        else:
            when = ["--start", utc_iso(t_start)]
        cmd = [
            sys.executable,
            "-m",
            "sitl_aircraft.cli",
            "--gcs",
            f"udpout:127.0.0.1:{link.link.local_address[1]}",
            *when,
            "--hours",
            f"{cfg.hours + 0.5:g}",
            *(["--lockstep"] if cfg.lockstep else ["--speedup", f"{cfg.speedup:g}"]),
        ]
        # the vehicle flies the same aircraft (with the overrides: written in full beside the
        # recording) and fences the same station as the planner
        if cfg.aircraft_overrides:
            aircraft = str(write_aircraft_toml(params, mcap.with_suffix(".aircraft.toml")).resolve())
        else:
            aircraft = cfg.aircraft if cfg.aircraft in PRESETS else str(Path(cfg.aircraft).resolve())
        vehicle_cfg = with_station(dataclasses.replace(vehicle_cfg, aircraft=aircraft), station)
        if cfg.start_position != "orbit":
            vehicle_cfg = dataclasses.replace(
                vehicle_cfg,
                start=StartConfig(
                    position=cfg.start_position, altitude=float(cfg.start_altitude), speed=_start_speed(cfg, params)
                ),
            )
        cmd += ["--config", str(write_vehicle_toml(vehicle_cfg, mcap.with_suffix(".vehicle.toml")))]
        # the vehicle's onboard log: what it flew beyond what this process recorded (a kill -9 in
        # lockstep), merged by `gcs-planner recover`
        cmd += ["--onboard-log", str(mcap.with_suffix(ONBOARD_SUFFIX))]
        cmd += list(cfg.vehicle_args)
        if key_path is not None:
            cmd += ["--signing-key", str(key_path)]
        return _rehearse(
            cfg, faults, params, station, t_start, vehicle_cfg, mcap, link, vehicle_log, cmd, key, live, key_path
        )


def _rehearse(
    cfg: RehearsalConfig,
    faults: FaultInjection,
    params: AircraftParams,
    station: Station,
    t_start: float,
    vehicle_cfg: VehicleConfig,
    mcap: Path,
    link: VehicleLink,
    vehicle_log: Path,
    cmd: list[str],
    key: bytes | None,
    live: Any = None,
    key_file: Path | None = None,
) -> dict[str, Any]:
    """The rehearsal of :func:`rehearse` once its vehicle command is made; ``key_file``: the file
    holding the signing key, removed once the vehicle has answered with it (its first signed
    heartbeat: it has read the file), so a run killed later leaves no key on disk."""
    stop = StopFlag()  # set by Ctrl-C (_sigint_sets), read by the loop
    tic = time.monotonic()
    # overwrite: the file reserve_name created for this run (an explicit mcap_name must not exist)
    with (
        _planner_model(cfg, params, station) as model,
        Recorder(mcap, flush_period_s=FLUSH_PERIOD_S, overwrite=not cfg.mcap_name) as rec,
    ):
        if live is not None:
            live.attach(rec)
        rec.add_metadata("run", {"command": " ".join(cmd), "season": cfg.case, "planner": cfg.planner})
        if _meters_coverage(cfg, params):
            rec.meter_coverage(params.sensor)
        rec.write(
            CONFIG_TOPIC,
            config_record(
                cfg,
                vehicle_params=params,
                planner_params=model[0],
                t_start=t_start,
                vehicle_command=cmd,
                loop=_loop_config(cfg),
                vehicle_config=vehicle_cfg,
                nmpc=_flown_nmpc(model),
            ),
            t_start,
        )
        rec.flush()  # /config is in the file before the vehicle flies its first period
        _day_sun(model[0], t_start, cfg.hours)  # computed (pandas, pvlib) before the vehicle starts, read later
        link.recorder = rec
        if live is not None:
            live.attach_link(link)
        with open(vehicle_log, "w") as vlog:
            proc = subprocess.Popen(
                cmd,
                stdout=vlog,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=functools.partial(die_with_parent, os.getpid()),
            )
            rec.write(
                EVENT_TOPIC,
                EventRecord("vehicle", f"vehicle process {proc.pid} started", data={"pid": proc.pid}).as_dict(),
                t_start,
            )
            rec.flush()
            try:
                with _sigint_sets(stop):
                    try:
                        _setup_link(link, rec)
                    except LinkTimeout as exc:
                        raise RehearsalError(f"the vehicle did not come up ({exc}); see {vehicle_log}") from None
                    if key_file is not None:  # the vehicle signed its heartbeat: it holds the key
                        key_file.unlink(missing_ok=True)
                    res = _loop(link, model, cfg, rec, t_start, stop, station, faults)
            finally:
                _stop_process(proc)
                link.close()  # before the summary: its counters are final
        wall = time.monotonic() - tic
        summary = summarise(
            res,
            params,
            cfg,
            wall,
            mcap,
            link,
            t_start=t_start,
            station=station,
            coverage_kms=rec.coverage_kms,
            solver=model[1],
        )
        if live is not None:
            summary.update(live.summary())
        _write_summary(rec, summary, res.final_state.t if res.final_state else t_start)
    if rec.failure is None:  # the recording is complete: the vehicle's onboard log adds nothing to it
        mcap.with_suffix(ONBOARD_SUFFIX).unlink(missing_ok=True)
    summary["mcap_bytes"] = mcap.stat().st_size
    return summary


@contextlib.contextmanager
def _sigint_sets(stop: StopFlag) -> Iterator[None]:
    """Ctrl-C sets ``stop`` (the loop ends at its next period and the recording is finished)
    instead of raising in the middle of a solve or a write.  The handler only assigns a bool
    (:meth:`StopFlag.handler`: no lock, so Ctrl-C pressed or sent many times within microseconds
    cannot deadlock it on itself).  Only the main thread can install a
    signal handler: run in another thread (a Dask worker's, an application's), the handler in
    place is left as it is and ``stop`` is the caller's to set (the sweep runs each rehearsal
    case in a process of its own, :mod:`gcs_planner.sweep.runner`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, stop.handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _stop_process(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=5.0)
    except (subprocess.TimeoutExpired, ProcessLookupError):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=5.0)


def fly(url: str, cfg: RehearsalConfig, signing_key: bytes | None = None, live: Any = None) -> dict[str, Any]:
    """Plan for a vehicle that is already running (``gcs-planner fly --connect URL``).  The
    vehicle's clock is the start; a date or start in ``cfg`` is recorded, not enforced.
    ``signing_key``: the vehicle's 32-byte key (``--signing-key FILE``); None: unsigned.
    ``live``: the run's live outputs (:class:`gcs_planner.live.LiveOutputs`)."""
    cfg = dataclasses.replace(cfg, signing=signing_key is not None)
    params = cfg.vehicle_params()
    station = cfg.station.resolve(params)
    if cfg.wind is not None:  # the wind the ground station knows: one line now, not after connecting
        parse_wind(cfg.wind, site=params.site)
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    mcap = (
        cfg.out_dir / cfg.mcap_name
        if cfg.mcap_name
        else reserve_name(cfg.out_dir, f"fly-{cfg.planner}-{dt.datetime.now():%Y%m%d-%H%M%S}")
    )
    stop = StopFlag()  # set by Ctrl-C (_sigint_sets), read by the loop
    tic = time.monotonic()
    # the link before the recorder: a port in use is an error that leaves no file (the recorder
    # is attached before the link is first pumped, so no frame goes unrecorded)
    with (
        _unlink_if_empty(mcap),
        _planner_model(cfg, params, station) as model,
        VehicleLink(url, signing_key=signing_key, envelope=StateEnvelope.of(params, station.radius_hard)) as link,
        Recorder(mcap, flush_period_s=FLUSH_PERIOD_S, overwrite=not cfg.mcap_name) as rec,
    ):
        link.recorder = rec
        if live is not None:
            live.attach(rec)
            live.attach_link(link)
        if _meters_coverage(cfg, params):
            rec.meter_coverage(params.sensor)
        try:
            with _sigint_sets(stop):
                try:
                    _setup_link(link, rec)
                    st = link.wait_state()
                except LinkTimeout as exc:
                    raise RehearsalError(f"no vehicle at {url}: {exc}") from None
                # a vehicle holding its clock for the first plan runs in lockstep
                cfg = dataclasses.replace(cfg, lockstep=st.holding)
                rec.write(
                    CONFIG_TOPIC,
                    config_record(
                        cfg,
                        vehicle_params=params,
                        planner_params=model[0],
                        t_start=st.t,
                        connect=url,
                        loop=_loop_config(cfg),
                        nmpc=_flown_nmpc(model),
                    ),
                    st.t,
                )
                rec.flush()  # /config is in the file before the first plan
                res = _loop(link, model, cfg, rec, st.t, stop, station)
        finally:
            link.close()
        summary = summarise(
            res,
            params,
            cfg,
            time.monotonic() - tic,
            mcap,
            link,
            t_start=st.t,
            station=station,
            coverage_kms=rec.coverage_kms,
            solver=model[1],
        )
        if live is not None:
            summary.update(live.summary())
        _write_summary(rec, summary, res.final_state.t if res.final_state else 0.0)
    return summary


def print_summary(s: dict[str, Any], stream: TextIO = sys.stdout) -> None:
    """The closing table of a rehearsal."""
    rows = [
        ("season / planner", f"{s['season'] or s['date']} / {s['planner']}"),
        (
            "start, site",
            f"{s['t_start_utc']}, {s['latitude_deg']:.4f} {s['longitude_deg']:.4f} (UTC{s['utc_offset_h']:+g} h), "
            f"station radius {s['station_radius_m']:.0f} m",
        ),
        ("vehicle time flown", f"{s['hours']:.2f} h"),
        ("battery at end", f"{s['E_end_MJ']:.2f} MJ ({s['E_end_kWh']:.2f} kWh)"),
        ("total energy at end", f"{s['TE_end_MJ']:.2f} MJ"),
        ("max distance from station", f"{s['max_radius_m']:.0f} m"),
        *(
            [
                (
                    "station held",
                    "yes"
                    if s["station_held"]
                    else f"NO, lost from {s['t_station_lost_utc']}: {s['station_lost_reason']}",
                )
            ]
            if "station_held" in s
            else []
        ),
        *(
            [("coverage (eq. 13)", f"{s['coverage_kms']:.1f} km*s ({s.get('objective')})")]
            if s.get("coverage_kms") is not None
            else []
        ),
        ("solves / failed / unrecovered", f"{s['n_solves']} / {s['n_failed']} / {s['n_unrecovered']}"),
        (
            "solve time p50 / p95 / max",
            f"{s['solve_s_p50'] * 1e3:.0f} / {s['solve_s_p95'] * 1e3:.0f} / {s['solve_s_max'] * 1e3:.0f} ms",
        ),
        ("iterations mean / max", f"{s['iterations_mean']:.1f} / {s['iterations_max']}"),
        *(
            [
                (
                    "NMPC functions",
                    (
                        "compiled (gcc -O1"
                        + (
                            f", in {s['nmpc_compile_s']:.0f} s of this run's wall time)"
                            if s.get("nmpc_compile_s")
                            else ")"
                        )
                    )
                    if s["nmpc_compiled"]
                    else "CasADi's virtual machine (not compiled: --compile)",
                )
            ]
            if s.get("nmpc_compiled") is not None
            else []
        ),
        ("frames rx / tx", f"{s['frames_rx']} / {s['frames_tx']} ({s['frames_per_s']:.0f}/s)"),
        (
            "link signed / refused",
            f"{'yes' if s.get('signing') else 'no'} / {s.get('rx_dropped_foreign', 0)} foreign, "
            f"{s.get('rx_bad_signature', 0)} bad signature, "
            f"{s.get('states_rejected', 0) + s.get('state_jumps', 0)} bad states",
        ),
        (
            "plans flown / in LOITER",
            f"{s.get('plans_flown', 0)} / {100.0 * s.get('failsafe_share', 0.0):.1f} % of vehicle time"
            + (f" (ended early: {s['aborted']})" if s.get("aborted") else ""),
        ),
        *([("live sent / dropped", f"{s['live_sent']} / {s['live_dropped']} messages")] if "live_sent" in s else []),
        *[
            ("live viewer behind", f"{c['client']}: the Foxglove server dropped its oldest messages (no count kept)")
            for c in s.get("live", {}).get("foxglove", {}).get("lagging_clients", [])
        ],
        ("wall time", f"{s['wall_s']:.1f} s"),
        ("recording", f"{s['mcap']} ({s['mcap_bytes'] / 1e6:.1f} MB)"),
    ]
    w = max(len(r[0]) for r in rows)
    for k, v in rows:
        stream.write(f"  {k:<{w}}  {v}\n")
