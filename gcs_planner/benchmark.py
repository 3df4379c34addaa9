"""``gcs-planner benchmark``: a full-day rehearsal timed against the plain loop, in one run.

The machine this runs on is shared and noisy, so a wall time means something only next to a
baseline measured in the same run: the benchmark flies the two plain receding-horizon loops
(:mod:`gcs_planner.nmpc.plain_loop`: no SITL, no MAVLink, no recording; the product's NLP with a
primal warm start, and the well-warm-started one: implicit Euler, primal and dual values
shifted, IPOPT at tol 1e-6 from mu 1e-5) and then the product's rehearsal (vehicle subprocess, signed MAVLink, state
prediction, failure policy, MCAP recording) over the same day, and prints the ratio of their
wall times with the rehearsal's solve times, failures and end-of-day battery.  The rehearsal
runs the NMPC's functions compiled (:mod:`gcs_planner.nmpc.compiled`; where this machine has
not compiled them yet, the rehearsal does first and its ``nmpc_compile_s`` is left out of its
wall time); the plain loop is plain CasADi, on its virtual machine.

Targets (the exit status is 1 when one is missed): the rehearsal at most
:data:`TARGET_RATIO` of the plain loop's wall time and :data:`TARGET_RATIO_WARM` of the
warm-started one's, solve p95 at most :data:`TARGET_P95_S`, no
unrecovered solver failure, and for the 24 h winter day a battery of at least
:data:`TARGET_E_END_MJ` at the end (the paper: 33.98 MJ).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

__all__ = [
    "TARGET_RATIO",
    "TARGET_RATIO_WARM",
    "TARGET_P95_S",
    "TARGET_E_END_MJ",
    "run_benchmark",
    "verdict",
    "print_benchmark",
]

#: The rehearsal's wall time over the plain loop's, at most.
TARGET_RATIO = 0.66
#: The rehearsal's wall time over the well-warm-started plain loop's, at most (a real-time NMPC's
#: target: the product's IPOPT NMPC does not reach it yet).
TARGET_RATIO_WARM = 0.30
#: The rehearsal's 95th percentile of the solve wall time, s, at most.
TARGET_P95_S = 0.150
#: Battery at the end of the 24 h winter day in the loop, MJ, at least.
TARGET_E_END_MJ = 33.6


def run_benchmark(
    season: str = "winter", hours: float = 24.0, out: Path = Path("logs"), plain: bool = True, scheme: str = "ipopt"
) -> dict[str, Any]:
    """Fly the plain loops (unless ``plain`` is False) and the rehearsal (its NMPC's warm re-plans
    by ``scheme``, :data:`gcs_planner.nmpc.config.SCHEMES`); return the summaries, the ratios and
    the verdict of each target."""
    from gcs_planner.nmpc.config import NmpcConfig
    from gcs_planner.nmpc.plain_loop import plain_day
    from gcs_planner.run_settings import RehearsalConfig
    from gcs_planner.runs.rehearse import rehearse

    res: dict[str, Any] = {"season": season, "hours": hours, "scheme": scheme}
    if plain:
        res["plain"] = plain_day(season, hours).summary()
        res["plain_warm"] = plain_day(season, hours, warm=True).summary()
    tic = time.perf_counter()
    s = rehearse(
        RehearsalConfig(
            season=season,
            planner="nmpc",
            hours=hours,
            out_dir=out,
            progress=False,
            compile_nmpc=True,
            nmpc_config=NmpcConfig(scheme=scheme),
        )
    )
    res["rehearsal_wall_s"] = time.perf_counter() - tic - s["nmpc_compile_s"]
    res["rehearsal"] = s
    if plain:
        res["ratio"] = res["rehearsal_wall_s"] / res["plain"]["wall_s"]
        res["ratio_warm"] = res["rehearsal_wall_s"] / res["plain_warm"]["wall_s"]
    res["checks"] = verdict(s, res.get("ratio"), season, hours, res.get("ratio_warm"))
    res["ok"] = all(res["checks"].values())
    return res


def verdict(
    s: dict[str, Any], ratio: float | None, season: str, hours: float, ratio_warm: float | None = None
) -> dict[str, bool]:
    """Each target met or not, for the rehearsal's summary ``s`` and the wall-time ratios to the
    plain loop ``ratio`` and to the warm-started one ``ratio_warm`` (None: not flown); the energy
    target only for the 24 h winter day."""
    checks = {
        "no_unrecovered_failure": s["n_unrecovered"] == 0 and not s["interrupted"] and not s.get("aborted"),
        "solve_p95": s["solve_s_p95"] <= TARGET_P95_S,
    }
    if ratio is not None:
        checks["ratio"] = ratio <= TARGET_RATIO
    if ratio_warm is not None:
        checks["ratio_warm"] = ratio_warm <= TARGET_RATIO_WARM
    if (season, hours) == ("winter", 24.0):
        checks["E_end"] = s["E_end_MJ"] >= TARGET_E_END_MJ
    return checks


def _mark(ok: bool | None) -> str:
    return "" if ok is None else ("  ok" if ok else "  MISSED")


def print_benchmark(r: dict[str, Any]) -> None:
    s, c = r["rehearsal"], r["checks"]
    print(f"Benchmark: {r['hours']:g} h {r['season']}, NMPC ({r.get('scheme', 'ipopt')})")
    if s.get("nmpc_compiled"):
        how = (
            f"compiled in this run, {s['nmpc_compile_s']:.0f} s, not timed"
            if s.get("nmpc_compile_s")
            else "compiled before"
        )
        print(f"  NMPC functions: compiled ({how})")
    else:
        print("  NMPC functions: CasADi's virtual machine (no C compiler, or compiling failed: see the warning)")
    if "plain" in r:
        pl = r["plain"]
        print(
            f"  plain loop (plain CasADi; no SITL, no link, no recording): {pl['wall_s']:7.1f} s wall, "
            f"{pl['n_solves']} solves, {pl['iter_mean']:.1f} iterations mean, solve p50 {pl['solve_s_p50'] * 1e3:.0f} "
            f"ms, p95 {pl['solve_s_p95'] * 1e3:.0f} ms, battery at the end {pl['E_end_MJ']:.2f} MJ"
        )
    if "plain_warm" in r:
        pw = r["plain_warm"]
        print(
            f"  warm-started plain loop (implicit Euler, primal + dual shifted, tol 1e-6): {pw['wall_s']:7.1f} s wall,"
            f" {pw['n_solves']} solves, {pw['iter_mean']:.1f} iterations mean, solve p50 {pw['solve_s_p50'] * 1e3:.0f}"
            f" ms, p95 {pw['solve_s_p95'] * 1e3:.0f} ms, battery at the end {pw['E_end_MJ']:.2f} MJ"
        )
    print(f"  rehearsal (SITL, signed MAVLink, recording): {r['rehearsal_wall_s']:7.1f} s wall")
    if "ratio" in r:
        print(f"  ratio rehearsal / plain   {r['ratio']:8.3f}     (target <= {TARGET_RATIO}){_mark(c.get('ratio'))}")
    if "ratio_warm" in r:
        print(
            f"  ratio rehearsal / warm    {r['ratio_warm']:8.3f}     (target <= {TARGET_RATIO_WARM})"
            f"{_mark(c.get('ratio_warm'))}"
        )
    print(f"  solve time p50            {s['solve_s_p50'] * 1e3:8.1f} ms")
    print(
        f"  solve time p95            {s['solve_s_p95'] * 1e3:8.1f} ms  (target <= {TARGET_P95_S * 1e3:.0f} "
        f"ms){_mark(c['solve_p95'])}"
    )
    print(f"  solve time max            {s['solve_s_max'] * 1e3:8.1f} ms")
    print(f"  iterations mean / max     {s['iterations_mean']:8.1f} / {s['iterations_max']}")
    print(
        f"  solves / failed first try {s['n_solves']} / {s['n_failed']}  (unrecovered: {s['n_unrecovered']})"
        f"{_mark(c['no_unrecovered_failure'])}"
    )
    print(f"  frames over the link      {s['frames_rx'] + s['frames_tx']} ({s['frames_per_s']:.0f} per wall second)")
    print(
        f"  link CPU (receive, verify, decode, record) {s['link_cpu_s']:6.1f} s"
        f" ({1e6 * s['link_cpu_s'] / max(s['frames_rx'], 1):.0f} us a frame received)"
    )
    print(f"  recording                 {s['mcap_bytes'] / 1e6:8.2f} MB  {s['mcap']}")
    target = f"  (target >= {TARGET_E_END_MJ} MJ){_mark(c['E_end'])}" if "E_end" in c else ""
    print(f"  battery at the end        {s['E_end_MJ']:8.2f} MJ{target}")
