"""The NMPC solver in a process of its own, for the loops that have a MAVLink link to keep.

In a rehearsal or a flight the ground station's one process would otherwise do two things at
once on one interpreter: solve (IPOPT, in C++) and handle the link (receive, verify, decode and
record about 430 frames a period, in Python, some 30 ms).  The link cannot run on a thread
beside the solve: CasADi releases Python's lock during a solve but takes it back for every
function evaluation (its interrupt check), and while another thread runs Python each such take
waits for the interpreter's switch interval (``benchmarks/bench_solver_thread.py``).  So the solves ran the link in
their IPOPT callback, and every solve's wall time carried the period's telemetry.

:class:`SolverProcess` is an :class:`~gcs_planner.nmpc.solver.NmpcSolver` (the same one, built
once, warm-started the same way: its results are the in-process solver's to the last digit) in
a child process, behind the same ``solve`` / ``solve_cold`` calls.  While the child solves,
the calling thread runs :attr:`SolverProcess.on_iteration` (the loop's link drain), so
telemetry is recorded while a solve runs as before, on the other core.

The child ends with its parent (it is a daemon, reads end-of-file when the parent's end of the
pipe goes, and gets SIGTERM on Linux when the parent dies) and ignores Ctrl-C (the parent
stops the run).  A child that dies (a crash inside the solver) is reported as a failed solve
(:class:`~gcs_planner.nmpc.solver.NmpcError`, so the loop's failure policy flies the fallback),
and the next call starts a new one.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import time
import traceback
from typing import Any

from gcs_planner.nmpc.compiled import COMPILE_TIMEOUT_S, cache_dir
from gcs_planner.nmpc.config import NmpcConfig
from gcs_planner.nmpc.fit import fit_to_aircraft
from gcs_planner.nmpc.solver import NmpcError, NmpcSolution
from sitl_aircraft.mission import Station, TimingGrid
from sitl_aircraft.params import AircraftParams
from sitl_aircraft.sun import SunTable

__all__ = ["SolverProcess", "WAIT_S"]

log = logging.getLogger(__name__)

#: Wall seconds between two calls of ``on_iteration`` while the child solves (the loop's drain
#: rate-limits itself further, ``gcs_planner.loop.DRAIN_PERIOD_S``).
WAIT_S = 0.002
#: Wall seconds a new child may take to import CasADi and build the NLP (and, asked to compile
#: its functions, that too: :data:`gcs_planner.nmpc.compiled.COMPILE_TIMEOUT_S` more).
START_TIMEOUT_S = 120.0


def _serve(
    conn: Any,
    parent_pid: int,
    params: AircraftParams,
    config: NmpcConfig,
    grid: TimingGrid,
    station: Station,
    compile: bool = False,
) -> None:
    """The child: build the solver, then answer ``("sun", table)``, ``("solve", args)``,
    ``("solve_cold", args)`` and ``("close",)`` until the parent goes."""
    from gcs_planner.child_process import die_with_parent
    from gcs_planner.nmpc.rti import make_nmpc_solver

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent_pid)
    try:
        solver = make_nmpc_solver(
            params,
            config,
            grid=grid,
            station=station,
            iteration_callback=False,
            compile=compile,
            on_compile=lambda: conn.send(("compiling", str(cache_dir()))),
        )
    except NmpcError as exc:
        conn.send(("error", str(exc)))
        return
    conn.send(("ready", (str(solver.library) if solver.library is not None else None, solver.compile_s)))
    sun: SunTable | None = None
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        kind = msg[0]
        if kind == "close":
            return
        if kind == "sun":
            sun = msg[1]
            continue
        try:
            if sun is None:
                raise NmpcError("no sun table sent before the solve")
            x0, u_prev, t0, h0, warm, wind = msg[1]
            sol = (
                solver.solve(x0, u_prev, t0, sun, h0, warm=warm, wind=wind)
                if kind == "solve"
                else solver.solve_cold(x0, u_prev, t0, sun, h0, wind=wind)
            )
            reply: tuple[str, Any] = ("ok", sol)
        except NmpcError as exc:
            reply = ("error", str(exc))
        except Exception:  # noqa: BLE001 - a bug in the solver: the parent reports it with this traceback
            reply = ("bug", traceback.format_exc())
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):
            return


class SolverProcess:
    """An :class:`~gcs_planner.nmpc.solver.NmpcSolver` for ``params``, ``config``, ``grid`` and
    ``station`` in a child process (module docstring).  ``solve`` and ``solve_cold`` take the
    solver's arguments; ``solve_s`` of a solution is the wall time of the whole call, the
    round trip to the child included.  ``compile``: the child compiles the NLP's functions
    when this machine has no compiled library of them yet (:mod:`gcs_planner.nmpc.compiled`;
    ``on_compile`` is called with the cache directory when it starts);
    :attr:`library` is the one the child uses (None: CasADi's virtual machine)."""

    def __init__(
        self,
        params: AircraftParams,
        config: NmpcConfig | None = None,
        *,
        grid: TimingGrid | None = None,
        station: Station | None = None,
        compile: bool = False,
        on_compile: Any = None,
    ) -> None:
        self.params = params
        self.compile = compile
        self.on_compile = on_compile  # called with the cache directory when the child starts compiling
        self.library: str | None = None
        self.compile_s = 0.0  # wall s the first child spent compiling
        self.grid = grid or TimingGrid()
        self.station = station or Station.of(params)
        self.config = fit_to_aircraft(
            config or NmpcConfig(), params, self.grid, self.station
        )  # as the child's solver fits it
        self.on_iteration: Any = None  # called with no arguments while the child solves (None: nothing)
        self.iteration_hook_errors = 0
        self.n_starts = 0
        self._ctx = multiprocessing.get_context("spawn")
        self._proc: Any = None
        self._conn: Any = None
        self._sun_sent: int | None = None
        self._start()

    # ------------------------------------------------------------------------------- the child
    def _start(self) -> None:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(
            target=_serve,
            args=(child, os.getpid(), self.params, self.config, self.grid, self.station, self.compile),
            name="nmpc-solver",
            daemon=True,
        )
        proc.start()
        child.close()
        self._proc, self._conn, self._sun_sent = proc, parent, None
        self.n_starts += 1
        timeout = START_TIMEOUT_S + (COMPILE_TIMEOUT_S if self.compile else 0.0)
        if not parent.poll(timeout):
            self._stop()
            raise NmpcError(f"the NMPC solver process did not start within {timeout:.0f} s")
        try:
            tag, val = parent.recv()
            if tag == "compiling":  # then the answer comes after the compile
                if self.on_compile is not None:
                    self.on_compile(val)
                if not parent.poll(timeout):
                    self._stop()
                    raise NmpcError(f"the NMPC solver process did not compile its functions within {timeout:.0f} s")
                tag, val = parent.recv()
        except (EOFError, OSError) as exc:
            self._stop()
            raise NmpcError(f"the NMPC solver process ended while starting (exit code {proc.exitcode})") from exc
        if tag != "ready":
            self._stop()
            raise NmpcError(val)
        self.library, compile_s = val
        self.compile_s = self.compile_s or compile_s

    def _stop(self) -> None:
        if self._conn is not None:
            self._conn.close()
        if self._proc is not None:
            self._proc.join(1.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(1.0)
        self._proc = self._conn = None

    def close(self) -> None:
        """End the child (idempotent)."""
        if self._conn is not None:
            try:
                self._conn.send(("close",))
            except (BrokenPipeError, OSError):
                pass
        self._stop()

    def __enter__(self) -> "SolverProcess":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------------------- solving
    def solve(
        self,
        x0: Any,
        u_prev: Any,
        t0: float,
        sun_table: SunTable,
        h0: float | None = None,
        warm: Any = None,
        wind: tuple[float, float] = (0.0, 0.0),
    ) -> NmpcSolution:
        """:meth:`NmpcSolver.solve <gcs_planner.nmpc.solver.NmpcSolver.solve>` in the child."""
        return self._call("solve", (x0, u_prev, t0, h0, warm, tuple(wind)), sun_table)

    def solve_cold(
        self,
        x0: Any,
        u_prev: Any,
        t0: float,
        sun_table: SunTable,
        h0: float | None = None,
        wind: tuple[float, float] = (0.0, 0.0),
    ) -> NmpcSolution:
        """:meth:`NmpcSolver.solve_cold <gcs_planner.nmpc.solver.NmpcSolver.solve_cold>` in the child."""
        return self._call("solve_cold", (x0, u_prev, t0, h0, None, tuple(wind)), sun_table)

    def _call(self, kind: str, args: tuple[Any, ...], sun_table: SunTable) -> NmpcSolution:
        tic = time.perf_counter()
        if self._proc is None or not self._proc.is_alive():
            self._stop()
            self._start()  # after a crash: a new child (about a second)
        try:
            if self._sun_sent != id(sun_table):
                self._conn.send(("sun", sun_table))
                self._sun_sent = id(sun_table)
            self._conn.send((kind, args))
            tag, val = self._receive()
        except (EOFError, BrokenPipeError, OSError) as exc:
            code = self._proc.exitcode if self._proc is not None else None
            self._stop()
            raise NmpcError(
                f"the NMPC solver process ended during a solve (exit code {code}); the next solve starts a new one"
            ) from exc
        if tag == "error":
            raise NmpcError(val)
        if tag == "bug":
            raise RuntimeError(f"bug in the NMPC solver process:\n{val}")
        val.solve_s = time.perf_counter() - tic
        return val

    def _receive(self) -> tuple[str, Any]:
        """The child's answer; ``on_iteration`` runs while it is not there yet."""
        conn = self._conn
        while not conn.poll(WAIT_S):
            fn = self.on_iteration
            if fn is not None:
                try:
                    fn()
                except Exception:  # noqa: BLE001 - a bug in the hook must not stop the solve
                    self.iteration_hook_errors += 1
                    log.exception("bug in the NMPC wait hook")
            if not self._proc.is_alive() and not conn.poll(0):
                raise EOFError("the solver process is gone")
        return conn.recv()
