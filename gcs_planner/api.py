"""The public Python API of ``gcs_planner`` (``import gcs_planner``): recordings as tables or
pandas DataFrames, the minimum-power trim, the paper's baselines, rehearsals and forecasts.

Everything is in SI units (times UNIX s of the vehicle's simulated UTC clock, energies J,
angles rad) unless a name says otherwise.  The heavy libraries (CasADi, pandas, pvlib,
matplotlib) are imported by the call that needs them, not by ``import gcs_planner``.

    import gcs_planner as gp

    summary = gp.run_rehearsal(planner="orbit", hours=0.5, out_dir="logs")   # the SITL in the loop
    frames = gp.dataframes(summary["mcap"])         # {"states", "solves", "plans", "events"}
    frames["states"]["soc"].resample("10min").mean()
"""

from __future__ import annotations

import math
import pathlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from gcs_planner.forecast.model import Forecast
    from gcs_planner.log.flight import Flight
    from gcs_planner.planners.baselines import BaselineResult
    from sitl_aircraft.trim import Trim

__all__ = ["baseline", "dataframes", "forecast_from", "load", "run_rehearsal", "trim"]


def load(path: str | pathlib.Path) -> Flight:
    """A recording (``.mcap``, complete or truncated) decoded into numpy tables:
    :class:`gcs_planner.log.flight.Flight` (``states`` field -> array, ``plans``, ``solves``,
    ``events``, the recorded aircraft in ``vehicle`` and ``recorded``).

    Raises:
        gcs_planner.log.flight.FlightError: the file is missing, not MCAP, or has no states.
    """
    from gcs_planner.log.flight import load_flight

    return load_flight(path)


def _indexed(df: pd.DataFrame, t: Any, units: dict[str, str]) -> pd.DataFrame:
    import pandas as pd

    df.index = pd.DatetimeIndex(pd.to_datetime(t, unit="s", utc=True), name="time_utc")
    df.attrs["units"] = units
    return df


def dataframes(recording: str | pathlib.Path | Flight) -> dict[str, pd.DataFrame]:
    """The tables of a recording (a path or a :func:`load` result) as pandas DataFrames, each
    indexed by vehicle time as a UTC ``DatetimeIndex`` (``time_utc``), the column units in
    ``df.attrs["units"]``:

    * ``states``: every recorded :class:`~gcs_planner.log.topics.VehicleState` field (``t`` UNIX
      s, ``x``, ``y``, ``h`` m, ``V`` m/s, ``E`` J, powers W, ...), plus ``hours`` since the
      first state, ``soc`` (E / the recorded battery capacity, 0-1) and ``total_energy``
      (E + m g (h - h_min), J; the paper's eqs. 25-26).
    * ``solves``: one row per planner call (``iterations``, ``solve_s`` wall s, ``policy``, ...).
    * ``plans``: one row per uplinked plan (``plan_id``, ``planner``, ``t0``, ``dt`` s,
      ``next_due``, ``predicted_E_end`` J, ``n_nodes``); the horizons are in :func:`load`'s
      ``plans``.
    * ``events``: ``kind``, ``severity``, ``text`` of every recorded event (mode changes,
      failsafes, link events).
    """
    import pandas as pd

    from gcs_planner.log import topics as tp
    from gcs_planner.log.flight import STATE_UNITS, Flight

    f = recording if isinstance(recording, Flight) else load(recording)
    states = pd.DataFrame({k: v for k, v in f.states.items()})
    states["hours"] = f.hours
    states["soc"] = f.soc
    states["total_energy"] = f.total_energy
    units = {**STATE_UNITS, "hours": "h", "soc": "-", "total_energy": "J"}
    out = {"states": _indexed(states, f.t, units)}
    solve_cols = [name for name in tp.SolveRecord.__dataclass_fields__]
    solves = pd.DataFrame([[getattr(r, c) for c in solve_cols] for _, r in f.solves], columns=solve_cols)
    out["solves"] = _indexed(
        solves, [t for t, _ in f.solves], {c: tp.field_unit(tp.SolveRecord, c) for c in solve_cols}
    )
    plan_cols = ["plan_id", "planner", "t0", "dt", "next_due", "predicted_E_end", "wall_solve_s"]
    plans = pd.DataFrame(
        [[getattr(p, c) for c in plan_cols] + [len(p.states)] for _, p in f.plans], columns=[*plan_cols, "n_nodes"]
    )
    out["plans"] = _indexed(
        plans, [t for t, _ in f.plans], {**{c: tp.field_unit(tp.PlanRecord, c) for c in plan_cols}, "n_nodes": "-"}
    )
    events = pd.DataFrame([[e.kind, e.severity, e.text] for _, e in f.events], columns=["kind", "severity", "text"])
    out["events"] = _indexed(events, [t for t, _ in f.events], {"kind": "", "severity": "", "text": ""})
    return out


def trim(aircraft: str = "martin2018", radius: float | None = None) -> Trim:
    """The minimum-power circular orbit at h_min (paper eq. 28) of an aircraft preset or TOML
    file, on ``radius`` m (default the aircraft's station radius): :class:`sitl_aircraft.trim.Trim`
    (``V`` m/s, ``thrust`` N, ``alpha``, ``bank`` rad, ``power`` W)."""
    from sitl_aircraft.params import load_params
    from sitl_aircraft.trim import TrimSolver

    return TrimSolver(load_params(aircraft)).min_power_orbit(radius=radius)


def baseline(
    kind: str = "state-machine",
    *,
    season: str | None = None,
    date: str | None = None,
    start: str | None = None,
    site: str | None = None,
    radius: float | None = None,
    hours: float = 24.0,
    aircraft: str = "martin2018",
    climb_deg: float | None = None,
) -> BaselineResult:
    """One of the paper's reference trajectories flown with the model alone (Sec. II.C orbit,
    II.D state machine), as ``gcs-planner baseline``: from the dawn of ``season`` (default
    winter) or ``date`` (YYYY-MM-DD) at the site, or the exact ``start`` (ISO 8601, naive =
    UTC); ``site`` ``"LAT,LON[,UTC_OFFSET_H]"`` (deg, h); ``radius`` m; ``hours`` h;
    ``climb_deg`` the state machine's climb angle (deg, default 2).  Returns
    :class:`gcs_planner.planners.baselines.BaselineResult` (``t`` UNIX s, ``states``, powers W,
    ``summary()`` in MJ).

    Raises:
        sitl_aircraft.params.ConfigError: an unknown kind, season, aircraft or a bad date/site.
    """
    from gcs_planner.planners.baselines import DEFAULT_CLIMB_DEG, KINDS, fly_baseline
    from sitl_aircraft.mission import Station, parse_site, start_utc
    from sitl_aircraft.mission import season as named_season
    from sitl_aircraft.params import ConfigError, apply_overrides, load_params

    if kind not in KINDS:
        raise ConfigError(f"unknown baseline kind {kind!r}; choose one of {', '.join(KINDS)}")
    p = apply_overrides(load_params(aircraft), parse_site(site) if site is not None else {})
    t0 = start_utc(p, season=season, date=date, start=start)
    by_season = named_season(season or "winter") if date is None and start is None else None
    climb = math.radians(DEFAULT_CLIMB_DEG if climb_deg is None else climb_deg)
    return fly_baseline(
        p,
        by_season,
        kind,
        hours=hours,
        climb_gamma=climb,
        t_start=t0,  # type: ignore[arg-type]
        station=Station.of(p, radius or 0.0),
    )


def run_rehearsal(*, site: str | None = None, progress: bool = False, **options: Any) -> dict[str, Any]:
    """A day in the loop, as ``gcs-planner rehearse``: the SITL vehicle as a subprocess on
    loopback, the planner, an MCAP recording; returns the summary (the ``--json`` object: its
    ``mcap`` is the recording's path).  ``options`` are the fields of
    :class:`gcs_planner.run_settings.RehearsalConfig` (``planner``, ``hours``, ``season``, ``date``,
    ``start``, ``start_offset_h``, ``out_dir``, ``aircraft``, ...); ``site``
    ``"LAT,LON[,UTC_OFFSET_H]"`` as on the command line.

    Raises:
        sitl_aircraft.params.ConfigError: a bad option; gcs_planner.runs.rehearse.RehearsalError: the
        vehicle did not come up.
    """
    from gcs_planner.run_settings import RehearsalConfig
    from gcs_planner.runs.rehearse import rehearse as run
    from sitl_aircraft.mission import parse_site

    if "out_dir" in options:
        options["out_dir"] = pathlib.Path(options["out_dir"])
    if site is not None:
        options["aircraft_overrides"] = (*options.get("aircraft_overrides", ()), *parse_site(site).items())
    return run(RehearsalConfig(progress=progress, **options))


def forecast_from(
    recording: str | pathlib.Path,
    *,
    at_h: float | None = None,
    planner: str | None = None,
    hours: float = 0.0,
    reserve_soc: float = 0.0,
) -> Forecast:
    """Will the battery last the night, from the state recorded ``at_h`` hours after a
    recording's first state (default its last), with the recorded aircraft and station, as
    ``gcs-planner forecast --from``: ``planner`` flown (default: the recording's own, the NMPC
    as its day model) through the coming night and for at least ``hours`` h, the reserve
    ``reserve_soc`` (0-1) of the capacity.  Returns :class:`gcs_planner.forecast.Forecast`
    (``t`` UNIX s, ``h`` m, ``E`` J; ``summary()``: ``margin_MJ``, ``survives``, ...).

    Raises:
        gcs_planner.forecast.ForecastError: no /config in the recording, ``at_h`` outside it,
        or a bad horizon or reserve.
    """
    from gcs_planner.forecast.cli import start_from_recording
    from gcs_planner.forecast.model import forecast as run
    from gcs_planner.forecast.model import planner_of_run
    from gcs_planner.runs.standalone import fly_nmpc_loop

    start = start_from_recording(pathlib.Path(recording), at_h)
    return run(
        start.params,
        start.station,
        start.t,
        start.state_for(start.params),
        planner=planner or planner_of_run(start.planner),
        hours=hours,
        reserve_soc=reserve_soc,
        fly_loop=fly_nmpc_loop,
    )
