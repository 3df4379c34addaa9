"""``gcs-planner sweep SPEC.toml [--workers N | --scheduler ADDRESS] [--out DIR] [--json]``:
the Cartesian product of a spec's ``[sweep]`` lists, each case one row of ``DIR/results.csv``
(and ``results.parquet``), figures beside; a re-run skips the finished cases.

``SPEC`` is a TOML file or a shipped preset (``table12``).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from typing import Any, Callable

from sitl_aircraft.params import ConfigError

from .runner import run_sweep
from .spec import describe_row, load_spec

__all__ = ["add_cli", "cmd_sweep"]


def _print_json(obj: Any) -> None:
    print(json.dumps(obj, allow_nan=False, default=float))


def _summary_line(s: dict[str, Any]) -> str:
    return (
        f"{s['n_cases']} cases ({s['n_skipped']} already done, {s['n_run']} run), {s['n_failed']} failed, "
        f"{s['wall_s']:.1f} s; results in {Path(s['out']) / 'results.csv'}"
    )


def cmd_sweep(args: argparse.Namespace) -> int:
    spec = load_spec(args.spec)
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers {args.workers}: at least 1")
    out = args.out or spec.out or str(Path("sweeps") / Path(args.spec).stem)
    # Ctrl-C stops the sweep (KeyboardInterrupt, its rows kept) even when the process that started
    # it ignored SIGINT, which a child inherits; `rehearse` installs its own handler likewise
    signal.signal(signal.SIGINT, signal.default_int_handler)
    s = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler, progress=not args.json)
    if args.json:
        _print_json({k: s[k] for k in ("n_cases", "n_failed", "n_skipped", "wall_s", "out", "figures", "results")})
        return 0
    print(_summary_line(s))
    for f in s["figures"]:
        print(f"  figure {f}")
    from .figures import calendar_lines  # per calendar panel and latitude: days that survive / are perpetual

    for line in calendar_lines(s["results"], spec.varying()):
        print(line)
    failed = [r for r in s["results"] if r.get("status") != "ok"]
    for r in failed[:5]:
        print(f"  failed: {describe_row(r, spec.set_keys)}: {r.get('error')}", file=sys.stderr)
    return 0


def add_cli(add: Callable[..., argparse.ArgumentParser]) -> None:
    """Register ``sweep`` with the ``gcs-planner`` parser's ``add``."""
    sp = add("sweep", cmd_sweep, "Run the cases of a sweep spec (model alone or rehearsals), locally or on Dask")
    sp.add_argument("spec", help="the spec's TOML file ([sweep] table of lists), or a preset: table12")
    where = sp.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default: every core for model sweeps, half of them for rehearsals)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the cases on the Dask distributed cluster at this scheduler (tcp://HOST:PORT)",
    )
    sp.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="results directory (default: the spec's out, else sweeps/SPEC_NAME); finished cases there are skipped",
    )
    sp.add_argument("--json", action="store_true", help="print {n_cases, n_failed, wall_s, results} (no progress bar)")
