"""The night forecast on the MAVLink link, the way stock ground stations show it
(docs/gcs_compat.md, "The night forecast"): the ground station uplinks each forecast as three
NAMED_VALUE_FLOATs (NIGHT_MJ, T_EMPTY_H, NIGHT_OK); the vehicle checks them and shows them to
every ground station on its link (NAMED_VALUE_FLOAT again, BATTERY_STATUS time_remaining, a
STATUSTEXT when the night stops or starts again being survivable).

The vehicle's side runs in a thread of the test (tests/test_sitl_vehicle.py's harness); the
whole path runs in short rehearsals (the real ground station, vehicle subprocess and
recording), read back from the recording's raw MAVLink channels."""

from __future__ import annotations

import datetime as dt
import json
import math
import pathlib
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from helpers import free_udp_port
from test_sitl_vehicle import harness, model  # noqa: F401 (the vehicle tests' fixtures)

from gcs_planner.log.reader import open_recording
from sitl_aircraft.dialect import hale
from sitl_aircraft.link import Link
from sitl_aircraft.vehicle import Clock, ManualClock
from sitl_aircraft.vehicle.telemetry import FORECAST_NAMES, FORECAST_RESEND_S


def _fly(h: Any, seconds: float) -> list[Any]:
    """Advance the manual wall clock by ``seconds`` of vehicle time: every message up to the
    HALE_STATE of the instant reached (the last one)."""
    h.vt += seconds
    h.wall.advance(seconds / h.clock.speedup + 1e-7)
    return h.gather(
        lambda ms: bool(ms) and ms[-1].get_type() == "HALE_STATE" and ms[-1].time_unix_us / 1e6 >= h.vt - 1e-6,
        timeout=5.0 + seconds / 100.0,
    )


def _boot_ms(h: Any) -> int:
    """The vehicle's boot time now (a HALE_STATE of the instant), ms."""
    return int(_fly(h, 1.0)[-1].time_boot_ms)


def _send(
    h: Any,
    boot_ms: int,
    margin_mj: float,
    t_empty_h: float,
    ok: float,
    names: tuple[str, ...] = FORECAST_NAMES,
    link: Link | None = None,
) -> None:
    values = dict(zip(FORECAST_NAMES, (margin_mj, t_empty_h, ok)))
    mav = (link or h.gcs).mav
    for name in names:
        (link or h.gcs).send(mav.named_value_float_encode(boot_ms & 0xFFFFFFFF, name.encode(), values[name]))


def _shown(msgs: list[Any]) -> dict[str, Any]:
    """The vehicle's forecast NAMED_VALUE_FLOATs among ``msgs``, the last of each name."""
    return {m.name: m for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT" and m.name in FORECAST_NAMES}


def _texts(msgs: list[Any]) -> list[Any]:
    return [m for m in msgs if m.get_type() == "STATUSTEXT" and m.text.startswith("Night forecast")]


def _battery(h: Any) -> tuple[Any, float]:
    """The last BATTERY_STATUS within the next 6 s of vehicle time, and the boot time [s] then."""
    msgs = _fly(h, 6.0)
    return [m for m in msgs if m.get_type() == "BATTERY_STATUS"][-1], msgs[-1].time_boot_ms / 1000.0


#: The age at which the vehicle lets a forecast go, shortened for the tests [s of vehicle time].
MAX_AGE_S = 120.0


@pytest.fixture
def vehicle(harness, monkeypatch):  # noqa: F811 (the harness fixture)
    import sitl_aircraft.vehicle.service as service
    import sitl_aircraft.vehicle.telemetry as telemetry

    assert service.FORECAST_MAX_AGE_S == telemetry.FORECAST_MAX_AGE_S == 3600.0
    monkeypatch.setattr(service, "FORECAST_MAX_AGE_S", MAX_AGE_S)
    monkeypatch.setattr(telemetry, "FORECAST_MAX_AGE_S", MAX_AGE_S)
    h = harness(Clock.paced(10.0), wall=ManualClock())
    h.beat()  # the test's link heartbeats as a ground station
    _fly(h, 10.0)
    return h


def test_a_forecast_is_shown_as_named_values_battery_time_and_texts(vehicle) -> None:
    h = vehicle
    boot = _boot_ms(h)
    _send(h, boot, 20.25, -1.0, 1.0)
    got = _shown(h.sync())
    assert set(got) == set(FORECAST_NAMES)
    assert (
        got["NIGHT_MJ"].value == pytest.approx(20.25)
        and got["T_EMPTY_H"].value == -1.0
        and got["NIGHT_OK"].value == 1.0
    )
    assert got["NIGHT_MJ"].time_boot_ms >= boot
    assert not _texts(h.sync())  # survivable from the start: nothing to warn about
    assert _battery(h)[0].time_remaining == 0  # the night is survivable: no time to empty
    # the night stops being survivable: a warning, the time to empty counting down
    boot = _boot_ms(h)
    _send(h, boot, -12.5, 5.0, 0.0)
    msgs = h.sync()
    (warn,) = _texts(msgs)
    assert warn.severity == hale.MAV_SEVERITY_WARNING and "short 12.5 MJ" in warn.text and "empty in 5.0 h" in warn.text
    got = _shown(msgs)
    assert got["NIGHT_MJ"].value == pytest.approx(-12.5) and got["NIGHT_OK"].value == 0.0
    assert got["T_EMPTY_H"].value == pytest.approx(5.0 - (got["T_EMPTY_H"].time_boot_ms - boot) / 3.6e6, abs=1e-5)
    b, t_now = _battery(h)
    assert abs(b.time_remaining - (boot / 1000.0 + 5 * 3600.0 - t_now)) <= 6.0  # stamped up to one stream period before
    # still not survivable: no second warning; the values again every FORECAST_RESEND_S
    _send(h, _boot_ms(h), -11.0, 4.9, 0.0)
    assert not _texts(h.sync())
    resent = _shown(_fly(h, FORECAST_RESEND_S + 1.0))
    assert resent["NIGHT_MJ"].value == pytest.approx(-11.0) and resent["T_EMPTY_H"].value < 4.9
    # survivable again: a notice
    _send(h, _boot_ms(h), 3.0, -1.0, 1.0)
    (notice,) = _texts(h.sync())
    assert notice.severity == hale.MAV_SEVERITY_NOTICE and "lasts again" in notice.text
    assert h.v.stats.forecasts_taken == 4 and h.v.stats.forecast_dropped == 0


@pytest.mark.parametrize(
    "case",
    [
        "nan",
        "inf",
        "margin-out-of-range",
        "t-empty-negative",
        "t-empty-too-far",
        "ok-not-0-or-1",
        "stamped-ahead",
        "stale",
        "inconsistent",
        "partial",
        "not-a-ground-station",
    ],
)
def test_bad_forecast_values_are_dropped_never_fatal(vehicle, case: str) -> None:
    h = vehicle
    if case == "stale":
        _fly(h, MAX_AGE_S + 10.0)
        h.beat()
    boot = _boot_ms(h)
    _send(h, boot, 10.0, -1.0, 1.0)
    assert len(_shown(h.sync())) == 3  # a forecast held
    boot = _boot_ms(h)
    stranger = None
    if case == "nan":
        _send(h, boot, math.nan, 5.0, 0.0)
    elif case == "inf":
        _send(h, boot, -5.0, math.inf, 0.0)
    elif case == "margin-out-of-range":
        _send(h, boot, 200.0, -1.0, 1.0)  # the battery holds 172 MJ: no margin beyond it
    elif case == "t-empty-negative":
        _send(h, boot, -5.0, -3.0, 0.0)
    elif case == "t-empty-too-far":
        _send(h, boot, -5.0, 1e6, 0.0)
    elif case == "ok-not-0-or-1":
        _send(h, boot, -5.0, 5.0, 0.5)
    elif case == "stamped-ahead":
        _send(h, boot + 60_000, -5.0, 5.0, 0.0)
    elif case == "stale":
        _send(h, boot - int(MAX_AGE_S * 1000) - 5_000, -5.0, 5.0, 0.0)
    elif case == "inconsistent":
        _send(h, boot, -5.0, 5.0, 1.0)  # survivable, yet empty
    elif case == "partial":
        _send(h, boot, -5.0, 5.0, 0.0, names=("NIGHT_MJ", "NIGHT_OK"))
    elif case == "not-a-ground-station":
        stranger = Link(f"udpout:127.0.0.1:{h.vlink.local_address[1]}", source_system=42, source_component=1)
        stranger.send(stranger.mav.heartbeat_encode(hale.MAV_TYPE_FIXED_WING, hale.MAV_AUTOPILOT_GENERIC, 0, 0, 0))
        _send(h, boot, -5.0, 5.0, 0.0, link=stranger)
    msgs = h.sync()
    if stranger is not None:
        stranger.close()
    assert not _shown(msgs) and not _texts(msgs)  # nothing taken: no values, no warning
    held = _shown(_fly(h, FORECAST_RESEND_S + 1.0))
    assert held["NIGHT_MJ"].value == pytest.approx(10.0) and held["NIGHT_OK"].value == 1.0  # the one held stays
    assert h.v.stats.forecasts_taken == 1
    assert h.v.stats.forecast_dropped >= (0 if case == "partial" else 1)
    assert h.error is None and h.thread.is_alive()


def test_an_older_forecast_does_not_replace_a_newer_and_a_stale_one_goes(vehicle) -> None:
    h = vehicle
    boot = _boot_ms(h)
    _send(h, boot, 8.0, -1.0, 1.0)
    h.sync()
    _send(h, boot - 1000, -5.0, 5.0, 0.0)  # a replay of something older
    assert not _shown(h.sync()) and h.v.stats.forecast_dropped >= 1
    _fly(h, MAX_AGE_S + 10.0)  # the forecast held grows stale: its values are no longer sent
    msgs = _fly(h, FORECAST_RESEND_S + 1.0)
    assert not _shown(msgs) and any(m.get_type() == "BATTERY_STATUS" for m in msgs)


def test_the_signed_link_drops_an_unsigned_forecast(harness) -> None:  # noqa: F811
    key = bytes(range(32))
    h = harness(Clock.paced(10.0), wall=ManualClock(), vkey=key, gkey=key)
    h.beat()
    boot = _boot_ms(h)
    forger = Link(
        f"udpout:127.0.0.1:{h.vlink.local_address[1]}", source_system=255, source_component=190
    )  # the GCS's ids, no key
    _send(h, boot, -5.0, 5.0, 0.0, link=forger)
    forger.close()
    assert not _shown(h.sync()) and h.vlink.stats.rx_unsigned >= 3
    _send(h, boot, 4.0, -1.0, 1.0)
    assert _shown(h.sync())["NIGHT_MJ"].value == pytest.approx(4.0)


# -- the ground station's side ----------------------------------------------------------------


def _hale_state(mav: Any, t_us: int, boot_ms: int) -> Any:
    return mav.hale_state_encode(
        t_us,
        boot_ms,
        0.0,
        -3000.0,
        18288.0,
        32.6,
        0.0,
        0.0,
        3e7,
        0,
        2863,
        -2863,
        0,
        0.5,
        74,
        0.068,
        0.036,
        74,
        0.068,
        0.036,
        15,
        0,
        0,
        0,
        0,
    )


def test_the_ground_station_uplinks_a_forecast_as_three_named_values() -> None:
    from gcs_planner.link import VehicleLink

    port = free_udp_port()
    t_us, boot_ms = 1482329710_000000, 7_250_000
    with VehicleLink(f"udpin:127.0.0.1:{port}") as link:
        veh = Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        try:
            assert not link.send_forecast(
                {"margin_MJ": 1.0, "survives": True, "t_empty_utc": None}
            )  # no state yet: nothing
            veh.send(veh.mav.heartbeat_encode(hale.MAV_TYPE_FIXED_WING, hale.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 15, 4))
            veh.send(_hale_state(veh.mav, t_us, boot_ms))
            link.wait_state(timeout_s=5)
            t_empty = dt.datetime.fromtimestamp(t_us / 1e6 + 5.5 * 3600, dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
            assert link.send_forecast({"margin_MJ": -12.25, "survives": False, "t_empty_utc": t_empty, "E_min_MJ": 0.0})
            assert link.send_forecast({"margin_MJ": 20.5, "survives": True, "t_empty_utc": None})
            for bad in (
                {"margin_MJ": math.nan, "survives": True, "t_empty_utc": None},
                {"margin_MJ": 1.0, "survives": "yes"},
                {"survives": True},
                {"margin_MJ": 1.0, "survives": False, "t_empty_utc": "not a time"},
            ):
                assert not link.send_forecast(bad)
            got: list[Any] = []
            end = 50
            while len(got) < 6 and end:
                got += [r.msg for r in veh.recv(timeout=0.1) if r.msg.get_type() == "NAMED_VALUE_FLOAT"]
                end -= 1
        finally:
            veh.close()
    assert [m.name for m in got] == list(FORECAST_NAMES) * 2 and {m.time_boot_ms for m in got} == {boot_ms}
    assert [m.value for m in got] == [-12.25, 5.5, 0.0, 20.5, -1.0, 1.0]


def test_the_loop_uplinks_each_forecast_it_polls(params, sun_tables) -> None:
    from gcs_planner.loop import PlannerLoop
    from gcs_planner.planners import BaselinePlanner

    class FakeLink:
        def __init__(self) -> None:
            self.sent: list[dict] = []
            self.events: list[tuple] = []

        def event(self, *a: Any, **k: Any) -> None:
            self.events.append(a)

        def send_forecast(self, summary: dict) -> bool:
            self.sent.append(summary)
            if len(self.sent) == 2:
                raise OSError("the socket is gone")  # a link that cannot send: the loop goes on
            return True

    class FakeForecaster:
        def due(self, t: float) -> bool:
            return False

        def poll(self, wait: bool = False) -> list[tuple[float, dict]]:
            import dataclasses

            from gcs_planner.log.topics import ForecastRecord

            blank = {"float": 0.0, "str": "", "bool": False, "int": 0}  # every field of the record, whatever it holds
            base = {f.name: blank.get(str(f.type).split(" ")[0], None) for f in dataclasses.fields(ForecastRecord)}
            return [
                (
                    1.0e9 + k,
                    {
                        **base,
                        "margin_MJ": m,
                        "survives": m > 0,
                        "t_empty_utc": None if m > 0 else "2001-09-10T01:00:00Z",
                        "t_min_utc": "2001-09-09T01:46:40Z",
                        "E_min_MJ": max(m, 0.0),
                    },
                )
                for k, m in enumerate((5.0, -3.0, 2.0))
            ]

    sun = sun_tables["winter"]
    link = FakeLink()
    loop = PlannerLoop(link, BaselinePlanner(params, "orbit", sun), params, sun)  # type: ignore[arg-type]
    loop.forecaster = FakeForecaster()  # type: ignore[assignment]
    loop._forecast(None)  # noqa: SLF001 (the polled forecasts' handling)
    assert [s["margin_MJ"] for s in link.sent] == pytest.approx([5.0, -3.0, 2.0])
    assert [s["survives"] for s in link.sent] == [True, False, True] and link.sent[1][
        "t_empty_utc"
    ] == "2001-09-10T01:00:00Z"
    assert [e[0] for e in link.events] == ["forecast", "forecast"]  # the warning and the recovery, as before


# -- the whole path: rehearsals -----------------------------------------------------------------


def _rehearse(out: pathlib.Path, *extra: str) -> dict[str, Any]:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs_planner.cli",
            "rehearse",
            "--planner",
            "orbit",
            "--hours",
            "0.4",
            "--speedup",
            "120",
            "--out",
            str(out),
            "--quiet",
            "--json",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def _frames(mcap: str, msgid: int) -> list[tuple[str, float, Any]]:
    """(direction, log time s, decoded message) of every recorded frame of ``msgid``."""
    mav = hale.MAVLink(None)
    out = []
    for m in open_recording(mcap).iter_messages(["/mavlink/uplink", "/mavlink/downlink"]):
        if json.loads(m.data)["msgid"] != msgid:
            continue
        for x in mav.parse_buffer(m.frame) or []:
            out.append((m.topic.rsplit("/", 1)[1], m.log_time_s, x))
    return out


def _unix(iso: str) -> float:
    return dt.datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()


def _check_run(summary: dict[str, Any]) -> tuple[list[dict], list[tuple[str, float, Any]], float]:
    """Every forecast of the run is uplinked as its three values; the vehicle shows them."""
    mcap = summary["mcap"]
    forecasts = [m.json() for m in open_recording(mcap).iter_messages(["/planner/forecast"])]
    assert forecasts
    values = _frames(mcap, hale.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)
    up = [(t, m) for d, t, m in values if d == "uplink"]
    assert [m.name for _, m in up] == list(FORECAST_NAMES) * len(forecasts)
    states = [m.json() for m in open_recording(mcap).iter_messages(["/telemetry/state"])]
    t_start = states[0]["t"] - states[0]["time_boot"]  # vehicle time at boot
    for k, fc in enumerate(forecasts):
        margin, t_empty_h, ok = (m for _, m in up[3 * k : 3 * k + 3])
        assert margin.value == np.float32(fc["margin_MJ"]) and ok.value == (1.0 if fc["survives"] else 0.0)
        anchor = t_start + margin.time_boot_ms / 1000.0
        if fc["t_empty_utc"] is None:
            assert t_empty_h.value == -1.0
        else:
            assert anchor + t_empty_h.value * 3600.0 == pytest.approx(_unix(fc["t_empty_utc"]), abs=0.05)
    down = [(t, m) for d, t, m in values if d == "downlink"]
    assert down, "the vehicle never showed a forecast"
    shown = {np.float32(m.value) for _, m in down if m.name == "NIGHT_MJ"}
    assert shown <= {np.float32(fc["margin_MJ"]) for fc in forecasts}
    return forecasts, down, t_start


@pytest.mark.slow
def test_a_rehearsal_uplinks_each_forecast_and_the_vehicle_shows_it(tmp_path: pathlib.Path) -> None:
    s = _rehearse(tmp_path)
    forecasts, down, _ = _check_run(s)
    assert all(fc["survives"] for fc in forecasts)
    assert {m.value for _, m in down if m.name == "NIGHT_OK"} == {1.0} and {
        m.value for _, m in down if m.name == "T_EMPTY_H"
    } == {-1.0}
    texts = [m.text for _, _, m in _frames(s["mcap"], hale.MAVLINK_MSG_ID_STATUSTEXT)]
    assert not [t for t in texts if t.startswith("Night forecast")]


@pytest.mark.slow
def test_a_weak_battery_warns_on_the_wire(tmp_path: pathlib.Path) -> None:
    aircraft = tmp_path / "weak.toml"
    aircraft.write_text('base = "martin2018"\n[battery]\nspecific_energy_Wh_per_kg = 100.0\n')
    s = _rehearse(tmp_path, "--aircraft", str(aircraft))
    forecasts, down, t_start = _check_run(s)
    assert not any(fc["survives"] for fc in forecasts) and all(fc["t_empty_utc"] for fc in forecasts)
    texts = [
        (t, m) for _, t, m in _frames(s["mcap"], hale.MAVLINK_MSG_ID_STATUSTEXT) if m.text.startswith("Night forecast")
    ]
    assert len(texts) == 1 and texts[0][1].severity == hale.MAV_SEVERITY_WARNING and "empty in" in texts[0][1].text
    assert {m.value for _, m in down if m.name == "NIGHT_OK"} == {0.0}
    # BATTERY_STATUS counts down to the forecast's empty battery once the vehicle holds it
    t_shown = min(t for t, m in down)
    batteries = [(t, m) for d, t, m in _frames(s["mcap"], hale.MAVLINK_MSG_ID_BATTERY_STATUS) if t > t_shown + 1.0]
    assert batteries
    empties = [_unix(fc["t_empty_utc"]) for fc in forecasts]
    for t, b in batteries:
        assert min(abs(t + b.time_remaining - e) for e in empties) <= 10.0, (t, b.time_remaining, empties)
