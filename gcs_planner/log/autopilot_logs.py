"""Autopilot logs read into one form: ArduPilot tlogs, DataFlash logs and PX4 ULogs.

:func:`read_log` reads a log an autopilot or a stock ground station wrote (not this project)
into a :class:`SourceLog`: the vehicle's states in SI units in the layout of
:class:`~gcs_planner.log.topics.VehicleState`, its battery, positions, text messages and events,
its parameters and (a tlog) the raw MAVLink frames.  :mod:`gcs_planner.log.importer` writes it as
an MCAP recording.  The readers are the well-kept ones: pymavlink's ``mavutil`` for tlogs and
DataFlash logs (``.BIN``, and the text ``.log`` through the same DataFlash reader), pyulog for
PX4 ``.ulg``.

Rules the readers keep (docs/recording.md, "Importing autopilot logs"):

* **Times.** Vehicle time is the log's UTC: a tlog's ``SYSTEM_TIME`` (the autopilot's GPS clock
  against its boot clock), a DataFlash log's GPS week and milliseconds (as pymavlink's reader sets
  its clock, 18 leap seconds), a ULog's ``time_utc_usec`` of its GPS topic; each state is
  placed at its own boot time plus that base.  Without a GPS clock the base is the ground
  station's receive clock (a tlog) or absent (``time_base = "boot"``: UNIX seconds counted
  from boot, i.e. 1970).
* **Which states.** One per position estimate (``GLOBAL_POSITION_INT``, ``POS``,
  ``vehicle_global_position``) once the GPS has a 3D fix (before it the autopilot's position
  is its home with an altitude near 0); the other fields are the newest sample of their message
  at or before it.
* **The station centre** (origin of x north, y east) is the vehicle's home
  (``HOME_POSITION``, ``ORGN`` home, ``home_position``), else its first fixed position.
* **Absent is absent.** A field the log does not carry is None: solar power, power required,
  curtailment, obliquity and thrust in every autopilot log; the flight-path angle below 1 m/s of
  ground speed (undefined at rest); the battery energy without a pack capacity parameter.
* **Battery energy** E = U (C - Q), J: the measured voltage U [V] times the charge left, the pack
  capacity parameter C (``BATT_CAPACITY``, ``BAT1_CAPACITY``, mAh; 1 mAh = 3.6 C) less the
  consumed charge Q the battery monitor counts.  It is the energy the pack would give at
  the present voltage; ``capacity`` (J) of the import is C times the highest voltage seen.

Angles are rad, heading clockwise from north in [0, 2 pi); altitude ``h`` is metres above mean
sea level (the autopilot's); speeds m/s; battery power ``p_battery`` = -U I, W (positive
charging, as the recording's convention).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import statistics
import struct
from collections.abc import Iterator
from typing import Any, Final

from gcs_planner.errors import InputError
from sitl_aircraft.geodesy import latlon_to_ne

__all__ = [
    "ABSENT_ALWAYS",
    "LOG_KINDS",
    "LogReadError",
    "SourceLog",
    "log_kind",
    "read_log",
]

#: Kind of log -> what it is.
LOG_KINDS: Final = {
    "ardupilot-tlog": "MAVLink telemetry log of a ground station (8-byte UNIX us + frame)",
    "ardupilot-dataflash": "ArduPilot DataFlash log (.BIN binary or .log text)",
    "px4-ulog": "PX4 ULog (.ulg)",
}
#: State fields no autopilot log carries.
ABSENT_ALWAYS: Final = (
    "p_solar",
    "p_required",
    "p_curtailed",
    "mu",
    "thrust",
    "plan_id",
    "holding",
    "breaches",
    "battery_empty",
)
#: Ground speed below which the flight-path angle is undefined [m/s].
GAMMA_MIN_GROUND_SPEED: Final = 1.0
_MAH: Final = 3.6  # C per mAh
_ULOG_MAGIC: Final = b"ULog\x01\x12\x35"
_DF_MAGIC: Final = b"\xa3\x95"
_MCAP_MAGIC: Final = b"\x89MCAP0\r\n"


class LogReadError(InputError):
    """A log cannot be read (not a log, truncated before any position, corrupt): one line
    naming the file and the reason."""


@dataclasses.dataclass
class SourceLog:
    """An autopilot log, read.

    Attributes:
        path: the log.  kind: a key of :data:`LOG_KINDS`.  autopilot: ``ardupilot`` or ``px4``.
        vehicle: what the log says the vehicle is (firmware string, vehicle type), or ``""``.
        home: (latitude deg, longitude deg, altitude m MSL) of the station centre; home_from:
            which message gave it.
        time_base: ``gps`` (the autopilot's GPS clock), ``ground-station`` (a tlog's receive
            clock), or ``boot`` (no UTC: seconds since boot).
        utc_at_boot: UNIX time of the autopilot's boot [s], None for ``boot``.
        states: VehicleState payloads (dicts, SI, None where absent), vehicle-time order.
        locations: (t [s], latitude deg, longitude deg, altitude m MSL) of every state.
        battery: battery payloads (t, voltage V, current A, consumed C, remaining -, E J, power W).
        events: (t [s], kind, text, severity, data) in time order.
        params: parameter name -> value (the last value the log holds).
        frames: (t vehicle [s], t receive wall [ns], frame bytes, direction) of a tlog.
        capacity_mAh: the pack capacity parameter [mAh], None if absent or 0.
        capacity_param: its name.  truncated: the log ends inside a record.
        absent: state fields the log does not give at all.  notes: what the reader noticed.
    """

    path: pathlib.Path
    kind: str
    autopilot: str
    vehicle: str = ""
    home: tuple[float, float, float] | None = None
    home_from: str = ""
    time_base: str = "boot"
    utc_at_boot: float | None = None
    states: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    locations: list[tuple[float, float, float, float]] = dataclasses.field(default_factory=list)
    battery: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    events: list[tuple[float, str, str, str, dict[str, Any]]] = dataclasses.field(default_factory=list)
    params: dict[str, float] = dataclasses.field(default_factory=dict)
    frames: list[tuple[float, int, bytes, str]] = dataclasses.field(default_factory=list)
    capacity_mAh: float | None = None
    capacity_param: str = ""
    truncated: bool = False
    absent: list[str] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)

    @property
    def capacity_J(self) -> float | None:
        """Pack capacity [J]: the capacity parameter times the highest voltage of the log."""
        volts = [b["voltage"] for b in self.battery if _num(b.get("voltage"))]
        if self.capacity_mAh is None or not volts:
            return None
        return self.capacity_mAh * _MAH * max(volts)


# ---------------------------------------------------------------------------------------- sniffing
def log_kind(path: pathlib.Path | str) -> str | None:
    """The kind of autopilot log ``path`` is (a key of :data:`LOG_KINDS`), from its first bytes
    (and for a text DataFlash log its first line); None for MCAP or anything else."""
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError:
        return None
    if head.startswith(_MCAP_MAGIC):
        return None
    if head.startswith(_ULOG_MAGIC):
        return "px4-ulog"
    if head.startswith(_DF_MAGIC):
        return "ardupilot-dataflash"
    if head.lstrip().startswith(b"FMT,"):
        return "ardupilot-dataflash"
    if len(head) > 9 and head[8] in (0xFD, 0xFE):
        stamp = struct.unpack(">Q", head[:8])[0]
        if 1e14 < stamp < 1e17:  # UNIX microseconds (1973-5138)
            return "ardupilot-tlog"
    return None


def read_log(path: pathlib.Path | str) -> SourceLog:
    """Read an autopilot log (kind from its content, :func:`log_kind`).

    Raises:
        LogReadError: not an autopilot log, unreadable, or no fixed position in it.
    """
    p = pathlib.Path(path)
    if not p.is_file():
        raise LogReadError(f"{p} {'is not a file' if p.exists() else 'does not exist'}")
    kind = log_kind(p)
    if kind is None:
        raise LogReadError(f"{p} is not an ArduPilot tlog, DataFlash log or PX4 ULog (nor MCAP)")
    reader = {"ardupilot-tlog": _read_tlog, "ardupilot-dataflash": _read_dataflash, "px4-ulog": _read_ulog}[kind]
    try:
        log = reader(p)
    except LogReadError:
        raise
    except Exception as exc:  # the libraries raise anything on a corrupt file: say so in one line
        raise LogReadError(
            f"{p}: cannot read it as {LOG_KINDS[kind]}: {type(exc).__name__}: {exc}".splitlines()[0]
        ) from None
    if not log.states:
        raise LogReadError(
            f"{p}: no position with a 3D GPS fix in the log ({LOG_KINDS[kind]}"
            f"{', truncated' if log.truncated else ''}): nothing to import"
        )
    log.absent = [k for k in log.states[0] if all(s.get(k) is None for s in log.states)]
    log.events.sort(key=lambda e: e[0])
    return log


# ---------------------------------------------------------------------------------------- helpers
def _close(conn: Any) -> None:
    """Close a pymavlink log reader (its file and, for DataFlash, its memory map)."""
    close = getattr(conn, "close", None)
    if close is not None:
        try:
            close()
        except (OSError, ValueError, AttributeError):  # already closed, or a reader without the handle
            pass


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _wrap(angle: float) -> float:
    """An angle [rad] in [0, 2 pi)."""
    return angle % (2.0 * math.pi)


class _Latest:
    """Newest values of the fields that a state samples (SI), and the state builder."""

    def __init__(self, log: SourceLog) -> None:
        self.log = log
        self.v: dict[str, Any] = {}
        self.fix = False
        self.first_fix: tuple[float, float, float] | None = None

    def battery(
        self,
        t: float,
        voltage: float | None,
        current: float | None,
        consumed_mAh: float | None,
        remaining: float | None,
    ) -> None:
        """A battery sample: voltage [V], current [A, discharging positive], consumed [mAh],
        remaining [-] (the autopilot's own fraction); None where unknown."""
        power = -float(voltage) * float(current) if _num(voltage) and _num(current) else None
        self.v.update(_bat=len(self.log.battery), p_battery=power)
        self.log.battery.append(
            {
                "t": t,
                "voltage": voltage if _num(voltage) else None,
                "current": current if _num(current) else None,
                "consumed": float(consumed_mAh) * _MAH if _num(consumed_mAh) else None,
                "remaining": remaining if _num(remaining) else None,
                "capacity": None,
                "E": None,
                "power": power,
            }
        )

    def velocity(self, vn: float, ve: float, vd: float) -> None:
        """Ground velocity north, east, down [m/s]: the flight-path angle."""
        vh = math.hypot(vn, ve)
        self.v["gamma"] = math.atan2(-vd, vh) if vh >= GAMMA_MIN_GROUND_SPEED else None

    def state(self, t: float, lat: float, lon: float, alt: float, time_boot: float | None) -> None:
        """A state at vehicle time ``t`` [s] at latitude, longitude [deg], altitude [m MSL]."""
        if not self.fix or not (_num(lat) and _num(lon) and _num(alt)):
            return
        if self.first_fix is None:
            self.first_fix = (lat, lon, alt)
        self.log.states.append({"t": t, "lat": lat, "lon": lon, "h": alt, "time_boot": time_boot, **self.v})
        self.log.locations.append((t, lat, lon, alt))


def _finish_states(log: SourceLog, latest: _Latest) -> None:
    """x, y about the home (else the first fix) and the VehicleState layout of every state."""
    if log.home is None and latest.first_fix is not None:
        log.home, log.home_from = latest.first_fix, "the first position with a 3D fix"
    if log.home is None:
        return
    cap = log.capacity_mAh
    for b in log.battery:  # the capacity parameter may come after the first samples (a tlog)
        if cap is not None and _num(b["voltage"]) and _num(b["consumed"]):
            b["capacity"] = cap * _MAH
            b["E"] = b["voltage"] * (b["capacity"] - b["consumed"])
    lat0, lon0 = log.home[0], log.home[1]
    out = []
    for s in log.states:
        x, y = latlon_to_ne(lat0, lon0, s.pop("lat"), s.pop("lon"))
        st = {
            "t": s["t"],
            "x": float(x),
            "y": float(y),
            "h": s["h"],
            "V": s.get("V"),
            "gamma": s.get("gamma"),
            "psi": s.get("psi"),
            "E": log.battery[s["_bat"]]["E"] if s.get("_bat") is not None else None,
            "p_solar": None,
            "p_required": None,
            "p_battery": s.get("p_battery"),
            "p_curtailed": None,
            "mu": None,
            "thrust": None,
            "alpha": s.get("alpha"),
            "bank": s.get("bank"),
            "mode": s.get("mode") or "",
            "plan_id": None,
            "battery_empty": None,
            "holding": None,
            "breaches": None,
            "time_boot": s.get("time_boot"),
        }
        out.append(st)
    log.states = out


def _severity(mav_severity: int) -> str:
    """MAV_SEVERITY (0 emergency .. 7 debug) -> the event severity."""
    return "error" if mav_severity <= 3 else "warning" if mav_severity == 4 else "info"


# ---------------------------------------------------------------------------------------- tlog
def _tlog_truncated(path: pathlib.Path) -> bool:
    """The tlog's last record ends past the end of the file (walked by the frames' lengths)."""
    data = path.read_bytes()
    pos, n = 0, len(data)
    while pos + 10 <= n:
        magic = data[pos + 8]
        if magic == 0xFD:
            length = 12 + data[pos + 9] + (13 if data[pos + 10] & 1 else 0)
        elif magic == 0xFE:
            length = 8 + data[pos + 9]
        else:
            return False  # not a clean tlog from here: pymavlink resynchronises, no verdict
        pos += 8 + length
    return pos != n


def _read_tlog(path: pathlib.Path) -> SourceLog:
    from pymavlink import mavutil

    log = SourceLog(path=path, kind="ardupilot-tlog", autopilot="ardupilot")
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
    try:
        msgs: list[Any] = []
        vehicle_sys: int | None = None
        gps_bases: list[float] = []
        rx_bases: list[float] = []
        while True:
            m = conn.recv_msg()
            if m is None:
                break
            if m.get_type() == "BAD_DATA":
                continue
            msgs.append(m)
            typ = m.get_type()
            if typ == "HEARTBEAT" and vehicle_sys is None and m.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID:
                vehicle_sys = m.get_srcSystem()
                log.autopilot = "px4" if m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4 else "ardupilot"
                log.vehicle = (
                    mavutil.mavlink.enums["MAV_TYPE"][m.type].name
                    if m.type in mavutil.mavlink.enums["MAV_TYPE"]
                    else ""
                )
            if typ == "SYSTEM_TIME" and m.time_unix_usec > 0:
                gps_bases.append(m.time_unix_usec * 1e-6 - m.time_boot_ms * 1e-3)
            if hasattr(m, "time_boot_ms") and m.time_boot_ms > 0:
                rx_bases.append(m._timestamp - m.time_boot_ms * 1e-3)
        log.truncated = _tlog_truncated(path)
        if vehicle_sys is None:
            raise LogReadError(f"{path}: no autopilot HEARTBEAT in the tlog")
        if gps_bases:
            log.time_base, log.utc_at_boot = "gps", statistics.median(gps_bases)
        elif rx_bases:
            log.time_base, log.utc_at_boot = "ground-station", statistics.median(rx_bases)
            log.notes.append("no SYSTEM_TIME with a GPS clock: vehicle time from the ground station's receive clock")
        rx_offset = (
            (log.utc_at_boot - statistics.median(rx_bases)) if (rx_bases and log.utc_at_boot is not None) else 0.0
        )
        base = log.utc_at_boot or 0.0

        def boot_t(m: Any) -> float:
            """Vehicle time of a message: its boot time plus the base, else its receive time on the vehicle clock."""
            tb = getattr(m, "time_boot_ms", None)
            if isinstance(tb, int) and tb > 0:
                return base + tb * 1e-3
            return m._timestamp + rx_offset

        latest = _Latest(log)
        mode = None
        for m in msgs:
            typ = m.get_type()
            src = m.get_srcSystem()
            t = boot_t(m)
            direction = "downlink" if src == vehicle_sys else "uplink"
            log.frames.append(
                (m._timestamp + rx_offset, int(round(m._timestamp * 1e9)), bytes(m.get_msgbuf()), direction)
            )
            if src != vehicle_sys:
                continue
            if typ == "PARAM_VALUE":
                log.params[m.param_id] = float(m.param_value)
                if m.param_id == "BATT_CAPACITY" and m.param_value > 0:
                    log.capacity_mAh, log.capacity_param = float(m.param_value), "BATT_CAPACITY"
            elif typ == "HEARTBEAT" and m.get_srcComponent() == 1:
                name = mavutil.mode_string_v10(m)
                latest.v["mode"] = name
                if name != mode:
                    log.events.append((t, "mode", f"mode {name}", "info", {}))
                    mode = name
            elif typ == "GPS_RAW_INT":  # a 3D fix, and the home set: the EKF's altitude is the GPS's from then on
                latest.fix = m.fix_type >= 3 and log.home is not None
            elif typ == "HOME_POSITION":
                log.home, log.home_from = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3), "HOME_POSITION"
            elif typ == "VFR_HUD":
                latest.v["V"] = float(m.airspeed)
            elif typ == "ATTITUDE":
                latest.v["bank"], latest.v["psi"] = float(m.roll), _wrap(float(m.yaw))
            elif typ == "AOA_SSA":
                latest.v["alpha"] = math.radians(m.AOA)
            elif typ == "BATTERY_STATUS" and m.id == 0:
                cells = [v for v in m.voltages if v != 65535] + [
                    v for v in getattr(m, "voltages_ext", []) if v not in (0, 65535)
                ]
                volt = sum(cells) * 1e-3 if cells else None
                cur = m.current_battery * 1e-2 if m.current_battery != -1 else None
                used = float(m.current_consumed) if m.current_consumed != -1 else None
                rem = m.battery_remaining / 100.0 if m.battery_remaining != -1 else None
                latest.battery(t, volt, cur, used, rem)
            elif typ == "GLOBAL_POSITION_INT":
                latest.velocity(m.vx * 1e-2, m.vy * 1e-2, m.vz * 1e-2)
                latest.state(t, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, m.time_boot_ms * 1e-3)
            elif typ == "STATUSTEXT":
                log.events.append((t, "statustext", m.text, _severity(m.severity), {"mav_severity": int(m.severity)}))
            elif typ == "COMMAND_ACK":
                cmd = mavutil.mavlink.enums["MAV_CMD"].get(m.command)
                res = mavutil.mavlink.enums["MAV_RESULT"].get(m.result)
                text = f"{cmd.name if cmd else m.command} {res.name if res else m.result}"
                log.events.append(
                    (
                        t,
                        "command-ack",
                        text,
                        "info" if m.result == 0 else "warning",
                        {"command": int(m.command), "result": int(m.result)},
                    )
                )
        if log.capacity_mAh is None:
            log.notes.append("no BATT_CAPACITY parameter in the tlog: battery energy absent")
        _finish_states(log, latest)
        return log
    finally:
        _close(conn)


# ---------------------------------------------------------------------------------------- DataFlash
_DF_TYPES: Final = [
    "GPS",
    "POS",
    "CTUN",
    "ATT",
    "XKF1",
    "NKF1",
    "BAT",
    "MODE",
    "MSG",
    "PARM",
    "ORGN",
    "AOA",
    "EV",
    "ERR",
    "VER",
]


def _read_dataflash(path: pathlib.Path) -> SourceLog:
    from pymavlink import DFReader, mavutil

    log = SourceLog(path=path, kind="ardupilot-dataflash", autopilot="ardupilot")
    size = path.stat().st_size
    conn = mavutil.mavlink_connection(str(path))
    try:
        if not isinstance(conn, (DFReader.DFReader_binary, DFReader.DFReader_text)):
            raise LogReadError(f"{path}: pymavlink does not read it as a DataFlash log")
        # the reader's clock: GPS week and ms when the log has them (pymavlink's DFReaderClock_gps_interpolated / usec)
        gps_clock = getattr(conn.clock, "timebase", 0) > 1e8
        log.time_base = "gps" if gps_clock else "boot"
        if not gps_clock:
            log.notes.append("no GPS time in the log: vehicle time is seconds since boot (no UTC)")
        latest = _Latest(log)
        ekf = None
        bases: list[float] = []
        msgs = list(_df_messages(conn, log, size))
        if any(m.get_type() == "XKF1" for m in msgs):
            ekf = "XKF1"
        elif any(m.get_type() == "NKF1" for m in msgs):
            ekf = "NKF1"
        mode = None
        for m in msgs:
            typ = m.get_type()
            t = float(m._timestamp)
            tb = getattr(m, "TimeUS", None)
            time_boot = tb * 1e-6 if isinstance(tb, (int, float)) else None
            if time_boot is not None and gps_clock:
                bases.append(t - time_boot)
            if typ == "PARM":
                log.params[m.Name] = float(m.Value)
                if m.Name == "BATT_CAPACITY":
                    cap = float(m.Value)
                    log.capacity_mAh, log.capacity_param = (cap if cap > 0 else None), "BATT_CAPACITY"
            elif typ == "VER" or (
                typ == "MSG"
                and m.Message.startswith(("ArduPlane", "ArduCopter", "ArduRover", "ArduSub", "Blimp", "AntennaTracker"))
            ):
                if typ == "MSG" and not log.vehicle:
                    log.vehicle = m.Message
                if typ == "MSG":
                    log.events.append((t, "statustext", m.Message, "info", {}))
            elif typ == "MSG":
                log.events.append((t, "statustext", m.Message, "info", {}))
            elif typ == "MODE":
                mapping = mavutil.mode_mapping_bynumber(conn.mav_type) or {}
                name = mapping.get(m.ModeNum, f"mode {m.ModeNum}")
                latest.v["mode"] = name
                if name != mode:
                    log.events.append((t, "mode", f"mode {name}", "info", {"reason": int(getattr(m, "Rsn", -1))}))
                    mode = name
            elif typ == "EV":
                log.events.append((t, "event", f"event {m.Id}", "info", {"id": int(m.Id)}))
            elif typ == "ERR":
                log.events.append(
                    (
                        t,
                        "error",
                        f"error subsystem {m.Subsys} code {m.ECode}",
                        "warning",
                        {"subsystem": int(m.Subsys), "code": int(m.ECode)},
                    )
                )
            elif typ == "GPS" and getattr(m, "I", 0) == 0:
                latest.fix = m.Status >= 3
            elif typ == "ORGN" and m.Type == 1:  # 0 the EKF origin, 1 the home
                log.home, log.home_from = (float(m.Lat), float(m.Lng), float(m.Alt)), "ORGN (home)"
            elif typ == "ORGN" and log.home is None:
                log.home, log.home_from = (float(m.Lat), float(m.Lng), float(m.Alt)), "ORGN (EKF origin)"
            elif typ == "CTUN":
                latest.v["V"] = float(m.As)
            elif typ == "ATT":
                latest.v["bank"], latest.v["psi"] = math.radians(m.Roll), _wrap(math.radians(m.Yaw))
            elif typ == "AOA":
                latest.v["alpha"] = math.radians(m.AOA)
            elif typ == ekf and getattr(m, "C", 0) == 0:
                latest.velocity(float(m.VN), float(m.VE), float(m.VD))
            elif typ == "BAT" and getattr(m, "Inst", 0) == 0:
                rem = getattr(m, "RemPct", None)
                latest.battery(
                    t, float(m.Volt), float(m.Curr), float(m.CurrTot), rem / 100.0 if rem is not None else None
                )
            elif typ == "POS":
                latest.state(t, float(m.Lat), float(m.Lng), float(m.Alt), time_boot)
        if bases:
            log.utc_at_boot = statistics.median(bases)
        if log.capacity_mAh is None:
            log.notes.append("no BATT_CAPACITY parameter (or 0) in the log: battery energy absent")
        if ekf is None:
            log.notes.append("no EKF velocity (XKF1, NKF1): flight-path angle absent")
        _finish_states(log, latest)
        return log
    finally:
        _close(conn)


def _df_messages(conn: Any, log: SourceLog, size: int) -> Iterator[Any]:
    """The DataFlash messages of :data:`_DF_TYPES`, file order; a log that ends inside a
    message is marked truncated (pymavlink stops there)."""
    while True:
        try:
            m = conn.recv_match(type=_DF_TYPES)
        except (struct.error, IndexError, ValueError) as exc:  # a cut last record
            log.truncated = True
            log.notes.append(f"the log ends inside a record ({type(exc).__name__}): read up to there")
            return
        if m is None:
            break
        yield m


# ---------------------------------------------------------------------------------------- ULog
#: PX4 nav_state -> name (vehicle_status.nav_state).
PX4_NAV_STATES: Final = {
    0: "MANUAL",
    1: "ALTCTL",
    2: "POSCTL",
    3: "AUTO_MISSION",
    4: "AUTO_LOITER",
    5: "AUTO_RTL",
    10: "ACRO",
    12: "DESCEND",
    13: "TERMINATION",
    14: "OFFBOARD",
    15: "STAB",
    17: "AUTO_TAKEOFF",
    18: "AUTO_LAND",
    19: "AUTO_FOLLOW_TARGET",
    20: "AUTO_PRECLAND",
    21: "ORBIT",
    22: "AUTO_VTOL_TAKEOFF",
}


def _read_ulog(path: pathlib.Path) -> SourceLog:
    from pyulog import ULog

    log = SourceLog(path=path, kind="px4-ulog", autopilot="px4")
    u = ULog(str(path))
    if u.file_corruption:
        log.truncated = True
        log.notes.append("pyulog reports the file as corrupt or cut: read up to there")
    log.params = {k: float(v) for k, v in u.initial_parameters.items()}
    for _, name, value in u.changed_parameters:
        log.params[name] = float(value)
    for key in ("BAT1_CAPACITY", "BAT_CAPACITY"):
        if key in log.params:
            cap = log.params[key]
            log.capacity_mAh, log.capacity_param = (cap if cap > 0 else None), key
            break
    ver = u.msg_info_dict.get("ver_sw_release")
    log.vehicle = " ".join(
        str(x)
        for x in (
            u.msg_info_dict.get("sys_name", "PX4"),
            u.msg_info_dict.get("ver_hw", ""),
            f"release {ver:#x}" if isinstance(ver, int) else "",
        )
        if x
    )

    def topic(*names: str) -> dict[str, Any] | None:
        for n in names:
            for d in u.data_list:
                if d.name == n and d.multi_id == 0:
                    return d.data
        return None

    gps = topic("vehicle_gps_position", "sensor_gps")
    bases = []
    if gps is not None and "time_utc_usec" in gps:
        bases = [
            float(tu) * 1e-6 - float(ts) * 1e-6 for tu, ts in zip(gps["time_utc_usec"], gps["timestamp"]) if tu > 0
        ]
    if bases:
        log.time_base, log.utc_at_boot = "gps", statistics.median(bases)
    else:
        log.notes.append("no GPS UTC time in the ULog: vehicle time is seconds since boot (no UTC)")
    base = log.utc_at_boot or 0.0
    home = topic("home_position")
    if home is not None and len(home["timestamp"]):
        log.home, log.home_from = (float(home["lat"][0]), float(home["lon"][0]), float(home["alt"][0])), "home_position"
    # every sample of every topic the states need, merged in time order
    samples: list[tuple[int, int, str, int]] = []
    sources = {
        "gps": gps,
        "pos": topic("vehicle_global_position"),
        "att": topic("vehicle_attitude"),
        "air": topic("airspeed_validated"),
        "lpos": topic("vehicle_local_position"),
        "bat": topic("battery_status"),
        "status": topic("vehicle_status"),
    }
    order = {"gps": 0, "status": 1, "bat": 2, "air": 3, "att": 4, "lpos": 5, "pos": 6}
    for name, d in sources.items():
        if d is not None:
            samples.extend((int(ts), order[name], name, i) for i, ts in enumerate(d["timestamp"]))
    samples.sort()
    latest = _Latest(log)
    mode = None
    for ts, _, name, i in samples:
        d = sources[name]
        assert d is not None
        t = base + ts * 1e-6
        if name == "gps":
            latest.fix = int(d["fix_type"][i]) >= 3
        elif name == "status":
            nav = int(d["nav_state"][i])
            label = PX4_NAV_STATES.get(nav, f"nav_state {nav}")
            latest.v["mode"] = label
            if label != mode:
                log.events.append((t, "mode", f"mode {label}", "info", {}))
                mode = label
        elif name == "bat":
            rem = float(d["remaining"][i]) if "remaining" in d else None
            latest.battery(
                t,
                float(d["voltage_v"][i]),
                float(d["current_a"][i]) if "current_a" in d else None,
                float(d["discharged_mah"][i]) if "discharged_mah" in d else None,
                rem if rem is not None and rem >= 0 else None,
            )
        elif name == "air":
            key = "true_airspeed_m_s" if "true_airspeed_m_s" in d else "calibrated_airspeed_m_s"
            latest.v["V"] = float(d[key][i])
        elif name == "att":
            q0, q1, q2, q3 = (float(d[f"q[{k}]"][i]) for k in range(4))
            latest.v["bank"] = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
            latest.v["psi"] = _wrap(math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3)))
        elif name == "lpos":
            latest.velocity(float(d["vx"][i]), float(d["vy"][i]), float(d["vz"][i]))
        elif name == "pos":
            latest.state(t, float(d["lat"][i]), float(d["lon"][i]), float(d["alt"][i]), ts * 1e-6)
    for m in u.logged_messages:
        level = int(m.log_level)
        level = level - ord("0") if level >= ord("0") else level  # written as the ASCII digit '0'..'7'
        log.events.append(
            (base + m.timestamp * 1e-6, "statustext", m.message, _severity(level), {"mav_severity": level})
        )
    if log.capacity_mAh is None:
        log.notes.append("no BAT1_CAPACITY parameter (or not positive) in the ULog: battery energy absent")
    _finish_states(log, latest)
    return log
