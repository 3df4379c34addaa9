"""The vehicle's MAVLink service: incoming frames, commands, parameters, modes, plans.

Incoming frames are handled one by one.  A handler fed absurd values refuses them and says so
(COMMAND_ACK DENIED, PARAM_VALUE with the old value, HALE_PLAN_ACK with the reason, MISSION_ACK
with a MAV_MISSION_RESULT, STATUSTEXT).  Frames the vehicle does not act on, or that are not
addressed to it, are counted as ignored.  A bug in a handler (any other exception) is logged
with its traceback, counted in ``handler_errors`` (also in SYS_STATUS errors_count3) and the
vehicle flies on.

Ground-station heartbeats arm the GCS-loss failsafe: lost when ``FS_GCS_TMO`` vehicle seconds
and as many wall seconds (LS_GRACE while lockstep waits for a plan) passed without one (see
:meth:`MavlinkService.gcs_lost`); FS_GCS_ENABL 0 turns it off.

Parameters (PARAM_REQUEST_LIST/READ/SET, REAL32): see :data:`PARAM_SPECS`, ArduPlane names
among them.  The mission protocol (missions, the station as a fence, rally points) is
:mod:`.mission_protocol`, MAVFTP :mod:`.mavftp`; REQUEST_DATA_STREAM sets the stream groups of
:data:`DATA_STREAMS`.

The ground station's night forecast arrives as three NAMED_VALUE_FLOATs (``NIGHT_MJ``,
``T_EMPTY_H``, ``NIGHT_OK``, :data:`~.telemetry.FORECAST_NAMES`) with one ``time_boot_ms``, the
vehicle's boot time the values are stated at.  They are taken only from a sender that
heartbeats as a ground station, only finite and in range, never stamped ahead of the vehicle's
clock or older than :data:`~.telemetry.FORECAST_MAX_AGE_S` or than the forecast held, and only
as a whole consistent set (:meth:`MavlinkService.forecast_value`); anything else is dropped and
counted (``forecast_dropped``), never fatal.  :class:`~.telemetry.Telemetry` then shows it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Mapping

import numpy as np

from ..autopilot import Autopilot, ModeError
from ..dialect import hale
from ..layout import AUGMENTED
from ..link import Link, Received
from ..params import AircraftParams
from ..plan import PlanAssembler, PlanRejected, PlanResult, validate_plan
from . import mavftp
from .clock import Pacer, WallClock
from .config import VehicleConfig
from .mission_protocol import MissionProtocol
from .physics import Physics
from .stats import VehicleStats
from .telemetry import (
    BATTERY_NOMINAL_V,
    FORECAST_MAX_AGE_S,
    FORECAST_NAMES,
    STREAMS,
    NightForecast,
    Telemetry,
    joules_per_mah,
)

__all__ = ["COMPONENT_ID", "DATA_STREAMS", "ParamSpec", "PARAM_SPECS", "ParamTable", "MavlinkService"]

log = logging.getLogger(__name__)
COMPONENT_ID = hale.MAV_COMP_ID_AUTOPILOT1


@dataclass(frozen=True)
class ParamSpec:
    """One MAVLink parameter: name (<= 16 chars), range, unit, meaning.

    ``alias_of`` names the parameter whose value this one is (an ArduPlane name for a value
    the vehicle has under its own name: setting either sets both); ``integer`` parameters
    take whole numbers only (all travel as REAL32, float-cast)."""

    name: str
    lo: float
    hi: float
    unit: str
    doc: str
    alias_of: str | None = None
    integer: bool = False


#: The station's monitored fence kinds as ArduPlane's FENCE_TYPE bits: maximum altitude (1),
#: circle (2), minimum altitude (8); polygons (4) are not supported.
FENCE_ALT_MAX_BIT, FENCE_CIRCLE_BIT, FENCE_ALT_MIN_BIT = 1, 2, 8
FENCE_TYPES_SUPPORTED = FENCE_ALT_MAX_BIT | FENCE_CIRCLE_BIT | FENCE_ALT_MIN_BIT

PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("STN_RADIUS", 10.0, 1e6, "m", "station radius (breach monitor, fence circle)"),
    ParamSpec("STN_ALT_MIN", 0.0, 40000.0, "m", "altitude band, lower edge (MSL)"),
    ParamSpec("STN_ALT_MAX", 0.0, 40000.0, "m", "altitude band, upper edge (MSL)"),
    ParamSpec("FS_GCS_TMO", 1.0, 3600.0, "s", "GCS heartbeat timeout (vehicle and wall time)"),
    ParamSpec("FS_PLAN_TMO", 0.0, 86400.0, "s", "plan timeout after next_due"),
    ParamSpec("FS_PLAN_AGE", 0.0, 3600.0, "s", "oldest plan start accepted"),
    ParamSpec("LS_LOOKAHEAD", 0.0, 3600.0, "s", "lockstep plan lookahead"),
    ParamSpec("LS_GRACE", 0.1, 3600.0, "s", "lockstep wall-clock grace"),
    # ArduPlane names where the meaning is the same
    ParamSpec("FS_GCS_ENABL", 0.0, 1.0, "-", "GCS-lost failsafe: 0 off, 1 on (ArduPlane 1: heartbeat)", integer=True),
    ParamSpec("FS_LONG_TIMEOUT", 1.0, 3600.0, "s", "GCS-lost timeout (= FS_GCS_TMO)", alias_of="FS_GCS_TMO"),
    ParamSpec("FENCE_ENABLE", 0.0, 1.0, "-", "station fence monitor: 0 off, 1 on", integer=True),
    ParamSpec(
        "FENCE_TYPE",
        0.0,
        float(FENCE_TYPES_SUPPORTED),
        "-",
        "fences monitored: bits 1 alt max, 2 circle, 8 alt min",
        integer=True,
    ),
    ParamSpec("FENCE_RADIUS", 10.0, 1e6, "m", "fence circle radius (= STN_RADIUS)", alias_of="STN_RADIUS"),
    ParamSpec("FENCE_ALT_MIN", 0.0, 40000.0, "m", "fence floor (= STN_ALT_MIN)", alias_of="STN_ALT_MIN"),
    ParamSpec("FENCE_ALT_MAX", 0.0, 40000.0, "m", "fence ceiling (= STN_ALT_MAX)", alias_of="STN_ALT_MAX"),
    ParamSpec(
        "BATT_CAPACITY",
        1.0,
        2e9,
        "mAh",
        f"battery monitor capacity, mAh at {BATTERY_NOMINAL_V:g} V (remaining %)",
        integer=True,
    ),
) + tuple(ParamSpec(name, 0.0, 100.0, "Hz", f"rate of {fld}") for name, fld, _ in STREAMS)

#: REQUEST_DATA_STREAM groups (MAV_DATA_STREAM) and the streams (SR_* parameters) each one sets,
#: after ArduPlane's grouping of the messages the vehicle has; HALE_STATE and HOME_POSITION are
#: in no group (the planner's lifeline is not changed by a stock ground station's rate request).
DATA_STREAMS: Mapping[int, tuple[str, ...]] = MappingProxyType(
    {
        hale.MAV_DATA_STREAM_RAW_SENSORS: (),
        hale.MAV_DATA_STREAM_EXTENDED_STATUS: ("SR_SYS_STATUS", "SR_GPS_RAW", "SR_POS_TARGET", "SR_EXT_STATE"),
        hale.MAV_DATA_STREAM_RC_CHANNELS: (),
        hale.MAV_DATA_STREAM_RAW_CONTROLLER: (),
        hale.MAV_DATA_STREAM_POSITION: ("SR_GLOBAL_POS",),
        hale.MAV_DATA_STREAM_EXTRA1: ("SR_ATTITUDE",),
        hale.MAV_DATA_STREAM_EXTRA2: ("SR_VFR_HUD",),
        hale.MAV_DATA_STREAM_EXTRA3: ("SR_BATTERY", "SR_SYSTEM_TIME", "SR_WIND"),
        hale.MAV_DATA_STREAM_ALL: (
            "SR_SYS_STATUS",
            "SR_GPS_RAW",
            "SR_POS_TARGET",
            "SR_EXT_STATE",
            "SR_GLOBAL_POS",
            "SR_ATTITUDE",
            "SR_VFR_HUD",
            "SR_BATTERY",
            "SR_SYSTEM_TIME",
            "SR_WIND",
        ),
    }
)

_SPECS_BY_NAME: Mapping[str, ParamSpec] = MappingProxyType({s.name: s for s in PARAM_SPECS})
_PARAM_INDEX: Mapping[str, int] = MappingProxyType({s.name: i for i, s in enumerate(PARAM_SPECS)})


class ParamTable:
    """The parameter values (float32-rounded), from the configuration and the aircraft;
    ``on_change`` is called with the values at the start and whenever one changes."""

    def __init__(
        self, cfg: VehicleConfig, params: AircraftParams, on_change: Callable[[Mapping[str, float]], None]
    ) -> None:
        lim = params.limits
        v = {
            "STN_RADIUS": cfg.station.radius or lim.station_radius_hard,
            "STN_ALT_MIN": cfg.station.alt_min or max(0.0, lim.h_min - 100.0),
            "STN_ALT_MAX": cfg.station.alt_max or min(40000.0, lim.h_max + 100.0),
            "FS_GCS_TMO": cfg.failsafe.gcs_timeout,
            "FS_PLAN_TMO": cfg.failsafe.plan_timeout,
            "FS_PLAN_AGE": cfg.failsafe.plan_max_age,
            "LS_LOOKAHEAD": cfg.lockstep.lookahead,
            "LS_GRACE": cfg.lockstep.grace,
            "FS_GCS_ENABL": 1.0,
            "FENCE_ENABLE": 1.0,
            "FENCE_TYPE": float(FENCE_TYPES_SUPPORTED),
            "BATT_CAPACITY": float(round(params.battery.capacity / joules_per_mah())),
        }
        for name, fld, _ in STREAMS:
            v[name] = float(getattr(cfg.telemetry, fld))
        for s in PARAM_SPECS:
            if s.alias_of is not None:
                v[s.name] = v[s.alias_of]
        self.values: dict[str, float] = {k: float(np.float32(x)) for k, x in v.items()}
        self._on_change = on_change
        on_change(self.values)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __contains__(self, name: object) -> bool:
        return name in self.values

    @staticmethod
    def spec(name: str) -> ParamSpec | None:
        return _SPECS_BY_NAME.get(name)

    @staticmethod
    def index(name: str) -> int:
        return _PARAM_INDEX[name]

    def set(self, name: str, value: float) -> tuple[bool, str]:
        """Set a parameter (and its aliases); (accepted, reason).  Refuses unknown names,
        non-finite values, values out of range, fractions for integer parameters, unsupported
        FENCE_TYPE bits and an inverted altitude band."""
        spec = _SPECS_BY_NAME.get(name)
        if spec is None:
            return False, f"unknown parameter {name!r}"
        if not math.isfinite(value) or not (spec.lo <= value <= spec.hi):
            return False, f"{name} = {value:g} outside [{spec.lo:g}, {spec.hi:g}] {spec.unit}"
        if spec.integer and value != int(value):
            return False, f"{name} takes whole numbers, got {value:g}"
        canon = spec.alias_of or name
        if canon == "FENCE_TYPE" and int(value) & ~FENCE_TYPES_SUPPORTED:
            return False, "FENCE_TYPE: only bits 1 (alt max), 2 (circle), 8 (alt min) are supported"
        pv = self.values
        if (
            canon == "STN_ALT_MIN"
            and value >= pv["STN_ALT_MAX"]
            or canon == "STN_ALT_MAX"
            and value <= pv["STN_ALT_MIN"]
        ):
            return False, "STN_ALT_MIN must stay below STN_ALT_MAX"
        v = float(np.float32(value))
        for s in PARAM_SPECS:
            if s.name == canon or s.alias_of == canon:
                pv[s.name] = v
        self._on_change(pv)
        return True, ""

    def fence_limits(self) -> tuple[float, float, float]:
        """The monitored (radius, alt_min, alt_max), m: a fence that FENCE_ENABLE or FENCE_TYPE
        turn off becomes unbounded (inf, -inf, inf)."""
        pv = self.values
        on = pv["FENCE_ENABLE"] >= 1.0
        bits = int(pv["FENCE_TYPE"]) if on else 0
        return (
            pv["STN_RADIUS"] if bits & FENCE_CIRCLE_BIT else math.inf,
            pv["STN_ALT_MIN"] if bits & FENCE_ALT_MIN_BIT else -math.inf,
            pv["STN_ALT_MAX"] if bits & FENCE_ALT_MAX_BIT else math.inf,
        )


def _as_int(v: float) -> int | None:
    """An integral float as int (None for NaN, inf, fractions or beyond 2^31)."""
    if not math.isfinite(v) or v != int(v) or abs(v) > 2**31:
        return None
    return int(v)


class MavlinkService:
    """Answers the frames that reach the vehicle (see the module docstring)."""

    def __init__(
        self,
        cfg: VehicleConfig,
        link: Link,
        *,
        sysid: int,
        params: AircraftParams,
        ap: Autopilot,
        physics: Physics,
        pacer: Pacer,
        telemetry: Telemetry,
        param_table: ParamTable,
        stats: VehicleStats,
        wall: WallClock,
    ) -> None:
        self.cfg = cfg
        self.link = link
        self.sysid = sysid
        self.p = params
        self.ap = ap
        self.physics = physics
        self.pacer = pacer
        self.tm = telemetry
        self.params = param_table
        self.stats = stats
        self.wall = wall
        self.dt = physics.dt
        self.assembler = PlanAssembler()
        self._plan_results: dict[int, int] = {}
        self._last_gcs_hb_t: float | None = None
        self._last_gcs_hb_wall = 0.0
        self._gcs_sources: set[tuple[int, int]] = set()  # (sysid, compid) heard heartbeating as a GCS
        self._fc_pending: tuple[tuple[int, int], int, dict[str, float]] | None = None  # (sender, time_boot_ms, values)
        self._fc_anchor_ms = -1  # time_boot_ms of the forecast held
        p = params.site
        self.missions = MissionProtocol(
            send=telemetry.send,
            text=telemetry.text,
            wall=wall,
            centre_e7=(int(round(p.latitude_deg * 1e7)), int(round(p.longitude_deg * 1e7))),
            radius=lambda: self.params["STN_RADIUS"],
            set_radius=lambda r: self.params.set("STN_RADIUS", r),
        )

    # -- receiving --------------------------------------------------------------------------
    def poll(self, timeout: float) -> None:
        """Handle the frames waiting, after waiting up to ``timeout`` wall seconds for one."""
        for r in self.wall.wait(timeout, lambda t: self.link.recv(timeout=t, max_datagrams=2000)):
            self.handle(r)
        self.missions.tick()

    def _for_me(self, m: Any) -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, COMPONENT_ID)

    def handle(self, r: Received) -> None:
        """Handle one valid frame; a bug in its handler is logged and counted, never fatal."""
        m = r.msg
        hdr = m.get_header()
        src = (int(hdr.srcSystem), int(hdr.srcComponent))
        if src[0] == self.sysid and src[1] == COMPONENT_ID:
            self.stats.rx_ignored += 1
            return
        handler = self._handlers.get(m.get_msgId())
        if handler is None:
            self.stats.rx_ignored += 1
            return
        try:
            handler(self, m, src)
        except Exception:  # a bug, not bad input (handlers answer that): keep flying, loudly
            self.stats.handler_errors += 1
            log.exception("bug while handling a %s from %s (frame dropped, vehicle flies on)", m.get_type(), src)
            return
        self.stats.rx_handled += 1

    # -- heartbeats -------------------------------------------------------------------------
    def _on_heartbeat(self, m: Any, src: tuple[int, int]) -> None:
        if m.type == hale.MAV_TYPE_GCS:
            self._last_gcs_hb_t = self.physics.t
            self._last_gcs_hb_wall = self.wall.now()
            if len(self._gcs_sources) < 64:
                self._gcs_sources.add(src)

    def gcs_lost(self) -> bool:
        """The ground station is lost: no GCS heartbeat for FS_GCS_TMO vehicle seconds *and*
        FS_GCS_TMO wall seconds (LS_GRACE wall seconds while lockstep waits on the planner,
        :meth:`Pacer.gcs_wall_limit`); armed by the first one; never with FS_GCS_ENABL 0."""
        if self._last_gcs_hb_t is None or self.params["FS_GCS_ENABL"] < 1.0:
            return False  # armed by the first ground-station heartbeat; or switched off
        tmo = self.params["FS_GCS_TMO"]
        if self.physics.t - self._last_gcs_hb_t <= tmo:
            return False
        return self.wall.now() - self._last_gcs_hb_wall > self.pacer.gcs_wall_limit(tmo, self.params["LS_GRACE"])

    # -- commands ---------------------------------------------------------------------------
    def _ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        self.tm.send(hale.MAVLink_command_ack_message(command & 0xFFFF, result, 0, 0, src[0], src[1]))

    def _on_command_long(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self._command(int(m.command), params, src)

    def _on_command_int(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        params = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
        self._command(int(m.command), params, src)

    def _command(self, cmd: int, p: tuple, src: tuple[int, int]) -> None:
        after: Callable[[], None] | None = None
        if cmd == hale.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(p[0], p[1])
        elif cmd == hale.MAV_CMD_REQUEST_MESSAGE:
            result, after = self._request_message(p[0])
        elif cmd == hale.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result, after = hale.MAV_RESULT_ACCEPTED, self.tm.autopilot_version
        elif cmd == hale.MAV_CMD_GET_HOME_POSITION:
            result, after = hale.MAV_RESULT_ACCEPTED, self.tm.home
        elif cmd == hale.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(p[0], p[1])
        elif cmd == hale.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = _as_int(p[0])
            iv = self._interval_us(mid) if mid is not None else None
            if iv is None:
                result = hale.MAV_RESULT_DENIED
            else:
                result = hale.MAV_RESULT_ACCEPTED
                after = lambda: self.tm.send(hale.MAVLink_message_interval_message(mid, iv))  # noqa: E731
        elif cmd == hale.MAV_CMD_COMPONENT_ARM_DISARM:
            result = hale.MAV_RESULT_ACCEPTED if p[0] == 1.0 else hale.MAV_RESULT_DENIED  # flying: no disarm
        else:
            result = hale.MAV_RESULT_UNSUPPORTED
        if result == hale.MAV_RESULT_UNSUPPORTED:
            self.stats.commands_unsupported += 1
        elif result != hale.MAV_RESULT_ACCEPTED:
            self.stats.commands_denied += 1
        self._ack(cmd, result, src)
        if after is not None:
            after()

    def _set_mode(self, base_mode: float, custom: float) -> int:
        b, c = _as_int(base_mode), _as_int(custom)
        if b is None or c is None or not (b & hale.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return hale.MAV_RESULT_DENIED
        try:
            ev = self.ap.set_mode(c, float(self.physics.xa[AUGMENTED.h]))
        except ModeError as exc:
            self.tm.text(4, str(exc))
            return hale.MAV_RESULT_DENIED
        self.tm.events(ev)
        self.tm.heartbeat()
        return hale.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, m: Any, src: tuple[int, int]) -> None:
        if m.target_system not in (0, self.sysid):
            self.stats.rx_ignored += 1
            return
        self._ack(hale.MAV_CMD_DO_SET_MODE, self._set_mode(float(m.base_mode), float(m.custom_mode)), src)

    def _request_message(self, p1: float) -> tuple[int, Callable[[], None] | None]:
        mid = _as_int(p1)
        if mid == hale.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return hale.MAV_RESULT_ACCEPTED, self.tm.autopilot_version
        if mid == hale.MAVLINK_MSG_ID_HOME_POSITION:
            return hale.MAV_RESULT_ACCEPTED, self.tm.home
        if mid == hale.MAVLINK_MSG_ID_HEARTBEAT:
            return hale.MAV_RESULT_ACCEPTED, self.tm.heartbeat
        if mid == hale.MAVLINK_MSG_ID_HALE_STATE or mid == hale.MAVLINK_MSG_ID_SYSTEM_TIME:
            return hale.MAV_RESULT_ACCEPTED, self.tm.hold
        if mid == hale.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return hale.MAV_RESULT_ACCEPTED, self.tm.extended_sys_state
        if mid == hale.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT:
            return hale.MAV_RESULT_ACCEPTED, self.tm.position_target
        return hale.MAV_RESULT_DENIED, None

    @staticmethod
    def _stream_param(mid: int) -> str | None:
        return next((name for name, _, m in STREAMS if m == mid), None)

    def _interval_us(self, mid: int) -> int | None:
        if mid == hale.MAVLINK_MSG_ID_HEARTBEAT:
            return int(round(self.tm.steps_of(1.0) * self.dt * 1e6))
        name = self._stream_param(mid)
        if name is None:
            return None
        steps = self.tm.steps_of(self.params[name])
        return -1 if steps == 0 else int(round(steps * self.dt * 1e6))

    def _set_interval(self, p1: float, p2: float) -> int:
        mid = _as_int(p1)
        name = self._stream_param(mid) if mid is not None else None
        if name is None or not math.isfinite(p2):
            return hale.MAV_RESULT_DENIED
        if p2 == -1.0:
            rate = 0.0
        elif p2 == 0.0:
            fld = next(f for n_, f, _ in STREAMS if n_ == name)
            rate = float(getattr(self.cfg.telemetry, fld))
        elif p2 > 0.0:
            rate = min(1e6 / p2, 1.0 / self.dt)
        else:
            return hale.MAV_RESULT_DENIED
        ok, _ = self.params.set(name, rate)
        return hale.MAV_RESULT_ACCEPTED if ok else hale.MAV_RESULT_DENIED

    def _on_request_data_stream(self, m: Any, src: tuple[int, int]) -> None:
        """REQUEST_DATA_STREAM: the rate (Hz of vehicle time, at most one message per physics
        step; 0 or start_stop 0: off) of every stream in the group (:data:`DATA_STREAMS`)."""
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        names = DATA_STREAMS.get(int(m.req_stream_id))
        if names is None:
            self.stats.rx_ignored += 1
            return
        rate = min(float(m.req_message_rate), 1.0 / self.dt) if m.start_stop else 0.0
        for name in names:
            self.params.set(name, rate)

    # -- parameters -------------------------------------------------------------------------
    def _param_value(self, name: str) -> None:
        self.tm.send(
            hale.MAVLink_param_value_message(
                name.encode("ascii"),
                self.params[name],
                hale.MAV_PARAM_TYPE_REAL32,
                len(PARAM_SPECS),
                self.params.index(name),
            )
        )

    def _on_param_request_list(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        for s in PARAM_SPECS:
            self._param_value(s.name)

    def _on_param_request_read(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        idx = int(m.param_index)
        if 0 <= idx < len(PARAM_SPECS):
            self._param_value(PARAM_SPECS[idx].name)
        elif idx < 0 and m.param_id in self.params:
            self._param_value(m.param_id)
        else:
            self.stats.params_refused += 1

    def _on_param_set(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        name = m.param_id
        ok, why = self.params.set(name, float(m.param_value))
        if not ok:
            self.stats.params_refused += 1
            self.tm.text(4, f"PARAM_SET refused: {why}")
        if name in self.params:
            self._param_value(name)  # the new value, or the old one echoed
            spec = self.params.spec(name)
            if ok and spec is not None:
                canon = spec.alias_of or name
                for s in PARAM_SPECS:  # its aliases changed too: say so
                    if s.name != name and (s.name == canon or s.alias_of == canon):
                        self._param_value(s.name)

    # -- mission protocol, MAVFTP -------------------------------------------------------------
    def _on_mission(self, m: Any, src: tuple[int, int]) -> None:
        """MISSION_* frames, handed to :class:`MissionProtocol`."""
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        mp, mid = self.missions, m.get_msgId()
        if mid == hale.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
            handled = mp.on_request_list(m, src)
        elif mid in (hale.MAVLINK_MSG_ID_MISSION_REQUEST_INT, hale.MAVLINK_MSG_ID_MISSION_REQUEST):
            handled = mp.on_request_item(m, src)
        elif mid == hale.MAVLINK_MSG_ID_MISSION_COUNT:
            handled = mp.on_count(m, src)
        elif mid in (hale.MAVLINK_MSG_ID_MISSION_ITEM_INT, hale.MAVLINK_MSG_ID_MISSION_ITEM):
            handled = mp.on_item(m, src, is_int=mid == hale.MAVLINK_MSG_ID_MISSION_ITEM_INT)
        elif mid == hale.MAVLINK_MSG_ID_MISSION_ACK:
            handled = mp.on_ack(m, src)
        else:
            handled = mp.on_clear_all(m, src)
        if not handled:
            self.stats.rx_ignored += 1

    def _on_ftp(self, m: Any, src: tuple[int, int]) -> None:
        if m.target_system not in (0, self.sysid) or m.target_component not in (0, COMPONENT_ID):
            self.stats.rx_ignored += 1
            return
        self.tm.send(hale.MAVLink_file_transfer_protocol_message(0, src[0], src[1], list(mavftp.answer(m.payload))))

    # -- the night forecast -------------------------------------------------------------------
    def _on_named_value_float(self, m: Any, src: tuple[int, int]) -> None:
        raw = m.name
        name = (raw.decode("ascii", "replace") if isinstance(raw, (bytes, bytearray)) else str(raw)).rstrip("\0")
        if name not in FORECAST_NAMES:
            self.stats.rx_ignored += 1
            return
        why = self.forecast_value(name, float(m.value), int(m.time_boot_ms), src)
        if why:
            self.stats.forecast_dropped += 1
            log.debug("forecast value %s = %r from %s dropped: %s", name, m.value, src, why)

    def forecast_value(self, name: str, value: float, time_boot_ms: int, src: tuple[int, int]) -> str:
        """One value of the ground station's night forecast; "" if taken, else why it is dropped.

        Taken from a sender heard heartbeating as a GCS, finite and in range (``NIGHT_MJ``
        from -10 to +1 battery capacities: a shortfall may exceed the battery, a margin cannot;
        ``T_EMPTY_H`` -1 or 0..240 h, ``NIGHT_OK`` 0 or 1),
        stamped at most 1 s ahead of the vehicle's clock and at most FORECAST_MAX_AGE_S behind
        it, not older than the forecast held.  When the three values of one sender and one
        ``time_boot_ms`` are in and agree (survivable: no empty battery, no negative margin),
        the forecast is shown (:meth:`Telemetry.set_forecast`)."""
        if src not in self._gcs_sources:
            return "the sender is not a ground station (no GCS heartbeat from it)"
        if not math.isfinite(value):
            return "not a finite number"
        cap_mj = self.p.battery.capacity / 1e6
        if name == "NIGHT_MJ" and not -10.0 * cap_mj <= value <= cap_mj:
            return f"{value:g} MJ outside [-10, 1] battery capacities ({cap_mj:g} MJ)"
        if name == "T_EMPTY_H" and not (value == -1.0 or 0.0 <= value <= 240.0):
            return f"{value:g} h is neither -1 nor within 0..240 h"
        if name == "NIGHT_OK" and value not in (0.0, 1.0):
            return f"{value:g} is neither 0 nor 1"
        now = self.physics.k * self.dt
        anchor = time_boot_ms / 1000.0
        if anchor > now + 1.0 or anchor < now - FORECAST_MAX_AGE_S:
            return f"stamped {anchor:.3f} s since boot, the vehicle is at {now:.3f} s"
        if time_boot_ms < self._fc_anchor_ms:
            return "older than the forecast held"
        pending = self._fc_pending
        if pending is None or pending[0] != src or pending[1] != time_boot_ms or name in pending[2]:
            pending = self._fc_pending = (src, time_boot_ms, {})
        values = pending[2]
        values[name] = value
        if len(values) < len(FORECAST_NAMES):
            return ""
        self._fc_pending = None
        margin_mj, t_empty_h, ok = (values[n] for n in FORECAST_NAMES)
        survives = ok == 1.0
        if survives and (t_empty_h >= 0.0 or margin_mj < 0.0):
            return "inconsistent: survivable with an empty battery or a negative margin"
        self._fc_anchor_ms = time_boot_ms
        self.stats.forecasts_taken += 1
        self.tm.set_forecast(
            NightForecast(
                margin=margin_mj * 1e6,
                t_empty=None if t_empty_h < 0.0 else anchor + t_empty_h * 3600.0,
                survives=survives,
                t_anchor=anchor,
            )
        )
        return ""

    # -- plans ------------------------------------------------------------------------------
    def _plan_ack(
        self, plan_id: int, result: int, src: tuple[int, int], *, chunk_count: int = 0, mask: int = 0
    ) -> None:
        active = self.ap.plan_at(self.physics.t)
        self.tm.send(
            hale.MAVLink_hale_plan_ack_message(
                src[0],
                src[1],
                plan_id & 0xFFFFFFFF,
                result,
                chunk_count & 0xFFFF,
                mask,
                active.plan_id if active else 0,
            )
        )

    def _reject(self, rej: PlanRejected, src: tuple[int, int]) -> None:
        name = PlanResult.name(rej.reason)
        self.stats.plans_rejected[name] = self.stats.plans_rejected.get(name, 0) + 1
        self._plan_ack(rej.plan_id, rej.reason, src, chunk_count=rej.chunk_count, mask=rej.missing_mask)
        sev = 6 if rej.reason == PlanResult.MISSING_CHUNKS else 4
        self.tm.text(sev, f"Plan {rej.plan_id} {name}: {rej.text}")

    def _on_plan_chunk(self, m: Any, src: tuple[int, int]) -> None:
        if not self._for_me(m):
            self.stats.rx_ignored += 1
            return
        now = self.physics.t
        try:
            plan = self.assembler.add(m, now)
        except PlanRejected as rej:
            self._reject(rej, src)
            return
        if plan is None:
            return
        pid = plan.plan_id
        n_chunks = int(m.chunk_count)
        done = self._plan_results.get(pid)
        if done is not None:  # a resend of a plan already decided: answer the same
            self._plan_ack(pid, done, src, chunk_count=n_chunks)
            return
        try:
            validate_plan(
                plan,
                self.p,
                now,
                max_age_s=self.params["FS_PLAN_AGE"],
                max_duration_s=self.cfg.failsafe.plan_max_duration,
                station_radius=self.params["STN_RADIUS"],
                glide=self.physics.battery_empty,
            )
        except PlanRejected as rej:
            self._plan_results[pid] = rej.reason
            rej.chunk_count = n_chunks
            self._reject(rej, src)
            self._trim_results()
            return
        self.ap.accept(plan, now)
        self.assembler.accepted(pid)
        self._plan_results[pid] = PlanResult.ACCEPTED
        self._trim_results()
        self.stats.plans_accepted += 1
        self.pacer.plan_accepted()
        self._plan_ack(pid, PlanResult.ACCEPTED, src, chunk_count=n_chunks)
        log.debug("plan %d accepted: t0 %.1f, next_due %.1f, t_end %.1f", pid, plan.t0, plan.next_due, plan.t_end)

    def _trim_results(self) -> None:
        while len(self._plan_results) > 32:
            self._plan_results.pop(next(iter(self._plan_results)))

    _handlers: Mapping[int, Callable[["MavlinkService", Any, tuple[int, int]], None]] = MappingProxyType(
        {
            hale.MAVLINK_MSG_ID_HEARTBEAT: _on_heartbeat,
            hale.MAVLINK_MSG_ID_COMMAND_LONG: _on_command_long,
            hale.MAVLINK_MSG_ID_COMMAND_INT: _on_command_int,
            hale.MAVLINK_MSG_ID_SET_MODE: _on_set_mode,
            hale.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
            hale.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
            hale.MAVLINK_MSG_ID_PARAM_SET: _on_param_set,
            hale.MAVLINK_MSG_ID_HALE_PLAN_CHUNK: _on_plan_chunk,
            hale.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: _on_request_data_stream,
            hale.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: _on_ftp,
            hale.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: _on_named_value_float,
            **dict.fromkeys(
                (
                    hale.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
                    hale.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
                    hale.MAVLINK_MSG_ID_MISSION_REQUEST,
                    hale.MAVLINK_MSG_ID_MISSION_COUNT,
                    hale.MAVLINK_MSG_ID_MISSION_ITEM_INT,
                    hale.MAVLINK_MSG_ID_MISSION_ITEM,
                    hale.MAVLINK_MSG_ID_MISSION_ACK,
                    hale.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
                ),
                _on_mission,
            ),
        }
    )
