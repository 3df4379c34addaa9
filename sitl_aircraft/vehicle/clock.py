"""The vehicle's clocks: the pacing of vehicle time, and the wall clock it is paced against.

Vehicle time is simulated UTC (UNIX s) advancing in physics steps of ``dt``; ``time_boot_ms``
counts from the start.  Three pacings (:class:`Clock`):

* ``speedup X`` -- vehicle time runs X times wall time.
* ``lockstep`` -- as fast as the CPU allows while the plans cover the next stretch, up to
  ``min(newest.next_due, coverage_end - lookahead)``; there the clock *holds* and waits for the
  next plan.  While holding the vehicle sends HEARTBEAT, SYSTEM_TIME and HALE_STATE (flag
  LOCKSTEP_HOLD) once per wall second, and once at once when the hold starts.  If no plan
  arrives within ``grace`` wall seconds the failsafe LOITER takes over and the clock runs at
  ``failsafe_speedup`` times wall time until the next valid plan (then lockstep resumes).  With
  the same inputs (plans with the same contents) a lockstep run is bit-for-bit repeatable.
* ``free-run`` -- lockstep that never waits (benchmarks, offline runs without a planner).

Wall time comes from a :class:`WallClock` handed to the vehicle: :class:`MonotonicClock` in
production, :class:`ManualClock` in tests (wall time then moves only when the test says so,
so grace periods, heartbeat timeouts and paced flight need no wall-time windows).
:class:`Pacer` holds the run-time state of the pacing (hold, paced fallback).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Protocol, TypeVar

from ..params import ConfigError

__all__ = ["Clock", "WallClock", "MonotonicClock", "ManualClock", "Pacer", "IdleStep", "TextLimiter"]

T = TypeVar("T")


@dataclass(frozen=True)
class Clock:
    """Pacing of vehicle time: ``kind`` "speedup" (``speedup`` x wall time), "lockstep" or "free"."""

    kind: str
    speedup: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("speedup", "lockstep", "free"):
            raise ConfigError(f"unknown clock {self.kind!r}")
        if not (self.speedup > 0.0 and math.isfinite(self.speedup)):
            raise ConfigError(f"speedup must be a positive number, got {self.speedup}")

    @classmethod
    def paced(cls, speedup: float) -> "Clock":
        return cls("speedup", float(speedup))

    @classmethod
    def lockstep(cls) -> "Clock":
        return cls("lockstep")

    @classmethod
    def free_run(cls) -> "Clock":
        return cls("free")


# ---------------------------------------------------------------------------------------------
# wall clocks
# ---------------------------------------------------------------------------------------------
class WallClock(Protocol):
    """Monotonic wall time for the vehicle, and the way it waits for input."""

    def now(self) -> float:
        """Monotonic wall time, s."""
        ...

    def wait(self, timeout: float, receive: Callable[[float], T]) -> T:
        """Wait up to ``timeout`` wall seconds for input: ``receive(t)`` blocks up to ``t``
        real seconds for the first datagram and returns what it read."""
        ...


class MonotonicClock:
    """The real wall clock (``time.monotonic``); waiting blocks on the socket."""

    def now(self) -> float:
        return time.monotonic()

    def wait(self, timeout: float, receive: Callable[[float], T]) -> T:
        return receive(timeout)


class ManualClock:
    """Wall time that moves only by :meth:`advance` (tests; thread-safe).

    :meth:`wait` never moves the time: it looks for datagrams for at most ``poll`` real
    seconds and returns, so a vehicle thread stays responsive to its link and to
    :meth:`advance` from the test's thread.
    """

    def __init__(self, start: float = 0.0, *, poll: float = 0.002) -> None:
        self._t = float(start)
        self._lock = threading.Lock()
        self.poll = float(poll)

    def now(self) -> float:
        with self._lock:
            return self._t

    def advance(self, seconds: float) -> float:
        """Move wall time on by ``seconds`` (>= 0); returns the new time."""
        if not (seconds >= 0.0 and math.isfinite(seconds)):
            raise ValueError(f"a manual clock only moves forward, got {seconds}")
        with self._lock:
            self._t += seconds
            return self._t

    def wait(self, timeout: float, receive: Callable[[float], T]) -> T:
        return receive(min(max(timeout, 0.0), self.poll))


class TextLimiter:
    """Token bucket in wall time (STATUSTEXT: ``burst`` texts, then ``rate`` per wall second)."""

    def __init__(self, wall: WallClock, burst: float = 20.0, rate: float = 10.0) -> None:
        self.wall = wall
        self.tokens, self.burst, self.rate, self.last = burst, burst, rate, wall.now()

    def take(self) -> bool:
        now = self.wall.now()
        self.tokens = min(self.burst, self.tokens + (now - self.last) * self.rate)
        self.last = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


# ---------------------------------------------------------------------------------------------
# pacing state
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class IdleStep:
    """What the vehicle does when it may not fly a step now: send the hold telemetry, then enter
    the failsafe and :meth:`Pacer.fall_back` (the lockstep grace ran out), or wait ``wait`` wall
    seconds for datagrams."""

    send_hold: bool = False
    grace_out: bool = False
    wait: float = 0.0


class Pacer:
    """Run-time state of a :class:`Clock`: how many steps may be flown now, the lockstep hold and
    the paced fallback after the grace ran out.  Steps are counted as ``k`` (done so far)."""

    def __init__(self, clock: Clock, wall: WallClock, dt: float, failsafe_speedup: float) -> None:
        self.clock = clock
        self.wall = wall
        self.dt = dt
        self.failsafe_speedup = failsafe_speedup
        self.holding = False  # lockstep: the clock holds, waiting for a plan
        self.ls_paced = False  # lockstep after the grace ran out: paced at failsafe_speedup
        self._hold_wall = 0.0
        self._hold_tick = 0.0
        self._grace_out_wall = 0.0
        self._wall0 = 0.0
        self._k0 = 0

    @property
    def kind(self) -> str:
        return self.clock.kind

    @property
    def paced(self) -> bool:
        """Vehicle time follows wall time (speedup, or lockstep after the grace ran out)."""
        return self.clock.kind == "speedup" or self.ls_paced

    @property
    def speed(self) -> float:
        """The pace when :attr:`paced`, x wall time."""
        return self.clock.speedup if self.clock.kind == "speedup" else self.failsafe_speedup

    def start(self, k: int) -> None:
        """The run starts (``k`` steps done): paced time counts from now."""
        self._wall0, self._k0 = self.wall.now(), k

    def allowed_steps(self, k: int, remaining: int, hold_steps: Callable[[], int]) -> int:
        """Steps that may be flown now; ``hold_steps()`` is the lockstep room up to the hold."""
        kind = self.clock.kind
        if kind == "free":
            return min(remaining, 600)
        if self.paced:
            x = self.speed
            due = int(math.floor((self.wall.now() - self._wall0) * x / self.dt + 1e-9)) - (k - self._k0)
            cap = max(1, int(0.02 * x / self.dt))
            return min(due, remaining, cap)
        return min(hold_steps(), remaining, 600)

    def idle(self, k: int, grace: float) -> IdleStep:
        """Nothing to fly now (``k`` steps done): what to do (see :class:`IdleStep`)."""
        now = self.wall.now()
        if self.paced:
            next_wall = self._wall0 + (k - self._k0 + 1) * self.dt / self.speed
            return IdleStep(wait=min(max(next_wall - now, 0.0), 0.1))
        send = False
        if not self.holding:
            self.holding = True
            self._hold_wall = now
            self._hold_tick = now
            send = True
        elif now - self._hold_tick >= 1.0:
            self._hold_tick = now
            send = True
        if now - self._hold_wall > grace:
            self._grace_out_wall = now
            return IdleStep(send_hold=send, grace_out=True)
        return IdleStep(send_hold=send, wait=min(0.1, max(0.0, self._hold_tick + 1.0 - now)))

    def fall_back(self, k: int) -> None:
        """After :meth:`idle` said ``grace_out`` (and the failsafe was entered): run paced at
        ``failsafe_speedup`` from the instant the grace ran out, ``k`` steps done."""
        self.ls_paced = True
        self.holding = False
        self._wall0, self._k0 = self._grace_out_wall, k

    def plan_accepted(self) -> None:
        """A valid plan arrived: lockstep (again), no hold."""
        self.ls_paced = False
        self.holding = False

    def gcs_wall_limit(self, gcs_timeout: float, grace: float) -> float:
        """Wall seconds without a ground-station heartbeat that make it lost once
        ``gcs_timeout`` vehicle seconds passed too: ``grace`` while lockstep waits on the
        planner, else ``gcs_timeout`` itself (paced at any speedup, lockstep after the grace ran
        out, free run), so a ground station heartbeating once per wall second is never lost
        because vehicle time runs fast."""
        if self.clock.kind == "lockstep" and not self.ls_paced:
            return grace
        return gcs_timeout
