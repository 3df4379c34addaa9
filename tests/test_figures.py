"""The operator's figures: the forecast (battery in MJ and in % of each variant's own capacity,
the nominal case always drawn, the shortfall shown, events marked with labels that do not
overlap, local and UTC clocks) and the sweep's feasibility calendar (months, one colour
scale, perpetual / survives legend, per-row counts printed as results.csv has them)."""

from __future__ import annotations

import datetime as dt
import json
import re
from pathlib import Path

import matplotlib.dates as mdates
import numpy as np
import pytest
from helpers import run_once

from gcs_planner.cli import main
from gcs_planner.forecast.figure import _clock, draw_forecast, event_labels, forecast_figure
from gcs_planner.forecast.model import forecast
from sitl_aircraft.mission import SEASONS, Station, dawn_utc
from sitl_aircraft.params import apply_overrides, load_params
from sitl_aircraft.trim import initial_state

P = load_params()
T0 = dawn_utc(SEASONS["winter"], P.site)
VARIANTS = [{}, {"battery.specific_energy_Wh_per_kg": 100}, {"battery.specific_energy_Wh_per_kg": 300}]


def _forecasts() -> list:
    out = []
    for over in VARIANTS:
        p = apply_overrides(P, over)
        f = forecast(p, Station.of(p), T0, initial_state(p), planner="state-machine", hours=24.0)
        f.overrides = over
        f.label = ", ".join(f"{k}={v}" for k, v in over.items()) or "as configured"
        out.append(f)
    return out


@pytest.fixture(scope="session")  # not torn down when the run's order interleaves modules
def drawn() -> tuple[list, object]:
    fcs = _forecasts()
    return fcs, draw_forecast(fcs, "test")


def _axes(fig) -> tuple:
    main_axes = [a for a in fig.axes if a.get_label() != "<colorbar>" and a.get_ylabel()]
    by = {a.get_ylabel(): a for a in main_axes}
    ax_e = next(a for k, a in by.items() if "MJ" in k)
    ax_s = next(a for k, a in by.items() if "%" in k)
    return ax_e, ax_s


def test_the_cases_differ_as_the_figure_needs(drawn) -> None:
    fcs, _ = drawn  # the forecasts drawn (the module's: drawing reads them, it does not change them)
    caps = [f.capacity for f in fcs]
    assert len(set(caps)) == 3  # three packs
    low = fcs[1].summary()
    assert not low["survives"] and low["t_empty_utc"] is not None and fcs[1].E.min() < -10e6  # runs empty, a shortfall


def test_axes_in_MJ_and_per_variant_state_of_charge(drawn) -> None:
    fcs, fig = drawn
    ax_e, ax_s = _axes(fig)
    assert "MJ" in ax_e.get_ylabel() and "%" in ax_s.get_ylabel()
    for f in fcs:
        e_line = next(ln for ln in ax_e.lines if ln.get_gid() == f"E:{f.label}")
        soc = next(ln for ln in ax_s.lines if ln.get_gid() == f"soc:{f.label}")
        assert e_line.get_ydata()[0] == pytest.approx(f.E[0] / 1e6)
        # the state of charge of each variant is its energy over ITS capacity
        assert soc.get_ydata()[0] == pytest.approx(100.0 * f.E[0] / f.capacity)
        assert np.allclose(soc.get_ydata(), 100.0 * f.E / f.capacity)
        assert soc.get_xdata()[0] == pytest.approx(_clock(f.t[0], f.utc_offset_h)[0])
    nominal = fcs[0].capacity
    assert 100.0 * fcs[2].E[0] / nominal != pytest.approx(
        100.0 * fcs[2].E[0] / fcs[2].capacity
    )  # the old axis would differ
    # the full battery of each variant reads 100 % on its own line
    for f in fcs:
        soc = next(ln for ln in ax_s.lines if ln.get_gid() == f"soc:{f.label}")
        assert max(soc.get_ydata()) == pytest.approx(100.0, abs=0.01)


def test_legend_has_the_nominal_case_and_the_shortfall(drawn) -> None:
    fcs, fig = drawn
    texts = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    assert any(t.startswith("as configured") and "survives" in t for t in texts)
    assert any(t.startswith("battery.specific_energy_Wh_per_kg=100") and "DOES NOT SURVIVE" in t for t in texts)
    assert any("energy missing" in t for t in texts)
    assert {"night", "sunset", "sunrise", "lowest", "full", "empty"} <= set(texts)


def test_events_are_marked_and_labelled_consistently_with_the_summary(drawn) -> None:
    fcs, fig = drawn
    ax_e, _ = _axes(fig)
    labels = {t.get_gid(): t for t in event_labels(fig)}
    markers = {ln.get_gid(): ln for ln in ax_e.lines if (ln.get_gid() or "").startswith("marker:")}
    off = fcs[0].utc_offset_h
    for f in fcs:
        s = f.summary()
        assert f"event:lowest:{f.label}" in labels and f"marker:lowest:{f.label}" in markers
        k = int(np.argmin(f.E))
        assert markers[f"marker:lowest:{f.label}"].get_ydata()[0] == pytest.approx(f.E[k] / 1e6)
        text = labels[f"event:lowest:{f.label}"].get_text()
        if s["survives"]:
            assert f"{s['E_min_MJ']:.1f} MJ" in text
        else:  # the summary's E_min is 0 (empty); the label says what is missing, as the margin does
            assert s["E_min_MJ"] == 0.0 and "empty" in text and f"{-s['margin_MJ']:.1f} MJ missing" in text
        assert (f"event:full:{f.label}" in labels) == (s["t_full_utc"] is not None)
        assert (f"event:empty:{f.label}" in labels) == (s["t_empty_utc"] is not None)
    empty = markers[f"marker:empty:{fcs[1].label}"]
    t_empty = (
        dt.datetime.strptime(fcs[1].summary()["t_empty_utc"], "%Y-%m-%dT%H:%M:%SZ")
        .replace(tzinfo=dt.timezone.utc)
        .timestamp()
    )
    assert empty.get_xdata()[0] == pytest.approx(_clock(t_empty, off)[0]) and empty.get_ydata()[0] == 0.0
    assert "event:sunset:" in labels and "event:sunrise:" in labels and "event:missing:" in labels
    sunset = dt.datetime.strptime(fcs[0].summary()["t_sunset_utc"], "%Y-%m-%dT%H:%M:%SZ")
    local = (sunset + dt.timedelta(hours=off)).strftime("%H:%M")
    assert labels["event:sunset:"].get_text() == f"sunset {local}"


def test_labels_do_not_overlap(drawn) -> None:
    _, fig = drawn
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    anns = event_labels(fig)
    assert len(anns) >= 10
    boxes = [(a.get_gid(), a.get_window_extent(r)) for a in anns]
    for i, (na, a) in enumerate(boxes):
        assert anns[i].get_visible() and anns[i]._check_xy(r), na  # drawn (not dropped as off its axes)
        ax_box = anns[i].axes.get_window_extent(r)  # inside its panel
        assert ax_box.x0 - 1 <= a.x0 and a.x1 <= ax_box.x1 + 1 and ax_box.y0 - 1 <= a.y0 and a.y1 <= ax_box.y1 + 1, na
        for nb, b in boxes[i + 1 :]:
            assert not a.overlaps(b), (na, nb)


def test_local_and_utc_clocks(drawn) -> None:
    fcs, fig = drawn
    fig.canvas.draw()
    ax_e, _ = _axes(fig)
    off = fcs[0].utc_offset_h
    assert off != 0
    bottom = fig.axes[2]
    assert "local" in bottom.get_xlabel() and f"UTC{off:+g}".replace("+-", "-") in bottom.get_xlabel().replace(" h", "")
    utc = next(a for a in ax_e.child_axes if a.get_gid() == "utc")
    assert utc.get_xlabel() == "UTC"
    ticks, texts = utc.get_xticks(), [t.get_text() for t in utc.get_xticklabels()]
    shown = [(u, s) for u, s in zip(ticks, texts) if s]
    assert len(shown) >= 4
    for u, s in shown:
        px = utc.transData.transform((u, 0.0))[0]
        local = ax_e.transData.inverted().transform((px, 0.0))[0]
        assert local - u == pytest.approx(off / 24.0, abs=1e-6)  # the same instant, off hours apart
        assert s == mdates.num2date(u).strftime("%H:%M\n%d %b")


@pytest.mark.slow  # about 2.5 s
def test_forecast_figure_writes_a_png(tmp_path: Path) -> None:
    path = forecast_figure(_forecasts()[:2], tmp_path / "f" / "fc.png", "two")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 30_000


def test_cli_keeps_the_nominal_case_first(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert (
        main(
            [
                "forecast",
                "--season",
                "winter",
                "--set",
                "battery.specific_energy_Wh_per_kg=200",
                "--out",
                str(tmp_path),
                "--json",
            ]
        )
        == 0
    )
    s = json.loads(capsys.readouterr().out)
    assert s["label"] == "as configured" and s["set"] == {} and s["survives"]
    assert [v["set"] for v in s["variants"]] == [{}, {"battery.specific_energy_Wh_per_kg": 200}]
    assert not s["variants"][1]["survives"] and Path(s["figure"]).is_file()


# -- the feasibility calendar ---------------------------------------------------------------------

CAL_SPEC = """[sweep]
mode = "model"
planner = "state-machine"
date = {from = "2026-01-01", to = "2026-12-31", step_days = 31}
latitude_deg = [-30.0, 0.0, 70.0]
"battery.specific_energy_Wh_per_kg" = [250, 300]
"""
KEY = "battery.specific_energy_Wh_per_kg"


@pytest.fixture(scope="module")
def calendar_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    def sweep(d: Path) -> list[str]:
        (d / "cal.toml").write_text(CAL_SPEC)
        import contextlib
        import io

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
            assert main(["sweep", str(d / "cal.toml"), "--out", str(d / "out"), "--workers", "1"]) == 0
        return [str(d / "out"), buf.getvalue()]

    out, printed = run_once(tmp_path_factory, "calendar-sweep", sweep)  # read only
    return Path(out), printed


def _csv_rows(out: Path) -> list[dict]:
    import pandas as pd

    df = pd.read_csv(out / "results.csv")
    return [
        {k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in r.items()} for r in df.to_dict("records")
    ]


@pytest.mark.slow
def test_printed_counts_per_row_match_results_csv(calendar_run) -> None:
    out, printed = calendar_run
    import pandas as pd

    df = pd.read_csv(out / "results.csv")
    assert len(df) == 12 * 3 * 2 and (df["status"] != "ok").any()  # 70 deg has polar days and nights
    got = {}
    panel = None
    for line in printed.splitlines():
        m = re.match(r"\s+calendar battery\.specific_energy_Wh_per_kg (\d+):", line)
        if m:
            panel = int(m.group(1))
        m = re.match(r"\s+lat\s+([+-][\d.]+) deg: survives\s+(\d+) / (\d+), perpetual\s+(\d+) / (\d+)", line)
        if m:
            got[(panel, float(m.group(1)))] = (int(m.group(2)), int(m.group(4)), int(m.group(3)))
    assert len(got) == 6
    for (panel, lat), (surv, perp, days) in got.items():
        g = df[(df[KEY] == panel) & (df["latitude_deg"] == lat)]
        ok = g["status"] == "ok"
        assert days == len(g) == 12
        assert surv == int((ok & (g["survives"] == True)).sum())  # noqa: E712
        assert perp == int((ok & (g["E_gain_MJ"] >= 0)).sum())
    # the complaint: the equator at 250 Wh/kg survives every night but is never perpetual
    assert got[(250, 0.0)][:2] == (12, 0)
    assert got[(300, 0.0)][1] > 0


@pytest.mark.slow  # the module's calendar sweep (about 4 s)
def test_calendar_months_one_colour_scale_and_legend(calendar_run) -> None:
    from gcs_planner.sweep.figures import (
        FAILS_LABEL,
        PERPETUAL_LABEL,
        SURVIVES_LABEL,
        _split,
        calendar_cmap,
        calendar_counts,
        calendar_norm,
        draw_calendar,
    )

    out, _ = calendar_run
    assert (out / "calendar.png").is_file() and not (out / "calendar-2.png").exists()  # one figure, both panels
    rows = _csv_rows(out)
    panels = _split(rows, ["date", "latitude_deg", KEY], ["date", "latitude_deg"])
    fig = draw_calendar(panels, "test")
    fig.canvas.draw()
    meshes = [c for ax in fig.axes for c in ax.collections if c.get_gid() == "calendar-mesh"]
    assert len(meshes) == 2
    assert len({(m.norm.vmin, m.norm.vmax) for m in meshes}) == 1  # one colour scale
    ok_gain = [r["E_gain_MJ"] for r in rows if r["status"] == "ok"]
    assert (meshes[0].norm.vmin, meshes[0].norm.vmax) == pytest.approx((min(ok_gain), max(ok_gain)))  # all panels' rows
    assert meshes[0].norm(0.0) == 0.5
    assert sum(a.get_label() == "<colorbar>" for a in fig.axes) == 1
    panel_axes = [a for a in fig.axes if any(c.get_gid() == "calendar-mesh" for c in a.collections)]
    for ax in panel_axes:
        assert [t.get_text() for t in ax.get_xticklabels()] == [
            dt.date(2026, m, 1).strftime("%b") for m in range(1, 13)
        ]
    texts = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    assert texts[:3] == [PERPETUAL_LABEL, SURVIVES_LABEL, FAILS_LABEL] and "failed (no dawn)" in texts
    # green exactly where perpetual: the colour changes hue at E_gain = 0
    cmap, norm = calendar_cmap(), calendar_norm(rows)
    for r in rows:
        if r["status"] == "ok":
            red, green = cmap(norm(r["E_gain_MJ"]))[:2]
            assert (green > red) == (r["E_gain_MJ"] >= 0.0), r
    # the right-hand counts of each row are the counts of the rows
    for ax, (label, g) in zip(panel_axes, panels):
        twin = next(a for a in fig.axes if a.get_gid() == "counts" and a.bbox.bounds == ax.bbox.bounds)
        want = [f"{c['survives']} | {c['perpetual']}" for c in calendar_counts(g)]
        assert [t.get_text() for t in twin.get_yticklabels()] == want
    # the perpetual cells are outlined (a line collection) in the 300 Wh/kg panel
    p300 = panel_axes[[lab[KEY] for lab, _ in panels].index(300)]
    assert any(type(c).__name__ == "LineCollection" for c in p300.collections)
