"""Stock ground stations (QGroundControl, MAVProxy) against the vehicle: an emulated
QGroundControl connect sequence, the mission protocol (the station as a fence, refused uploads,
retries on a silent ground station), MAVFTP, live ArduPlane parameters, REQUEST_DATA_STREAM,
EXTENDED_SYS_STATE, POSITION_TARGET_GLOBAL_INT and the GCS-loss timeout at speedup
(docs/gcs_compat.md).  The vehicle runs in a thread of the test (as in test_sitl_vehicle.py)."""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import pytest
from test_sitl_vehicle import Harness, harness, model, plan_from, vtime  # noqa: F401 (the vehicle tests' fixtures)

from sitl_aircraft.autopilot import MODE_GUIDED, MODE_LOITER
from sitl_aircraft.dialect import hale
from sitl_aircraft.geodesy import ne_to_latlon
from sitl_aircraft.link import Link
from sitl_aircraft.plan import PlanResult
from sitl_aircraft.vehicle import PARAM_SPECS, Clock, ManualClock, VehicleModel, mavftp, vehicle_config_from_dict
from sitl_aircraft.vehicle.mission_protocol import ITEM_TIMEOUT_S, MAX_RETRIES, Item, check_fence_item
from sitl_aircraft.vehicle.service import FENCE_ALT_MAX_BIT, FENCE_ALT_MIN_BIT, FENCE_CIRCLE_BIT, ParamTable
from sitl_aircraft.vehicle.telemetry import joules_per_mah

FENCE, MISSION, RALLY = hale.MAV_MISSION_TYPE_FENCE, hale.MAV_MISSION_TYPE_MISSION, hale.MAV_MISSION_TYPE_RALLY
GEOFENCE = hale.MAV_SYS_STATUS_GEOFENCE


def _is(kind: str, **fields: Any):
    return lambda m: m.get_type() == kind and all(getattr(m, k) == v for k, v in fields.items())


def _ftp(h: Harness, seq: int, opcode: int, data: bytes = b"") -> tuple[int, ...]:
    """Send one MAVFTP request; the answer's header (seq, session, opcode, size, req_opcode,
    burst_complete, padding, offset) and data[0]."""
    payload = (struct.pack("<HBBBBBBI", seq, 0, opcode, len(data), 0, 0, 0, 0) + data).ljust(251, b"\0")
    h.send(h.mav.file_transfer_protocol_encode(0, 1, 1, list(payload)))
    ans = bytes(h.wait(lambda m: m.get_type() == "FILE_TRANSFER_PROTOCOL").payload)
    return struct.unpack_from("<HBBBBBBI", ans) + (ans[12],)


def _param(h: Harness, name: str) -> float:
    h.send(h.mav.param_request_read_encode(1, 1, name.encode(), -1))
    return h.wait(_is("PARAM_VALUE", param_id=name)).param_value


def _set(h: Harness, name: str, value: float) -> float:
    h.send(h.mav.param_set_encode(1, 1, name.encode(), value, hale.MAV_PARAM_TYPE_REAL32))
    return h.wait(_is("PARAM_VALUE", param_id=name)).param_value


def _download(h: Harness, mission_type: int) -> list[Any]:
    h.send(h.mav.mission_request_list_encode(1, 1, mission_type))
    n = h.wait(_is("MISSION_COUNT", mission_type=mission_type)).count
    items = []
    for seq in range(n):
        h.send(h.mav.mission_request_int_encode(1, 1, seq, mission_type))
        items.append(h.wait(_is("MISSION_ITEM_INT", mission_type=mission_type, seq=seq)))
    h.send(h.mav.mission_ack_encode(1, 1, hale.MAV_MISSION_ACCEPTED, mission_type))
    return items


def _upload_first(h: Harness, mission_type: int, count: int) -> Any:
    """MISSION_COUNT; the vehicle's first answer (a MISSION_REQUEST_INT or a MISSION_ACK)."""
    h.send(h.mav.mission_count_encode(1, 1, count, mission_type))
    return h.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK") and m.mission_type == mission_type)


def _item(
    h: Harness, mission_type: int, command: int, frame: int, p1: float, lat_e7: int, lon_e7: int, seq: int = 0
) -> Any:
    h.send(
        h.mav.mission_item_int_encode(1, 1, seq, frame, command, 0, 1, p1, 0, 0, 0, lat_e7, lon_e7, 0.0, mission_type)
    )


def _fly(h: Harness, seconds: float) -> list[Any]:
    """:meth:`Harness.fly`, returning every message up to the HALE_STATE of the instant reached."""
    h.vt += seconds
    h.wall.advance(seconds / h.clock.speedup + 1e-7)
    return h.gather(lambda ms: bool(ms) and ms[-1].get_type() == "HALE_STATE" and vtime(ms[-1]) >= h.vt - 1e-6)


def _lost(msgs: list[Any]) -> bool:
    return any(m.get_type() == "STATUSTEXT" and "heartbeat lost" in m.text for m in msgs)


def _centre_e7(model: VehicleModel) -> tuple[int, int]:
    s = model.params.site
    return round(s.latitude_deg * 1e7), round(s.longitude_deg * 1e7)


# ---------------------------------------------------------------------------------------------
def test_emulated_qgroundcontrol_connect_every_request_answered(harness, model):
    h = harness(Clock.paced(20.0))
    h.beat()  # QGC heartbeats at 1 Hz
    # AUTOPILOT_VERSION: mission protocol with fence and rally
    assert (
        h.command(hale.MAV_CMD_REQUEST_MESSAGE, hale.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result
        == hale.MAV_RESULT_ACCEPTED
    )
    caps = h.wait(_is("AUTOPILOT_VERSION")).capabilities
    for bit in (
        hale.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        hale.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
        hale.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
        hale.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
    ):
        assert caps & bit
    assert not caps & hale.MAV_PROTOCOL_CAPABILITY_FTP
    assert h.command(hale.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == hale.MAV_RESULT_ACCEPTED
    assert h.wait(_is("AUTOPILOT_VERSION")).capabilities == caps
    # MAVFTP probe (the parameter file): a NAK at once, then the parameter protocol
    seq, _, op, size, req, *_, err = _ftp(h, 41, 4, b"@PARAM/param.pck?withdefaults=1")  # OpenFileRO
    assert (seq, op, size, req, err) == (42, mavftp.NAK, 1, 4, mavftp.ERR_FILE_NOT_FOUND)
    assert _ftp(h, 43, 2)[2] == mavftp.ACK  # ResetSessions: nothing to reset
    # the full parameter list, every index once, ArduPlane names among them
    h.send(h.mav.param_request_list_encode(1, 1))
    got: dict[str, Any] = {}
    while len(got) < len(PARAM_SPECS):
        m = h.wait(_is("PARAM_VALUE"))
        got[m.param_id] = m
    assert sorted(m.param_index for m in got.values()) == list(range(len(PARAM_SPECS)))
    assert {m.param_count for m in got.values()} == {len(PARAM_SPECS)}
    for name in (
        "FS_GCS_ENABL",
        "FS_LONG_TIMEOUT",
        "FENCE_ENABLE",
        "FENCE_TYPE",
        "FENCE_RADIUS",
        "FENCE_ALT_MIN",
        "FENCE_ALT_MAX",
        "BATT_CAPACITY",
    ):
        assert name in got
    assert got["FENCE_RADIUS"].param_value == got["STN_RADIUS"].param_value == pytest.approx(3300.0)
    assert got["FS_LONG_TIMEOUT"].param_value == got["FS_GCS_TMO"].param_value == 10.0
    assert (
        got["BATT_CAPACITY"].param_value == round(model.params.battery.capacity / joules_per_mah()) == 956900
    )  # docs/gcs_compat.md
    # mission, fence and rally downloads
    assert _download(h, MISSION) == [] and _download(h, RALLY) == []
    (fence,) = _download(h, FENCE)
    assert fence.command == hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION and fence.frame == hale.MAV_FRAME_GLOBAL
    assert fence.param1 == pytest.approx(3300.0) and (fence.x, fence.y) == _centre_e7(model)
    # the legacy MISSION_REQUEST is answered with MISSION_ITEM_INT too; a wrong seq with a reason
    h.send(h.mav.mission_request_encode(1, 1, 0, FENCE))
    assert h.wait(_is("MISSION_ITEM_INT", mission_type=FENCE)).command == hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
    h.send(h.mav.mission_request_int_encode(1, 1, 0, MISSION))
    assert h.wait(_is("MISSION_ACK", mission_type=MISSION)).type == hale.MAV_MISSION_INVALID_SEQUENCE
    h.send(h.mav.mission_request_list_encode(1, 1, 7))  # no such mission type
    assert h.wait(_is("MISSION_ACK", mission_type=7)).type == hale.MAV_MISSION_UNSUPPORTED
    # stream rates (QGC's ArduPilot plugin, MAVProxy's ALL): HALE_STATE is in no group
    h.send(h.mav.request_data_stream_encode(1, 1, hale.MAV_DATA_STREAM_ALL, 0, 0))
    assert _param(h, "SR_VFR_HUD") == 0.0 and _param(h, "SR_POS_TARGET") == 0.0 and _param(h, "SR_HALE_STATE") == 1.0
    h.send(h.mav.request_data_stream_encode(1, 1, hale.MAV_DATA_STREAM_EXTRA2, 1, 1))
    assert _param(h, "SR_VFR_HUD") == 1.0
    h.send(h.mav.request_data_stream_encode(1, 1, hale.MAV_DATA_STREAM_EXTRA1, 0, 1))  # rate 0: off
    assert _param(h, "SR_ATTITUDE") == 0.0
    h.send(
        h.mav.request_data_stream_encode(1, 1, hale.MAV_DATA_STREAM_EXTRA1, 2, 1)
    )  # 2 Hz: one per physics step (1 s)
    assert _param(h, "SR_ATTITUDE") == 1.0
    h.send(h.mav.request_data_stream_encode(1, 1, hale.MAV_DATA_STREAM_EXTENDED_STATUS, 4, 0))  # stop
    assert _param(h, "SR_SYS_STATUS") == 0.0 and _param(h, "SR_GPS_RAW") == 0.0 and _param(h, "SR_HALE_STATE") == 1.0
    h.send(h.mav.request_data_stream_encode(1, 1, hale.MAV_DATA_STREAM_EXTENDED_STATUS, 1, 1))
    att = [
        m for m in h.gather(lambda ms: sum(m.get_type() == "ATTITUDE" for m in ms) == 4) if m.get_type() == "ATTITUDE"
    ]
    assert set(np.diff([m.time_boot_ms for m in att]).tolist()) == {1000}
    # SYS_STATUS: the fence present, enabled and healthy (on station)
    ss = h.wait(_is("SYS_STATUS"))
    assert ss.onboard_control_sensors_present & GEOFENCE and ss.onboard_control_sensors_enabled & GEOFENCE
    assert ss.onboard_control_sensors_health & GEOFENCE
    # EXTENDED_SYS_STATE on request and streamed
    assert (
        h.command(hale.MAV_CMD_REQUEST_MESSAGE, hale.MAVLINK_MSG_ID_EXTENDED_SYS_STATE).result
        == hale.MAV_RESULT_ACCEPTED
    )
    es = h.wait(_is("EXTENDED_SYS_STATE"))
    assert es.landed_state == hale.MAV_LANDED_STATE_IN_AIR and es.vtol_state == hale.MAV_VTOL_STATE_UNDEFINED
    assert h.v.stats.handler_errors == 0


def test_mavftp_answers_every_opcode_without_a_file_system():
    def ask(opcode: int, seq: int = 7, session: int = 3) -> tuple[int, ...]:
        req = struct.pack("<HBBBBBBI", seq, session, opcode, 0, 0, 0, 0, 0).ljust(251, b"\0")
        ans = mavftp.answer(req)
        assert len(ans) == mavftp.PAYLOAD_LEN
        return struct.unpack_from("<HBBBBBBI", ans) + (ans[12],)

    for op in (3, 4, 6, 8, 9, 10, 11, 12, 13, 14):  # operations on a path
        assert ask(op)[2:5] == (mavftp.NAK, 1, op) and ask(op)[-1] == mavftp.ERR_FILE_NOT_FOUND
    for op in (1, 5, 7, 15):  # operations on a session
        assert ask(op)[-1] == mavftp.ERR_INVALID_SESSION
    assert ask(99)[-1] == mavftp.ERR_UNKNOWN_COMMAND
    assert ask(0)[2:4] == (mavftp.ACK, 0) and ask(2)[2] == mavftp.ACK
    seq, session, *_ = ask(4, seq=65535, session=9)
    assert (seq, session) == (0, 9)  # seq + 1, wrapping; the request's session
    assert (
        mavftp.answer(b"\x05\x00\x04")[2:7] == bytes((0, mavftp.NAK, 1, 0, 0))
        and mavftp.answer(b"")[12] == mavftp.ERR_INVALID_DATA_SIZE
    )


def test_fence_parameters_choose_what_the_breach_monitor_watches(model):
    seen: list[dict[str, float]] = []
    pt = ParamTable(model.cfg, model.params, lambda v: seen.append(dict(v)))
    assert pt.fence_limits() == (pytest.approx(3300.0), pytest.approx(18188.0), pytest.approx(24389.0, abs=1.0))
    assert (
        pt.set("FENCE_ALT_MAX", 20000.0) == (True, "")
        and pt["STN_ALT_MAX"] == 20000.0
        and seen[-1]["FENCE_ALT_MAX"] == 20000.0
    )
    assert pt.set("STN_ALT_MIN", 15000.0)[0] and pt["FENCE_ALT_MIN"] == 15000.0
    assert pt.set("FENCE_ALT_MIN", 21000.0)[0] is False  # above the ceiling: refused
    assert pt.set("FENCE_TYPE", float(FENCE_CIRCLE_BIT | FENCE_ALT_MIN_BIT))[0]  # no ceiling
    assert pt.fence_limits() == (pytest.approx(3300.0), 15000.0, math.inf)
    assert pt.set("FENCE_TYPE", float(FENCE_ALT_MAX_BIT))[0]  # the ceiling only
    assert pt.fence_limits() == (math.inf, -math.inf, 20000.0)
    assert pt.set("FENCE_ENABLE", 0.0)[0] and pt.fence_limits() == (math.inf, -math.inf, math.inf)
    assert pt.set("FENCE_TYPE", 4.0)[0] is False and pt.set("FENCE_ENABLE", 2.0)[0] is False


def test_fence_centre_tolerance():
    c = (350853000, -1066056000)
    ok = Item(
        0, hale.MAV_FRAME_GLOBAL, hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, (3300.0, 0, 0, 0), c[0] + 8, c[1] - 10, 0.0
    )
    assert check_fence_item(ok, c) == hale.MAV_MISSION_ACCEPTED  # < 1 m
    north = ok.__class__(**{**ok.__dict__, "x": c[0] + 100})  # 1.1 m north
    east = ok.__class__(**{**ok.__dict__, "y": c[1] + 200})  # 1.8 m east
    local = ok.__class__(**{**ok.__dict__, "frame": hale.MAV_FRAME_LOCAL_NED})
    assert check_fence_item(north, c) == hale.MAV_MISSION_INVALID_PARAM5_X
    assert check_fence_item(east, c) == hale.MAV_MISSION_INVALID_PARAM6_Y
    assert check_fence_item(local, c) == hale.MAV_MISSION_UNSUPPORTED_FRAME


def test_uploads_refused_with_the_right_reason_and_a_fence_circle_accepted(harness, model):
    h = harness(Clock.paced(20.0))
    lat, lon = _centre_e7(model)
    gi = hale.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    # a waypoint mission: the vehicle asks for item 0 and refuses it
    req = _upload_first(h, MISSION, 2)
    assert (
        req.get_type() == "MISSION_REQUEST_INT"
        and req.seq == 0
        and (req.target_system, req.target_component) == (255, 190)
    )
    _item(h, MISSION, hale.MAV_CMD_NAV_WAYPOINT, gi, 0.0, lat, lon)
    assert h.wait(_is("MISSION_ACK", mission_type=MISSION)).type == hale.MAV_MISSION_UNSUPPORTED
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "refused" in m.text)
    assert _upload_first(h, MISSION, 1).get_type() == "MISSION_REQUEST_INT"
    _item(h, MISSION, hale.MAV_CMD_NAV_WAYPOINT, hale.MAV_FRAME_LOCAL_NED, 0.0, 0, 0)
    assert h.wait(_is("MISSION_ACK", mission_type=MISSION)).type == hale.MAV_MISSION_UNSUPPORTED_FRAME
    assert _upload_first(h, RALLY, 1).get_type() == "MISSION_REQUEST_INT"
    _item(h, RALLY, hale.MAV_CMD_NAV_RALLY_POINT, gi, 0.0, lat, lon)
    assert h.wait(_is("MISSION_ACK", mission_type=RALLY)).type == hale.MAV_MISSION_UNSUPPORTED
    assert _upload_first(h, MISSION, 0).type == hale.MAV_MISSION_ACCEPTED  # empty: the same as now
    # fences: too many items, none, a polygon, a moved centre, a radius out of range
    assert _upload_first(h, FENCE, 2).type == hale.MAV_MISSION_NO_SPACE
    assert _upload_first(h, FENCE, 0).type == hale.MAV_MISSION_DENIED
    for cmd, frame, p1, x, y, want in (
        (
            hale.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            hale.MAV_FRAME_GLOBAL,
            4.0,
            lat,
            lon,
            hale.MAV_MISSION_UNSUPPORTED,
        ),
        (
            hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            hale.MAV_FRAME_GLOBAL,
            4000.0,
            lat + 1000,
            lon,
            hale.MAV_MISSION_INVALID_PARAM5_X,
        ),
        (
            hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            hale.MAV_FRAME_GLOBAL,
            4000.0,
            lat,
            lon - 1000,
            hale.MAV_MISSION_INVALID_PARAM6_Y,
        ),
        (
            hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            hale.MAV_FRAME_GLOBAL,
            5.0,
            lat,
            lon,
            hale.MAV_MISSION_INVALID_PARAM1,
        ),
        (
            hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            hale.MAV_FRAME_GLOBAL,
            float("nan"),
            lat,
            lon,
            hale.MAV_MISSION_INVALID_PARAM1,
        ),
    ):
        assert _upload_first(h, FENCE, 1).get_type() == "MISSION_REQUEST_INT"
        _item(h, FENCE, cmd, frame, p1, x, y)
        assert h.wait(_is("MISSION_ACK", mission_type=FENCE)).type == want
    assert _param(h, "STN_RADIUS") == pytest.approx(3300.0)  # nothing changed
    # an out-of-sequence item is dropped and the expected one asked for again; then accepted
    assert _upload_first(h, FENCE, 1).get_type() == "MISSION_REQUEST_INT"
    _item(h, FENCE, hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, hale.MAV_FRAME_GLOBAL, 4000.0, lat, lon, seq=3)
    assert h.wait(_is("MISSION_REQUEST_INT", mission_type=FENCE)).seq == 0
    _item(h, FENCE, hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, hale.MAV_FRAME_GLOBAL, 4000.0, lat, lon)
    assert h.wait(_is("MISSION_ACK", mission_type=FENCE)).type == hale.MAV_MISSION_ACCEPTED
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "station radius 4000 m" in m.text)
    assert _param(h, "STN_RADIUS") == _param(h, "FENCE_RADIUS") == 4000.0  # live: the breach monitor's radius
    assert _download(h, FENCE)[0].param1 == 4000.0
    # the legacy MISSION_ITEM (degrees as floats) works the same
    assert _upload_first(h, FENCE, 1).get_type() == "MISSION_REQUEST_INT"
    s = model.params.site
    h.send(
        h.mav.mission_item_encode(
            1,
            1,
            0,
            hale.MAV_FRAME_GLOBAL,
            hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            0,
            1,
            3500.0,
            0,
            0,
            0,
            s.latitude_deg,
            s.longitude_deg,
            0.0,
            FENCE,
        )
    )
    assert h.wait(_is("MISSION_ACK", mission_type=FENCE)).type == hale.MAV_MISSION_ACCEPTED
    assert _param(h, "STN_RADIUS") == 3500.0
    # MISSION_CLEAR_ALL: mission and rally cleared (they are empty), the station stays
    for mt, want in (
        (MISSION, hale.MAV_MISSION_ACCEPTED),
        (RALLY, hale.MAV_MISSION_ACCEPTED),
        (FENCE, hale.MAV_MISSION_DENIED),
        (hale.MAV_MISSION_TYPE_ALL, hale.MAV_MISSION_DENIED),
    ):
        h.send(h.mav.mission_clear_all_encode(1, 1, mt))
        assert h.wait(_is("MISSION_ACK", mission_type=mt)).type == want
    assert h.v.stats.handler_errors == 0


def test_an_upload_from_a_vanished_ground_station_is_retried_then_cancelled(harness):
    wall = ManualClock()
    h = harness(Clock.lockstep(), wall=wall)  # vehicle time holds; only wall time moves
    assert _upload_first(h, FENCE, 1).seq == 0
    for _ in range(MAX_RETRIES):
        assert not [m for m in h.sync() if m.get_type() == "MISSION_REQUEST_INT"]  # no wall time passed: no resend
        wall.advance(ITEM_TIMEOUT_S + 0.01)
        assert h.wait(_is("MISSION_REQUEST_INT", mission_type=FENCE)).seq == 0  # asked again
    wall.advance(ITEM_TIMEOUT_S + 0.01)
    assert h.wait(_is("MISSION_ACK", mission_type=FENCE)).type == hale.MAV_MISSION_OPERATION_CANCELLED
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "cancelled" in m.text)
    assert h.v.service.missions.upload is None and h.v.service.missions.uploads_cancelled == 1
    # idle again: a new upload starts, and one from a second ground station meanwhile is denied
    assert _upload_first(h, FENCE, 1).get_type() == "MISSION_REQUEST_INT"
    with Link(f"udpout:127.0.0.1:{h.vlink.local_address[1]}", source_system=254, source_component=190) as other:
        other.send(other.mav.mission_count_encode(1, 1, 1, FENCE))
        h.wait(
            lambda m: m.get_type() == "MISSION_ACK" and m.type == hale.MAV_MISSION_DENIED
        )  # answered to where it came from
    assert h.v.service.missions.upload is not None  # ours goes on


def test_live_ardupilot_parameters_change_behaviour(harness, model):
    cfg = vehicle_config_from_dict({"failsafe": {"gcs_timeout": 5.0}, "telemetry": {"battery_status": 1.0}})
    h = harness(Clock.paced(1.0), cfg=cfg, wall=ManualClock())
    h.beat()
    # FS_LONG_TIMEOUT is FS_GCS_TMO (setting it echoes both), and sets the GCS-loss timeout
    h.send(h.mav.param_set_encode(1, 1, b"FS_LONG_TIMEOUT", 8.0, hale.MAV_PARAM_TYPE_REAL32))
    h.wait(_is("PARAM_VALUE", param_id="FS_LONG_TIMEOUT", param_value=8.0))
    h.wait(_is("PARAM_VALUE", param_id="FS_GCS_TMO", param_value=8.0))
    h.beat()
    st = h.fly(7.0)
    assert st.custom_mode == MODE_GUIDED and not st.flags & hale.HALE_STATE_FLAG_FAILSAFE
    # FS_GCS_ENABL 0: no GCS-loss failsafe however long the silence
    assert _set(h, "FS_GCS_ENABL", 0.0) == 0.0
    st = h.fly(20.0)
    assert st.custom_mode == MODE_GUIDED and not st.flags & hale.HALE_STATE_FLAG_FAILSAFE
    assert not [m for m in h.sync() if m.get_type() == "STATUSTEXT"]
    assert _set(h, "FS_GCS_ENABL", 1.0) == 1.0  # on again: 27 s of silence > 8 s: lost at once
    h.wait(lambda m: m.get_type() == "STATUSTEXT" and "heartbeat lost" in m.text)
    assert h.wait(_is("HEARTBEAT")).custom_mode == MODE_LOITER
    assert _set(h, "FS_GCS_ENABL", 0.5) == 1.0  # whole numbers only: refused, old value echoed
    assert _set(h, "FS_GCS_ENABL", 2.0) == 1.0  # ArduPlane's 2 (heartbeat and RC): refused
    # FENCE_RADIUS is STN_RADIUS: inside the LOITER circle (3000 m) it is breached
    assert _set(h, "FENCE_RADIUS", 2000.0) == 2000.0 and _param(h, "STN_RADIUS") == 2000.0
    st = h.fly(2.0)
    assert st.flags & hale.HALE_STATE_FLAG_RADIUS_BREACH

    def sys_status() -> Any:
        """The last SYS_STATUS (0.5 Hz) of the next 2 s of vehicle time."""
        h.vt += 2.0
        h.wall.advance(2.0 + 1e-7)
        msgs = h.gather(lambda ms: bool(ms) and ms[-1].get_type() == "HALE_STATE" and vtime(ms[-1]) >= h.vt - 1e-6)
        bs = [m for m in msgs if m.get_type() == "BATTERY_STATUS"][-1]
        ss = [m for m in msgs if m.get_type() == "SYS_STATUS"][-1]
        assert bs.battery_remaining == pytest.approx(ss.battery_remaining, abs=1.0)  # the same monitor
        return ss, msgs[-1]

    ss, _ = sys_status()
    assert (
        ss.onboard_control_sensors_enabled & GEOFENCE and not ss.onboard_control_sensors_health & GEOFENCE
    )  # breached
    # FENCE_TYPE without the circle bit (alt max + alt min): not monitored, healthy
    assert _set(h, "FENCE_TYPE", 9.0) == 9.0
    st = h.fly(2.0)
    assert not st.flags & hale.HALE_STATE_FLAG_RADIUS_BREACH
    ss, _ = sys_status()
    assert ss.onboard_control_sensors_health & GEOFENCE
    assert _set(h, "FENCE_TYPE", 15.0) == 9.0  # polygons (bit 4): refused
    # FENCE_ENABLE 0: the fence is not enabled (present still)
    assert _set(h, "FENCE_TYPE", 11.0) == 11.0 and _set(h, "FENCE_ENABLE", 0.0) == 0.0
    st = h.fly(2.0)
    assert not st.flags & hale.HALE_STATE_FLAG_RADIUS_BREACH and st.radius_breaches == 1  # no new breach counted
    ss, _ = sys_status()
    assert ss.onboard_control_sensors_present & GEOFENCE and not ss.onboard_control_sensors_enabled & GEOFENCE
    # BATT_CAPACITY: the battery monitor's capacity (remaining %), not the physics
    ss, st = sys_status()
    e = st.E_batt
    cap = _param(h, "BATT_CAPACITY")
    assert ss.battery_remaining == pytest.approx(100.0 * e / (cap * joules_per_mah()), abs=1.0)
    assert _set(h, "BATT_CAPACITY", float(round(cap / 2))) == round(cap / 2)
    ss2, st = sys_status()
    assert ss2.battery_remaining == pytest.approx(2 * ss.battery_remaining, abs=2.0)
    assert st.E_batt == pytest.approx(e, rel=0.01)  # the battery itself did not change


def test_gcs_heartbeat_at_speedup_30_is_not_lost_the_timeout_counts_wall_time(harness):
    """FS_GCS_TMO (10 s) counts vehicle and wall time: a 1 Hz (wall) ground station at 30x
    (30 vehicle seconds between heartbeats) is never lost; silence is lost once 10 vehicle
    seconds *and* 10 wall seconds passed."""
    wall = ManualClock()
    h = harness(Clock.paced(30.0), wall=wall)
    h.beat()
    for _ in range(10):  # 10 wall seconds, 300 vehicle seconds, a heartbeat every wall second
        st = h.fly(30.0)
        h.beat()
    assert st.custom_mode == MODE_GUIDED and not st.flags & hale.HALE_STATE_FLAG_FAILSAFE
    assert not [m for m in h.sync() if m.get_type() == "STATUSTEXT" and "lost" in m.text]
    msgs = _fly(h, 30.0 * 9.5)  # 9.5 wall s (285 vehicle s) of silence: not lost yet
    assert (
        not _lost(msgs) and msgs[-1].custom_mode == MODE_GUIDED and not msgs[-1].flags & hale.HALE_STATE_FLAG_FAILSAFE
    )
    msgs = _fly(h, 30.0 * 1.0)  # 10.5 wall s: lost
    assert _lost(msgs) and msgs[-1].custom_mode == MODE_LOITER and msgs[-1].flags & hale.HALE_STATE_FLAG_FAILSAFE


def test_gcs_heartbeat_in_slow_motion_needs_the_vehicle_time_too(harness):
    wall = ManualClock()
    cfg = vehicle_config_from_dict({"failsafe": {"gcs_timeout": 5.0}})
    h = harness(Clock.paced(0.5), cfg=cfg, wall=wall)
    h.beat()
    msgs = _fly(h, 4.0)  # 8 wall seconds, 4 vehicle seconds: not lost
    assert not _lost(msgs + h.sync()) and not msgs[-1].flags & hale.HALE_STATE_FLAG_FAILSAFE
    msgs = _fly(h, 2.0)  # 6 vehicle seconds: lost
    assert _lost(msgs + h.sync())


def test_position_target_is_where_the_plan_is_heading(harness, model):
    h = harness(Clock.paced(20.0))
    # before a plan: the centre of the waiting circle, at its altitude (position only)
    assert (
        h.command(hale.MAV_CMD_REQUEST_MESSAGE, hale.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT).result
        == hale.MAV_RESULT_ACCEPTED
    )
    pt = h.wait(_is("POSITION_TARGET_GLOBAL_INT"))
    assert (pt.lat_int, pt.lon_int) == _centre_e7(model) and pt.coordinate_frame == hale.MAV_FRAME_GLOBAL_INT
    assert pt.type_mask & hale.POSITION_TARGET_TYPEMASK_VX_IGNORE
    now = vtime(h.state())
    plan = plan_from(model, 1, now, h.t_start)
    assert h.upload(plan).result == PlanResult.ACCEPTED
    h.wait(lambda m: m.get_type() == "HALE_STATE" and m.active_plan_id == 1)
    pts = [
        m
        for m in h.gather(lambda ms: sum(m.get_type() == "POSITION_TARGET_GLOBAL_INT" for m in ms) == 2)
        if m.get_type() == "POSITION_TARGET_GLOBAL_INT"
    ]
    pt = pts[-1]  # streamed at SR_POS_TARGET
    assert not pt.type_mask & hale.POSITION_TARGET_TYPEMASK_VX_IGNORE
    t = h.t_start + pt.time_boot_ms / 1000.0
    ref = plan.references(np.array([t]))[:, 0]
    lat, lon = ne_to_latlon(model.params.site.latitude_deg, model.params.site.longitude_deg, ref[0], ref[1])
    assert pt.lat_int == pytest.approx(float(lat) * 1e7, abs=2) and pt.lon_int == pytest.approx(float(lon) * 1e7, abs=2)
    assert pt.alt == pytest.approx(ref[2], abs=0.01) and math.hypot(pt.vx, pt.vy) == pytest.approx(ref[3], rel=1e-3)
    assert pt.yaw == pytest.approx(math.atan2(math.sin(ref[5]), math.cos(ref[5])), abs=1e-4)
