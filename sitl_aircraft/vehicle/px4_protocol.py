"""``sitl-aircraft --protocol px4``: the HALE physics answering standard MAVLink as a PX4 fixed
wing does (docs/gcs_compat.md, "The standard protocol", PX4 column).  Everything is the
``--protocol ardupilot`` machinery (:mod:`.ardupilot_protocol`: no hale dialect, no lockstep, the
loiter target flown with the vehicle's orbit law, BATTERY_STATUS as a monitor counting from a
full pack); what differs:

* HEARTBEAT: autopilot MAV_AUTOPILOT_PX4, custom_mode PX4's ``main << 16 | sub << 24``.  The
  modes flown: Hold (AUTO.LOITER, main 4 sub 3) flies the reposition target (ArduPlane's GUIDED
  here), AUTO.RTL (4, 5) and AUTO.MISSION (4, 4) the minimum-power orbit about home (this SITL
  has no missions: its "mission" is that orbit).  The vehicle starts in Hold on that orbit; a
  GCS-loss failsafe flies the orbit and is reported as AUTO.RTL (PX4's NAV_DLL_ACT RTL).
* MAV_CMD_DO_SET_MODE (param1 base mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the main
  mode, param3 the sub mode) and SET_MODE (custom_mode as in the HEARTBEAT): those three modes
  ACCEPTED; other modes TEMPORARILY_REJECTED with a STATUSTEXT (as PX4's commander answers a
  transition it denies); no custom-mode flag: DENIED.
* COMMAND_INT MAV_CMD_DO_REPOSITION (192), as PX4's commander and navigator answer and fly it:
  the COMMAND_ACK is the commander's: param2 with only the CHANGE_MODE flag (1): Hold entered,
  ACCEPTED; param2 0 (or other bits): UNSUPPORTED.  The navigator applies the target only in Hold
  (after that mode change): x/y lat/lon degE7 the loiter centre, z the altitude m (frame GLOBAL /
  GLOBAL_INT MSL, the relative frames above home at 0 m MSL; NaN: the current altitude), param1 >
  0 the speed (m/s; PX4 does not tell ground from airspeed), param3 and param4 ignored (PX4's
  navigator reads no radius and takes param4 as a yaw): the circle is NAV_LOITER_RAD (m; < 0
  counter-clockwise).  A target farther from home than GF_MAX_HOR_DIST, or above
  GF_MAX_VER_DIST, is dropped with the STATUSTEXT "Reposition is outside geofence" (the ack
  already went out).
* MAV_CMD_DO_CHANGE_SPEED (178, COMMAND_INT or COMMAND_LONG): always ACCEPTED (PX4's navigator);
  param2 > 0 the airspeed of the loiter target (m/s, kept within the trim solver's speed range
  and FW_AIRSPD_MIN .. FW_AIRSPD_MAX), else (0, NaN) back to the default cruise speed.  The
  ArduPlane-only GUIDED_CHANGE_SPEED / GUIDED_CHANGE_ALTITUDE are UNSUPPORTED.
* Parameters read by PX4 name (PARAM_REQUEST_READ by id, REAL32, read-only): BAT1_CAPACITY
  (mAh, = BATT_CAPACITY), GF_MAX_HOR_DIST (m, = STN_RADIUS), GF_MAX_VER_DIST (m above home, =
  STN_ALT_MAX), FW_AIRSPD_MIN / FW_AIRSPD_MAX (m/s, the trim solver's speed range), NAV_LOITER_RAD
  (m, the orbit radius).
* WIND_COV (PX4's wind estimate: north, east m/s) instead of ArduPilot's WIND.
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Any, Mapping

from ..autopilot import MODE_GUIDED, MODE_INITIALISING, MODE_LOITER, ModeError
from ..dialect import hale
from ..geodesy import latlon_to_ne
from .ardupilot_protocol import (
    _MSL_FRAMES,
    _REL_FRAMES,
    MAV_CMD_GUIDED_CHANGE_ALTITUDE,
    MAV_CMD_GUIDED_CHANGE_SPEED,
    MODE_RTL,
    ArduPlaneAutopilot,
    ArduPlaneService,
    ArduPlaneTelemetry,
    ArduPlaneVehicle,
    _finite,
)
from .service import PARAM_SPECS
from .telemetry import Telemetry

__all__ = ["PX4_MODES", "px4_custom_mode", "PX4Autopilot", "PX4Telemetry", "PX4Service", "PX4Vehicle"]

MAV_AUTOPILOT_PX4 = 12
PX4_MAIN_AUTO = 4
PX4_SUB_READY, PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_RTL = 1, 3, 4, 5


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT.custom_mode of main mode ``main`` and sub mode ``sub``."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


#: The autopilot's modes (ArduPlane's numbers inside) as PX4's (main, sub) and the names said.
PX4_MODES: Mapping[int, tuple[int, int, str]] = MappingProxyType(
    {
        MODE_GUIDED: (PX4_MAIN_AUTO, PX4_SUB_LOITER, "Hold"),
        MODE_RTL: (PX4_MAIN_AUTO, PX4_SUB_RTL, "Return"),
        MODE_LOITER: (PX4_MAIN_AUTO, PX4_SUB_MISSION, "Mission"),
        MODE_INITIALISING: (PX4_MAIN_AUTO, PX4_SUB_READY, "Ready"),
    }
)
_FROM_PX4 = {(main, sub): mode for mode, (main, sub, _) in PX4_MODES.items() if mode != MODE_INITIALISING}


class PX4Autopilot(ArduPlaneAutopilot):
    """:class:`ArduPlaneAutopilot` whose mode texts name PX4's modes; ``default_V`` the cruise
    speed a DO_CHANGE_SPEED without one returns to, m/s."""

    def __init__(self, params: Any, trim_solver: Any, orbit_radius: float) -> None:
        super().__init__(params, trim_solver, orbit_radius)
        self.default_V = float(self.target.V)

    def set_mode(self, mode: int, h: float) -> list[tuple[int, str]]:
        events = super().set_mode(mode, h)
        name = PX4_MODES.get(mode, (0, 0, str(mode)))[2]
        return [(sev, f"Mode {name}" if text.startswith("Mode ") else text) for sev, text in events]


class PX4Telemetry(ArduPlaneTelemetry):
    """The standard streams with WIND_COV (not WIND), HEARTBEAT as PX4's (module docstring)."""

    def set_rates(self, rates: Mapping[str, float]) -> None:
        Telemetry.set_rates(self, rates)
        self._streams = [s for s in self._streams if s[1] != hale.MAVLINK_MSG_ID_HALE_STATE]

    def heartbeat(self, mode: int | None = None) -> None:
        """HEARTBEAT with PX4's custom mode of the autopilot's mode (or ``mode``); a failsafe is
        reported as AUTO.RTL."""
        ap = self.ap
        mode = ap.mode if mode is None else mode
        if getattr(ap, "failsafe", None) is not None and mode != MODE_INITIALISING:
            mode = MODE_RTL
        main, sub, _ = PX4_MODES.get(mode, (PX4_MAIN_AUTO, PX4_SUB_LOITER, ""))
        base = (
            hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | hale.MAV_MODE_FLAG_SAFETY_ARMED
            | hale.MAV_MODE_FLAG_STABILIZE_ENABLED
            | hale.MAV_MODE_FLAG_GUIDED_ENABLED
            | hale.MAV_MODE_FLAG_AUTO_ENABLED
        )
        status = hale.MAV_STATE_BOOT if mode == MODE_INITIALISING else self._system_status()
        self.send(
            hale.MAVLink_heartbeat_message(
                hale.MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_PX4, base, px4_custom_mode(main, sub), status, 3
            )
        )


class PX4Service(ArduPlaneService):
    """The ArduPlane service answering as PX4 (module docstring)."""

    ap: PX4Autopilot

    # -- modes ------------------------------------------------------------------------------
    def _px4_set_mode(self, base_mode: float, main: float, sub: float) -> int:
        if not _finite(base_mode, main, sub) or not (int(base_mode) & hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return hale.MAV_RESULT_DENIED
        mode = _FROM_PX4.get((int(main), int(sub)))
        if mode is None:
            self.tm.text(2, f"Switching to mode {int(main)}.{int(sub)} is currently not possible")
            return hale.MAV_RESULT_TEMPORARILY_REJECTED
        try:
            ev = self.ap.set_mode(mode, self._h())
        except ModeError as exc:  # not expected: every mode of _FROM_PX4 is flown
            self.tm.text(4, str(exc))
            return hale.MAV_RESULT_TEMPORARILY_REJECTED
        self.tm.events(ev)
        self.tm.heartbeat()
        return hale.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, m: Any, src: tuple[int, int]) -> None:
        if m.target_system not in (0, self.sysid):
            self.stats.rx_ignored += 1
            return
        cm = int(m.custom_mode) & 0xFFFFFFFF
        result = self._px4_set_mode(float(m.base_mode), float((cm >> 16) & 0xFF), float((cm >> 24) & 0xFF))
        self._ack(hale.MAV_CMD_DO_SET_MODE, result, src)

    # -- commands ---------------------------------------------------------------------------
    def _on_command_int(self, m: Any, src: tuple[int, int]) -> None:
        cmd = int(m.command)
        if cmd in (MAV_CMD_GUIDED_CHANGE_SPEED, MAV_CMD_GUIDED_CHANGE_ALTITUDE):  # ArduPilot's own: not PX4's
            return self._command(cmd, (), src)
        if cmd not in (hale.MAV_CMD_DO_REPOSITION, hale.MAV_CMD_DO_CHANGE_SPEED):
            return super()._on_command_int(m, src)
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        if cmd == hale.MAV_CMD_DO_REPOSITION:
            result = self._px4_reposition(m)
        else:
            result = self._px4_change_speed(m.param2)
        self._count_and_ack(cmd, result, src)

    def _command(self, cmd: int, p: tuple, src: tuple[int, int]) -> None:
        if cmd == hale.MAV_CMD_DO_SET_MODE:
            return self._count_and_ack(cmd, self._px4_set_mode(p[0], p[1], p[2]), src)
        if cmd == hale.MAV_CMD_DO_CHANGE_SPEED:
            return self._count_and_ack(cmd, self._px4_change_speed(p[1]), src)
        if cmd in (MAV_CMD_GUIDED_CHANGE_SPEED, MAV_CMD_GUIDED_CHANGE_ALTITUDE):  # ArduPilot's own
            return self._count_and_ack(cmd, hale.MAV_RESULT_UNSUPPORTED, src)
        return super()._command(cmd, p, src)

    def _px4_reposition(self, m: Any) -> int:
        """The commander's answer (the mode-change flag), then the navigator's target (in Hold)."""
        flags = int(m.param2) if _finite(m.param2) and m.param2 >= 0 else 0
        if not flags & 1 or flags & ~1:
            result = hale.MAV_RESULT_UNSUPPORTED
        else:
            if not self._guided():
                self.tm.events(self.ap.set_mode(MODE_GUIDED, self._h()))
                self.tm.heartbeat()
            result = hale.MAV_RESULT_ACCEPTED
        if self._guided():
            self._px4_target(m)
        return result

    def _px4_target(self, m: Any) -> None:
        frame = int(m.frame)
        lat, lon = m.x * 1e-7, m.y * 1e-7
        if frame not in _MSL_FRAMES + _REL_FRAMES or not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            self.tm.text(3, "Reposition: unsupported frame or position")
            return
        z = float(m.z) if _finite(m.z) else self._h()  # home is at 0 m MSL: relative = MSL
        site = self.p.site
        x, y = (float(v) for v in latlon_to_ne(site.latitude_deg, site.longitude_deg, lat, lon))
        pv = self.params
        if math.hypot(x, y) > pv["STN_RADIUS"] or z > pv["STN_ALT_MAX"]:
            self.tm.text(2, "Reposition is outside geofence")
            return
        r = self._loiter_rad()
        changes: dict[str, Any] = {"x": x, "y": y, "h": z, "radius": abs(r), "ccw": r < 0.0}
        if _finite(m.param1) and m.param1 > 0.0:
            changes["V"] = self._speed(float(m.param1))
        self.ap.set_target(**changes)

    def _px4_change_speed(self, speed: float) -> int:
        v = self._speed(float(speed)) if _finite(speed) and speed > 0.0 else self.ap.default_V
        self.ap.set_target(V=v)
        return hale.MAV_RESULT_ACCEPTED

    def _speed(self, v: float) -> float:
        lo, hi = self.ap.solver.speed_range()
        return min(max(v, lo), hi)

    def _loiter_rad(self) -> float:
        return float(self.ap.orbit_radius)

    # -- parameters by PX4 name -------------------------------------------------------------
    def _px4_params(self) -> dict[str, float]:
        pv = self.params
        lo, hi = self.ap.solver.speed_range()
        return {
            "BAT1_CAPACITY": pv["BATT_CAPACITY"],
            "GF_MAX_HOR_DIST": pv["STN_RADIUS"],
            "GF_MAX_VER_DIST": pv["STN_ALT_MAX"],
            "FW_AIRSPD_MIN": float(lo),
            "FW_AIRSPD_MAX": float(hi),
            "NAV_LOITER_RAD": self._loiter_rad(),
        }

    def _on_param_request_read(self, m: Any, src: tuple[int, int]) -> None:
        name = m.param_id if isinstance(m.param_id, str) else bytes(m.param_id).decode("ascii", "replace")
        name = name.rstrip("\x00")
        px4 = self._px4_params()
        if int(m.param_index) >= 0 or name not in px4:
            return super()._on_param_request_read(m, src)
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        self.tm.send(
            hale.MAVLink_param_value_message(
                name.encode("ascii"), px4[name], hale.MAV_PARAM_TYPE_REAL32, len(PARAM_SPECS) + len(px4), 65535
            )
        )

    _handlers = MappingProxyType(
        dict(ArduPlaneService._handlers)
        | {
            hale.MAVLINK_MSG_ID_COMMAND_INT: _on_command_int,
            hale.MAVLINK_MSG_ID_SET_MODE: _on_set_mode,
            hale.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
        }
    )


class PX4Vehicle(ArduPlaneVehicle):
    """:class:`~.ardupilot_protocol.ArduPlaneVehicle` answering as PX4 (module docstring)."""

    protocol = "px4"
    autopilot_class = PX4Autopilot
    telemetry_class = PX4Telemetry
    service_class = PX4Service

    @property
    def mode_name(self) -> str:
        return PX4_MODES.get(self.ap.mode, (0, 0, str(self.ap.mode)))[2]
