"""The summary of a run: what the loop did, the energy it ended with, the link's health.

:func:`summarise` builds the one summary every run prints and records (``rehearse --json``,
the recording's ``/summary``, :class:`gcs_planner.runs.standalone.StandaloneResult`).  Keys
carry their unit (``_MJ``, ``_m``, ``_s``, ``_utc`` ISO 8601).
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.link import VehicleLink
from gcs_planner.loop import LoopResult
from gcs_planner.run_settings import RehearsalConfig
from sitl_aircraft.mission import Station, utc_iso
from sitl_aircraft.model.dynamics import total_energy
from sitl_aircraft.params import AircraftParams

__all__ = ["summarise", "objective_of"]


def _percentile(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) if xs else 0.0


def _local_date(t: float, params: AircraftParams) -> str:
    """The local (standard-time) date at the site of UNIX time ``t``."""
    return (
        (dt.datetime.fromtimestamp(t, dt.timezone.utc) + dt.timedelta(hours=params.site.utc_offset_h))
        .date()
        .isoformat()
    )


def summarise(
    res: LoopResult,
    params: AircraftParams,
    cfg: RehearsalConfig,
    wall_s: float,
    mcap: Path | None,
    link: VehicleLink | None,
    *,
    t_start: float | None = None,
    station: Station | None = None,
    coverage_kms: float | None = None,
    solver: Any = None,
) -> dict[str, Any]:
    """The rehearsal's summary (the ``--json`` object).  ``t_start``: the run's start (default
    the first state's time); ``station``: the station kept (default the aircraft's);
    ``solver``: the NMPC's (its compiled functions are reported);
    ``coverage_kms``: the coverage recorded on ``/mission/coverage`` (None: not recorded)."""
    st = res.final_state
    if t_start is None and res.first_state is not None:
        t_start = res.first_state.t
    site = params.site
    solves = res.solves
    times = [s.solve_s for s in solves if s.policy in ("warm", "cold-retry")]
    h0 = params.limits.h_min
    te = total_energy(st.E, st.h, h0, params) if st is not None else float("nan")
    stats = link.link.stats if link is not None else None
    vehicle_hours = (st.t - res.first_state.t) / 3600.0 if st is not None and res.first_state is not None else 0.0
    return {
        "season": cfg.season if cfg.date is None and cfg.start is None else None,
        "planner": cfg.planner,
        "hours": vehicle_hours,
        "E_end_MJ": st.E / 1e6 if st is not None else float("nan"),
        "E_end_kWh": st.E / 3.6e6 if st is not None else float("nan"),
        "TE_end_MJ": te / 1e6,
        "h_end_m": st.h if st is not None else float("nan"),
        "max_radius_m": max(res.max_radius, link.max_radius if link is not None else 0.0),
        "wall_s": wall_s,
        "n_solves": len(solves),
        "n_failed": sum(1 for s in solves if s.policy != "warm"),
        "n_unrecovered": sum(1 for s in solves if s.policy in ("previous-tail", "orbit"))
        if cfg.planner in ("nmpc", "day-optimal")
        else 0,
        "n_rejected": res.rejected,
        "n_plans": res.plans,
        **(
            link.flight_stats
            if link is not None
            else {"plans_flown": res.plans, "failsafe_s": 0.0, "failsafe_share": 0.0}
        ),
        "stalls": res.stalls,
        "aborted": res.aborted,
        "solve_s_p50": _percentile(times, 50),
        "solve_s_p95": _percentile(times, 95),
        "solve_s_max": max(times) if times else 0.0,
        "iterations_mean": float(np.mean([s.iterations for s in solves])) if solves else 0.0,
        "iterations_max": max((s.iterations for s in solves), default=0),
        "nmpc_compiled": (getattr(solver, "library", None) is not None) if solver is not None else None,
        "nmpc_compile_s": float(getattr(solver, "compile_s", 0.0)) if solver is not None else 0.0,
        "frames_rx": stats.rx_frames + stats.rx_passed if stats else 0,
        "frames_tx": stats.tx_frames if stats else 0,
        "frames_per_s": ((stats.rx_frames + stats.rx_passed + stats.tx_frames) / wall_s)
        if stats and wall_s > 0
        else 0.0,
        "link_cpu_s": link.pump_cpu_s if link is not None else 0.0,
        "vehicle_breaches": st.breaches if st is not None else 0,
        "breaches": res.breaches,
        "battery_empty": utc_iso(res.battery_empty) if res.battery_empty is not None else None,
        "station_held": res.station_lost is None,
        "t_station_lost_utc": utc_iso(res.station_lost) if res.station_lost is not None else None,
        "station_lost_reason": res.station_lost_reason,
        "n_forecasts": len(res.forecasts),
        "forecast_margin_min_MJ": min((f["margin_MJ"] for f in res.forecasts), default=None),
        "interrupted": res.interrupted,
        "mcap": str(mcap) if mcap is not None else None,
        "mcap_bytes": mcap.stat().st_size if mcap is not None and mcap.exists() else 0,
        "date": _local_date(t_start, params) if t_start is not None else None,
        "t_start_utc": utc_iso(t_start) if t_start is not None else None,
        "latitude_deg": site.latitude_deg,
        "longitude_deg": site.longitude_deg,
        "utc_offset_h": site.utc_offset_h,
        "station_radius_m": (station or Station.of(params)).radius,
        "signing": bool(link.signing) if link is not None else False,
        **(
            link.refusals()
            if link is not None
            else {"rx_dropped_foreign": 0, "rx_bad_signature": 0, "states_rejected": 0, "state_jumps": 0, "rebinds": 0}
        ),
        "objective": objective_of(cfg) if cfg.planner == "nmpc" else None,
        "coverage_kms": coverage_kms,
    }


def objective_of(cfg: RehearsalConfig) -> str:
    """The NMPC objective of ``cfg`` (energy unless its NMPC configuration says otherwise)."""
    return str(getattr(cfg.nmpc_config, "objective", "energy")) if cfg.nmpc_config is not None else "energy"
