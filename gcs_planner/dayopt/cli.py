"""``gcs-planner optimize-day``: the whole-day optimum from dawn or from a recorded state.

gcs-planner optimize-day [--season S | --date D | --start ISO] [--site LAT,LON] [--radius M]
                         [--hours H] [--transcription T] [--objective battery|total]
                         [--seed nmpc|baseline|LOG.mcap] [--grids 8 | 32,16,8]
                         [--from LOG.mcap [--at H]] [--wind FIELD] [--out DIR] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Callable

from gcs_planner.cli_args import bounded
from gcs_planner.nmpc.config import TRANSCRIPTIONS
from sitl_aircraft.mission import SEASONS, parse_site, start_utc
from sitl_aircraft.params import ConfigError, apply_overrides, load_params

from .guess import DaySeed, SeedError, SeedFlyer
from .nlp import OBJECTIVES
from .optimize import DEFAULT_GRIDS, MAX_HOURS, SEEDED_GRIDS, DayOptError

__all__ = ["add_cli"]

#: One day, h: the default span from dawn.
DAY_H = 24.0
#: The default --seed.
DEFAULT_SEED = "nmpc"


def _grids(text: str) -> tuple[float, ...]:
    try:
        gs = tuple(float(g) for g in text.split(",") if g.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--grids must be comma-separated seconds, got {text!r}") from None
    if not gs:
        raise argparse.ArgumentTypeError("--grids is empty")
    return gs


def _seed(
    choice: str,
    params: Any,
    station: Any,
    t0: float,
    x0: Any,
    hours: float,
    log: Callable[[str], None] | None,
    transcription: str,
    fly_seed: SeedFlyer,
) -> DaySeed | None:
    """The first grid's guess: None (the state machine's day), the NMPC's closed-loop day from
    ``x0`` (with the day NLP's ``transcription``, flown by ``fly_seed``) or a recording's states."""
    from .guess import recording_seed

    if choice == "baseline":
        return None
    if choice == "nmpc":
        seed = fly_seed(params, station, t0, hours, x0, transcription)
    else:
        seed = recording_seed(Path(choice))
    if log is not None:
        log(f"  seed: {seed.source}, {seed.seed_s:.1f} s")
    return seed


def _cmd(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except (DayOptError, SeedError) as exc:
        print(f"gcs-planner optimize-day: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from gcs_planner.planning_config import StationOverride
    from sitl_aircraft.trim import initial_state

    from .defects import resim_gap, truth_defects
    from .optimize import check_span, optimize_day
    from .resim import resimulate

    u_prev = None
    if args.log is not None:
        from gcs_planner.forecast.cli import start_from_recording

        if args.aircraft is not None or args.site is not None or args.radius is not None:
            raise ConfigError("--from uses the recording's aircraft, site and station")
        if args.season is not None or args.date is not None or args.start is not None:
            raise ConfigError("--from starts at the recorded state; --season, --date and --start do not apply")
        if args.at is None:
            raise ConfigError("--from needs --at HOURS (after the recording's first state)")
        st = start_from_recording(args.log, args.at)
        params, station, t0, x0 = st.params, st.station, st.t, st.state
        source = st.source
        wind_text = args.wind if args.wind is not None else st.wind  # the recording's own by default
        hours = args.hours if args.hours is not None else DAY_H - args.at
        if hours <= 0.0:
            raise DayOptError(f"--at {args.at:g} h leaves nothing of the day; give --hours")
    else:
        if args.at is not None:
            raise ConfigError("--at needs --from LOG.mcap")
        params = load_params(args.aircraft or "martin2018")
        if args.site is not None:
            params = apply_overrides(params, parse_site(args.site))
        station = StationOverride(radius=args.radius or 0.0).resolve(params)
        t0 = start_utc(params, season=args.season, date=args.date, start=args.start)
        x0 = initial_state(params)
        from sitl_aircraft.trim import TrimSolver

        tr = TrimSolver(params).min_power_orbit(radius=station.radius)
        u_prev = np.array([tr.thrust, tr.alpha, tr.bank])
        source = "the dawn state"
        hours = args.hours if args.hours is not None else DAY_H
        wind_text = args.wind
    wind = None
    if wind_text is not None:
        from sitl_aircraft.wind import parse_wind

        wind = parse_wind(wind_text, site=params.site, t_start=t0, t_end=t0 + (max(hours, 0.0) + 1.0) * 3600.0)
    grids = args.grids or (DEFAULT_GRIDS if args.seed == "baseline" else SEEDED_GRIDS)
    log = None if args.json else (lambda line: print(line, flush=True))
    if log is not None:
        print(
            f"Day optimum from {source}, {hours:g} h, {args.transcription}, maximising the "
            f"{'battery' if args.objective == 'battery' else 'total'} energy at the end; grids "
            f"{', '.join(f'{g:g} s' for g in grids)}"
            + ("" if wind is None or wind.calm else f"; in the wind {wind.describe()}")
        )
    check_span(params, x0, hours, grids)  # before a seed that takes minutes
    seed = _seed(args.seed, params, station, t0, x0, hours, log, args.transcription, args.fly_seed)
    opt = optimize_day(
        params,
        station,
        t0,
        x0,
        hours=hours,
        transcription=args.transcription,
        objective=args.objective,
        grids=grids,
        u_prev=u_prev,
        seed=seed,
        log=log,
        wind=wind,
    )
    rs = resimulate(params, opt.trajectory(), opt.sun, wind=wind)
    opt.resim = rs.summary(opt.trajectory())
    s: dict[str, Any] = {
        "source": source,
        **opt.summary(),
        "seed": "baseline" if seed is None else seed.source,
        "seed_s": 0.0 if seed is None else seed.seed_s,
        # each step flown on the truth from its node: why the re-simulation may fall short
        "truth_defect": truth_defects(params, opt.trajectory(), opt.sun, wind).summary(),
    }
    s["resim_gap"] = resim_gap(s["E_end_MJ"], s["resim_E_end_MJ"], s["truth_defect"])
    if args.out is not None:
        from .figure import day_figure, save_npz

        out = Path(args.out)
        stem = f"dayopt-{s['t_start_utc'].replace(':', '')}-{args.transcription}-{opt.final.dt:g}s"
        s["figure"] = str(day_figure(opt, rs, out / f"{stem}.png"))
        s["npz"] = str(save_npz(opt, rs, out / f"{stem}.npz"))
    if args.json:
        print(json.dumps(s, allow_nan=False, default=float))
        return 0 if opt.final.success else 1
    print(
        f"  status {s['status']}, {s['n_var']} variables on the finest grid, solves {s['solve_s']:.1f} s in all, "
        f"seed {s['seed_s']:.1f} s"
    )
    print(
        f"  battery at the end {s['E_end_MJ']:.3f} MJ (total energy {s['TE_end_MJ']:.3f} MJ); re-simulated with the "
        f"autopilot on the 1 s truth {s['resim_E_end_MJ']:.3f} MJ ({s['resim_gap']['pct']:+.2f} %: "
        f"{s['resim_gap']['text']})"
    )
    d = s["truth_defect"]
    print(
        f"  each {s['node_s']:g} s step flown on the 1 s truth from its node misses the next by up to "
        f"{d['position_m_max']:.1f} m (median {d['position_m_p50']:.1f} m), {d['altitude_m_max']:.1f} m of altitude, "
        f"{d['airspeed_mps_max']:.2f} m/s, {d['energy_kJ_max']:.1f} kJ of battery ({d['energy_MJ_sum']:+.3f} MJ "
        f"summed over the steps); its controls flown open loop end at {d['open_loop_E_end_MJ']:.3f} MJ, "
        f"{d['open_loop_position_m_max']:.1f} m off its nodes at most"
    )
    full = f"{s['t_full_from_h']:.2f} h to {s['t_full_to_h']:.2f} h" if s["t_full_from_h"] is not None else "never"
    print(
        f"  battery full {full}; peak altitude {s['h_peak_m']:.0f} m at {s['t_peak_h']:.2f} h; "
        f"airspeed {s['V_min_mps']:.1f} to {s['V_max_mps']:.1f} m/s"
    )
    if args.out is not None:
        print(f"  figure {s['figure']}\n  solution {s['npz']}")
    return 0 if opt.final.success else 1


def add_cli(
    add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser], *, fly_seed: SeedFlyer
) -> None:
    """Register ``optimize-day``; ``fly_seed`` flies its ``--seed nmpc`` (the NMPC in its loop)."""
    sp = add("optimize-day", _cmd, "The whole-day optimum (one NLP, coarse to fine) and its re-simulation on the truth")
    sp.set_defaults(fly_seed=fly_seed)
    when = sp.add_mutually_exclusive_group()
    when.add_argument(
        "--season", choices=list(SEASONS), default=None, help="start at this season's published dawn (default winter)"
    )
    when.add_argument("--date", default=None, metavar="YYYY-MM-DD", help="start at this date's dawn at the site")
    when.add_argument("--start", default=None, metavar="ISO8601", help="start at this exact time (dawn state)")
    sp.add_argument(
        "--from",
        dest="log",
        type=Path,
        default=None,
        metavar="LOG.mcap",
        help="start from a recorded state (with --at)",
    )
    sp.add_argument(
        "--at",
        type=bounded(0.0, 1e4, "--at"),
        default=None,
        metavar="H",
        help="with --from: hours after the recording's first state",
    )
    sp.add_argument(
        "--site", default=None, metavar="LAT,LON[,UTC_OFFSET_H]", help="station site (default: the aircraft's)"
    )
    sp.add_argument(
        "--radius", type=bounded(10.0, 1e6, "--radius"), default=None, metavar="M", help="station radius, m"
    )
    sp.add_argument("--aircraft", default=None, help="aircraft preset or TOML file (default martin2018)")
    sp.add_argument(
        "--hours",
        type=bounded(1e-3, MAX_HOURS, "--hours"),
        default=None,
        help="span, h (default: the rest of the day: 24 from dawn, 24 - --at from a recording)",
    )
    sp.add_argument(
        "--transcription", choices=list(TRANSCRIPTIONS), default="implicit-euler", help="default implicit-euler"
    )
    sp.add_argument(
        "--objective",
        choices=list(OBJECTIVES),
        default="battery",
        help="battery: E at the end (default); total: E + m g (h - h_min)",
    )
    sp.add_argument(
        "--grids",
        type=_grids,
        default=None,
        metavar="S,S,...",
        help=f"node steps, coarse to fine, each dividing the first (default {','.join(f'{g:g}' for g in SEEDED_GRIDS)} "
        f"from a flown --seed, {','.join(f'{g:g}' for g in DEFAULT_GRIDS)} from the baseline)",
    )
    sp.add_argument(
        "--seed",
        default=DEFAULT_SEED,
        metavar="nmpc|baseline|LOG.mcap",
        help="the first grid's guess: nmpc (the NMPC in the planner loop flown on the truth over the span, "
        "minutes; default), baseline (the state machine's day) or a recording's states",
    )
    sp.add_argument(
        "--out", type=Path, default=None, metavar="DIR", help="write the figure (PNG) and the solution (.npz) here"
    )
    sp.add_argument(
        "--wind",
        default=None,
        metavar="FIELD",
        help="the wind the day flies in: calm (default; with --from, the recording's), SPEED@FROM_DEG "
        "(15@270: 15 m/s from the west), climatology[:P] or FILE.csv (altitude_m,speed_mps,from_deg[,time_utc]); "
        "the optimum and its re-simulation fly it (a --seed nmpc is flown in calm air)",
    )
    sp.add_argument("--json", action="store_true", help="print one JSON object")
