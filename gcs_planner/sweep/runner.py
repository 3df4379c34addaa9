"""Running a sweep's cases: model-mode batches (one vectorised :func:`forecast_many` each),
rehearsals one by one; in this process, on a local process pool, or on a Dask cluster.

A batch is a list of :class:`~gcs_planner.sweep.spec.Case` of one group (aircraft and its
values, planner, station radius, hours, reserve); :func:`run_batch` returns one result row
(a dict) per case, in order.  It is a plain module-level function of picklable arguments, so
the same batches run on any executor.

A rehearsal case runs in a process of its own (``python -m gcs_planner.sweep.runner``, the
case as JSON on stdin, its row as JSON on stdout), started from the worker with the sweep's
``DIR/logs`` as its working directory: there the rehearsal has the main thread (its Ctrl-C
handler) and may start its vehicle, solver and forecast processes (a Dask worker runs tasks
in a thread of a daemonic process, which can do neither), everything it writes lands in the
sweep's directory, and whatever it started ends with it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from sitl_aircraft.params import ConfigError

from .spec import Case

__all__ = ["run_sweep", "run_batch", "make_batches", "execute", "default_workers", "RESULT_COLUMNS"]

#: The result columns after the swept values.
RESULT_COLUMNS = (
    "t_start_utc",
    "E_start_MJ",
    "E_end_MJ",
    "E_min_MJ",
    "margin_MJ",
    "survives",
    "E_gain_MJ",
    "t_min_utc",
    "t_full_utc",
    "E_sunset_MJ",
    "station_held",
    "t_station_lost_utc",
    "drift_max_m",
    "infeasible",
    "wall_s",
    "status",
    "error",
    "mcap",
)


def infeasible(survives: Any, station_held: Any) -> str | None:
    """Why a finished case cannot be flown: None (it can), "battery" (the battery does not last
    the night), "wind" (the wind at every allowed altitude is more than the aircraft can hold
    the station in within the hard radius), or "battery+wind"."""
    why = [k for k, bad in (("battery", survives is False), ("wind", station_held is False)) if bad]
    return "+".join(why) or None


#: Most cases of one model-mode batch (memory: about 0.4 MB per case for a day).
MAX_BATCH = 128
#: Most cases of each worker's first batch: the first rows are written within seconds of the
#: start (a user's first look at them, and what a sweep stopped by Ctrl-C at once keeps).
FIRST_BATCH = 8
#: Wall time between rewrites of ``results.csv`` while a sweep runs, s (a killed sweep loses at
#: most this much of its work: a re-run runs those cases again).
CSV_EVERY_S = 5.0


def _empty(status: str = "ok", error: str | None = None) -> dict[str, Any]:
    row = {k: None for k in RESULT_COLUMNS}
    row.update(status=status, error=error)
    return row


def _params_and_start(case: Case) -> tuple[Any, float]:
    """The case's aircraft (its values and site applied) and start (UNIX s); ConfigError on a
    date without a dawn at the site."""
    from sitl_aircraft.mission import start_utc
    from sitl_aircraft.params import apply_overrides, load_params

    params = apply_overrides(load_params(case.aircraft), {**dict(case.overrides), **case.site_overrides()})
    return params, start_utc(params, season=case.season if case.date is None else None, date=case.date)


def _model_batch(cases: Sequence[Case]) -> list[dict[str, Any]]:
    from gcs_planner.forecast.model import forecast_many, iso_utc
    from sitl_aircraft.mission import Station
    from sitl_aircraft.params import apply_overrides, load_params
    from sitl_aircraft.trim import initial_state
    from sitl_aircraft.wind import parse_wind

    c0 = cases[0]
    params = apply_overrides(load_params(c0.aircraft), dict(c0.overrides))
    station = Station.of(params, c0.station_radius_m)
    x0 = initial_state(params)
    rows: list[dict[str, Any] | None] = [None] * len(cases)
    ok, t0s, sites, winds = [], [], [], []
    for i, c in enumerate(cases):
        try:
            p_site, t0 = _params_and_start(c)
            # the case's wind at its site over its span (the forecast runs through the next night)
            wind = parse_wind(c.wind, site=p_site.site, t_start=t0, t_end=t0 + (c.hours + 48.0) * 3600.0)
        except ConfigError as exc:
            rows[i] = _empty("failed", str(exc))
            continue
        ok.append(i)
        t0s.append(t0)
        sites.append(p_site.site)
        winds.append(None if wind.calm else wind)
    if ok:
        fcs = forecast_many(
            params,
            station,
            t0s,
            [x0] * len(ok),
            planner=c0.planner,
            hours=c0.hours,
            reserve_soc=c0.reserve_soc,
            sites=sites,
            winds=winds,
        )
        for i, f in zip(ok, fcs):
            s = f.summary()
            row = _empty()
            row.update(
                {
                    k: s[k]
                    for k in (
                        "E_start_MJ",
                        "E_end_MJ",
                        "E_min_MJ",
                        "margin_MJ",
                        "survives",
                        "t_min_utc",
                        "t_full_utc",
                        "E_sunset_MJ",
                        "station_held",
                        "t_station_lost_utc",
                        "drift_max_m",
                        "wall_s",
                    )
                }
            )
            row["infeasible"] = infeasible(s["survives"], s["station_held"])
            row["t_start_utc"] = iso_utc(float(f.t[0]))
            # the battery ``hours`` after the start minus the start (the same time of day for a
            # 24 h case): >= 0 means the same day can be flown again (perpetual); the forecast
            # itself runs on through the night to the morning's lowest battery
            row["E_gain_MJ"] = float(np.interp(f.t[0] + c0.hours * 3600.0, f.t, f.E) - f.E[0]) / 1e6
            rows[i] = row
    return rows  # type: ignore[return-value]


#: The prefix of the row line a rehearsal case's process prints on stdout.
ROW_PREFIX = "sweep-row "
#: Wall seconds a rehearsal case's process gets to finish its recording after Ctrl-C (then it is killed).
STOP_GRACE_S = 30.0


def _rehearsal_case(case: Case, out_dir: Path) -> dict[str, Any]:
    """The row of a rehearsal case, flown in a process of its own (see the module's docstring)
    whose working directory is ``out_dir/logs``; ``out_dir`` must be absolute (resolved where
    the sweep was started: a worker's working directory is not the user's)."""
    if not out_dir.is_absolute():
        raise ConfigError(
            f"the sweep's directory {out_dir} is not absolute (resolve it before the cases are submitted)"
        )
    logs = out_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    job = json.dumps({"case": dataclasses.asdict(case), "out_dir": str(out_dir), "parent_pid": os.getpid()})
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs_planner.sweep.runner"],
        cwd=logs,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = proc.communicate(job)
    except BaseException:  # Ctrl-C or a cancelled task: the case finishes its recording, then ends
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
        raise
    for line in reversed(out.splitlines()):
        if line.startswith(ROW_PREFIX):
            return dict(json.loads(line[len(ROW_PREFIX) :]))
    last = next((ln.strip() for ln in reversed(err.splitlines()) if ln.strip()), "no message")
    return _empty("failed", f"the case's process ended with status {proc.returncode} and no row: {last}")


def _case_from_json(d: dict[str, Any]) -> Case:
    """A :class:`Case` from its ``dataclasses.asdict`` (JSON: the overrides as lists)."""
    return Case(**{**d, "overrides": tuple((str(k), v) for k, v in d["overrides"])})


def _case_process_main() -> int:
    """The process of one rehearsal case: ``{"case", "out_dir", "parent_pid"}`` as JSON on
    stdin, one line ``sweep-row {...}`` on stdout.  An error of the case is its failed row."""
    from gcs_planner.child_process import die_with_parent

    job = json.loads(sys.stdin.read())
    die_with_parent(int(job["parent_pid"]))  # a killed worker leaves no case (and so no vehicle) running
    try:
        row = _rehearsal_here(_case_from_json(job["case"]), Path(job["out_dir"]))
    except Exception as exc:  # noqa: BLE001 - the case's row says what went wrong
        row = _empty("failed", f"{type(exc).__name__}: {exc}")
    sys.stdout.write(ROW_PREFIX + json.dumps(row) + "\n")
    sys.stdout.flush()
    return 0


def _rehearsal_here(case: Case, out_dir: Path) -> dict[str, Any]:
    """The row of a rehearsal case flown in this process (the main thread: its Ctrl-C handler)."""
    import numpy as np

    from gcs_planner.log.flight import load_flight
    from gcs_planner.planning_config import StationOverride
    from gcs_planner.run_settings import RehearsalConfig
    from gcs_planner.runs.rehearse import rehearse

    try:
        _params_and_start(case)  # a date without a dawn: a failed row, before any vehicle starts
    except ConfigError as exc:
        return _empty("failed", str(exc))
    over = {**dict(case.overrides), **case.site_overrides()}
    cfg = RehearsalConfig(
        season=case.season or "winter",
        date=case.date,
        planner=case.planner,
        hours=case.hours,
        out_dir=Path(out_dir) / "logs",
        aircraft=case.aircraft,
        aircraft_overrides=tuple(over.items()),
        station=StationOverride(radius=case.station_radius_m),
        progress=False,
        mcap_name=f"sweep-{case.key}-{case.planner}.mcap",
        wind=None if case.wind == "calm" else case.wind,
    )
    s = rehearse(cfg)
    row = _empty()
    row.update(E_end_MJ=s["E_end_MJ"], wall_s=s["wall_s"], mcap=s["mcap"], t_start_utc=s.get("t_start_utc"))
    fl = load_flight(Path(s["mcap"]))
    E = np.asarray(fl.states["E"], dtype=float)
    t = np.asarray(fl.states["t"], dtype=float)
    capacity = cfg.vehicle_params().battery.capacity
    reserve = case.reserve_soc * capacity
    if E.size:
        from gcs_planner.forecast.model import iso_utc

        k = int(np.argmin(E))
        empty = bool(np.any(np.asarray(fl.states.get("battery_empty", np.zeros(E.size)), dtype=bool)))
        row.update(
            E_start_MJ=float(E[0]) / 1e6,
            E_min_MJ=float(E[k]) / 1e6,
            t_min_utc=iso_utc(float(t[k])),
            margin_MJ=float(E[k] - reserve) / 1e6,
            survives=bool(E[k] >= reserve and not empty and E[k] > 0.0),
            E_gain_MJ=float(s["E_end_MJ"] - E[0] / 1e6),
        )
        full = np.nonzero(E >= capacity * (1.0 - 1e-6))[0]
        row["t_full_utc"] = iso_utc(float(t[full[0]])) if len(full) else None
    row.update(station_held=bool(s.get("station_held", True)), t_station_lost_utc=s.get("t_station_lost_utc"))
    row["infeasible"] = infeasible(row["survives"], row["station_held"])
    if s["interrupted"] or s.get("n_unrecovered", 0):
        row.update(
            status="failed", error="interrupted" if s["interrupted"] else f"{s['n_unrecovered']} solves unrecovered"
        )
    return row


def run_batch(cases: Sequence[Case], out_dir: str | None = None) -> list[dict[str, Any]]:
    """Result rows of a batch (one group; model-mode batches vectorised, rehearsals one by
    one).  An error of one case is its row's ``status = "failed"`` and ``error``."""
    tic = time.perf_counter()
    if cases[0].mode == "model":
        try:
            rows = _model_batch(cases)
        except Exception as exc:  # noqa: BLE001 - the batch's rows say what went wrong
            rows = [_empty("failed", f"{type(exc).__name__}: {exc}") for _ in cases]
    else:
        rows = []
        for c in cases:
            if out_dir is None:
                rows.append(_empty("failed", "a rehearsal case needs the sweep's directory (out_dir)"))
                continue
            try:
                rows.append(_rehearsal_case(c, Path(out_dir)))
            except (ConfigError, OSError, ValueError) as exc:  # a relative directory, no process, no row
                rows.append(_empty("failed", f"{type(exc).__name__}: {exc}"))
    wall = (time.perf_counter() - tic) / len(cases)
    for r in rows:
        if r["wall_s"] is None:
            r["wall_s"] = wall
    return rows


def make_batches(
    cases: Sequence[Case], workers: int, max_batch: int = MAX_BATCH, first: int = FIRST_BATCH
) -> list[list[Case]]:
    """Model-mode cases grouped (:meth:`Case.group`) and cut into batches of at most
    ``max_batch``, at least about four per worker, the first ``workers`` batches of at most
    ``first`` cases (their rest follows them); every rehearsal its own batch."""
    groups: dict[tuple, list[Case]] = {}
    singles: list[list[Case]] = []
    for c in cases:
        if c.mode == "model":
            groups.setdefault(c.group(), []).append(c)
        else:
            singles.append([c])
    n_model = sum(len(g) for g in groups.values())
    size = max(1, min(max_batch, math.ceil(n_model / max(1, 4 * workers)))) if n_model else 1
    out = [g[i : i + size] for g in groups.values() for i in range(0, len(g), size)]
    if size > first:
        lead = out[:workers]
        out = [b[:first] for b in lead] + [b[first:] for b in lead if len(b) > first] + out[workers:]
    return out + singles


def execute(
    batches: Sequence[list[Case]],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    out_dir: str | None = None,
) -> Iterator[tuple[list[Case], list[dict[str, Any]]]]:
    """Run the batches and yield (batch, rows) as each finishes: in this process
    (``workers`` 1), on a process pool of ``workers``, or on the Dask cluster at ``scheduler``."""
    if not batches:
        return
    if scheduler:
        yield from _on_dask(batches, scheduler, out_dir)
    elif workers <= 1 or len(batches) == 1:
        for b in batches:
            yield b, run_batch(b, out_dir)
    else:
        import concurrent.futures as cf
        import multiprocessing as mp

        # the workers ignore Ctrl-C (it reaches the whole process group: here the sweep stops and
        # ends them, without a traceback from each) and get SIGTERM when this process dies
        pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=mp.get_context("spawn"),
            initializer=_pool_worker,
            initargs=(os.getpid(),),
        )
        futs = {pool.submit(run_batch, b, out_dir): b for b in batches}
        try:
            for f in cf.as_completed(futs):
                yield futs[f], f.result()
        except BaseException:
            procs = list(getattr(pool, "_processes", {}).values())  # the executor's workers (no public handle)
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:
                proc.terminate()
            for proc in procs:
                proc.join(timeout=5.0)
            raise
        pool.shutdown(wait=True)


def _pool_worker(parent_pid: int) -> None:
    """A sweep pool worker's initializer: Ctrl-C ignored, SIGTERM when the sweep dies."""
    from gcs_planner.child_process import die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent_pid)


def _on_dask(
    batches: Sequence[list[Case]], scheduler: str, out_dir: str | None
) -> Iterator[tuple[list[Case], list[dict[str, Any]]]]:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - a dependency
        raise ConfigError(f"--scheduler needs the distributed package: {exc}") from None
    try:
        client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler there ({exc})") from None
    try:
        futs = {}
        for b in batches:
            # pure=False: a re-run is a new task, not a cached result
            f = client.submit(run_batch, b, out_dir, pure=False)
            futs[f.key] = (f, b)
        for f in as_completed([f for f, _ in futs.values()]):
            yield futs[f.key][1], f.result()
    finally:
        client.close()


class _Bar:
    """A one-line progress bar on stderr."""

    def __init__(self, total: int, enabled: bool, stream: Any = None) -> None:
        self.total, self.enabled, self.stream = total, enabled and total > 0, stream or sys.stderr
        self.done = self.failed = 0
        self.tic = time.perf_counter()

    def step(self, n: int, failed: int) -> None:
        self.done += n
        self.failed += failed
        if not self.enabled:
            return
        el = time.perf_counter() - self.tic
        frac = self.done / self.total
        eta = el / frac - el if frac > 0 else 0.0
        bar = "#" * int(30 * frac)
        self.stream.write(
            f"\rsweep [{bar:<30}] {self.done}/{self.total} cases, {self.failed} failed, {el:6.1f} s, ETA {eta:6.1f} s "
        )
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def default_workers(cases: Sequence[Case]) -> int:
    """All cores for model-mode sweeps; half of them (a vehicle and a planner each) for rehearsals."""
    n = os.cpu_count() or 1
    return max(1, n // 2) if any(c.mode == "rehearsal" for c in cases) else n


def run_sweep(
    spec: Any,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    figures: bool = True,
) -> dict[str, Any]:
    """Run the cases of ``spec`` (:class:`~gcs_planner.sweep.spec.SweepSpec`) not finished in
    ``out_dir`` yet; write ``results.csv`` (every :data:`CSV_EVERY_S` and at the end, also of an
    interrupted sweep), ``results.parquet`` and the
    figures; return ``{n_cases, n_failed, n_skipped, wall_s, out, figures, results}`` (the
    spec's rows, in case order)."""
    from .figures import make_figures
    from .storage import ResultStore, clean

    tic = time.perf_counter()
    out = Path(out_dir).expanduser().resolve()  # here, not on a worker (whose working directory is its own)
    cases = spec.cases()
    keys = [c.key for c in cases]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"{spec.source}: the spec repeats a case (a dimension lists a value twice)")
    store = ResultStore(out)
    done = store.finished()
    todo = [c for c in cases if c.key not in done]
    workers = workers or default_workers(todo)
    batches = make_batches(todo, 8 if scheduler else workers)  # (a cluster's size is not known here)
    bar = _Bar(len(todo), progress)
    written = -math.inf  # the first batch at once
    try:
        for batch, rows in execute(batches, workers=workers, scheduler=scheduler, out_dir=str(out)):
            full = [{**c.columns(spec.set_keys), **r} for c, r in zip(batch, rows)]
            store.add(full)
            if time.monotonic() - written >= CSV_EVERY_S:  # rewriting it after every batch is O(cases^2)
                store.write_csv(keys)
                written = time.monotonic()
            bar.step(len(batch), sum(r["status"] != "ok" for r in rows))
    finally:
        bar.close()
        if store.rows:
            store.write_csv(keys)
            store.write_parquet(keys)
    results = [{k: clean(v) for k, v in store.rows[k].items()} for k in keys if k in store.rows]
    figs = [str(p) for p in make_figures(results, _varying(spec), out, spec.title)] if figures else []
    return {
        "n_cases": len(cases),
        "n_failed": sum(r.get("status") != "ok" for r in results),
        "n_skipped": len(cases) - len(todo),
        "n_run": len(todo),
        "wall_s": time.perf_counter() - tic,
        "out": str(out),
        "figures": figs,
        "results": results,
    }


def _varying(spec: Any) -> list[str]:
    """Result columns that vary (a season sweep varies ``season``)."""
    return spec.varying()


if __name__ == "__main__":
    sys.exit(_case_process_main())
