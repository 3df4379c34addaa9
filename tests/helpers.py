"""Helpers shared by the tests (import as ``from helpers import ...``; tests/ is on the path)."""

from __future__ import annotations

import json
import os
import random
import socket
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import pytest

from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import PLAN_TOPIC, SOLVE_TOPIC, STATE_TOPIC

T = TypeVar("T")

#: Fields that are wall-clock facts, not results: solve times, and whether the vehicle got to
#: a hold point before the next plan did (it then repeats the held state once per wall second).
WALL_FIELDS = ("solve_s", "total_s", "wall_solve_s", "holding")


def flight_content(path: Path, topics: tuple[str, ...] = (STATE_TOPIC, PLAN_TOPIC, SOLVE_TOPIC)) -> dict[str, list]:
    """What a lockstep run must repeat exactly: per topic, the (log time, payload) pairs without
    the wall-clock fields, a hold's repeats of one state kept once."""
    out: dict[str, list] = {t: [] for t in topics}
    for m in open_recording(path).iter_messages(list(topics)):
        item = (m.log_time_ns, {k: v for k, v in m.json().items() if k not in WALL_FIELDS})
        if not (m.topic == STATE_TOPIC and out[STATE_TOPIC] and out[STATE_TOPIC][-1] == item):
            out[m.topic].append(item)
    return out


def run_once(tmp_path_factory: pytest.TempPathFactory, name: str, make: Callable[[Path], T]) -> T:
    """``make(directory)`` once for the whole test run, its JSON-able result shared by every
    xdist worker (each worker would otherwise fly the same rehearsal or import the same log
    again): the first worker to get the lock makes it in a directory of the run's own temporary
    root, the others wait for it and read its result.  Without xdist, once a session.  The
    files made are shared: tests only read them (a test that changes one copies it first)."""
    import fcntl

    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # shared by the run's workers
    d = root / f"once-{name}"
    with open(root / f"once-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = d / "result.json"
        if done.exists():
            return json.loads(done.read_text())
        d.mkdir(exist_ok=True)
        result = make(d)
        done.write_text(json.dumps(result))
        return result


def count_sun_computes(monkeypatch: pytest.MonkeyPatch, cache: Path) -> list[tuple[float, float]]:
    """Sun tables kept in ``cache``, and the (t_start, step) of each one computed with pvlib from
    now on (sitl_aircraft.sun.SunTable._compute), in the returned list."""
    from sitl_aircraft import sun

    monkeypatch.setenv(sun.CACHE_ENV, str(cache))
    computed: list[tuple[float, float]] = []
    real = sun.SunTable._compute.__func__

    def counting(cls, site, solar, t_start, t_end, step):  # noqa: ANN001, ANN202
        computed.append((t_start, step))
        return real(cls, site, solar, t_start, t_end, step)

    monkeypatch.setattr(sun.SunTable, "_compute", classmethod(counting))
    return computed


def children_of(pid: int) -> list[int]:
    """The ids of the processes whose parent is ``pid`` (Linux: /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


def alive(pid: int) -> bool:
    """True while process ``pid`` exists and is not a zombie (Linux: /proc)."""
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _ephemeral_low() -> int:
    """The lowest port the kernel numbers sockets bound to port 0 from (Linux; 32768 elsewhere)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def _free_port(kind: socket.SocketKind) -> int:
    """A port on 127.0.0.1 free right now, drawn below the kernel's ephemeral range: the port a
    test hands to a process it starts stays free until that process binds it, since no socket
    the kernel numbers (every udpout link, every connect) can take it meanwhile; only another
    test's draw can, one chance in about 10^4."""
    low = _ephemeral_low()
    rng = random.SystemRandom()
    for _ in range(200):
        port = rng.randrange(max(1024, low - 12000), low) if low > 3024 else 0
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return int(s.getsockname()[1])
    raise RuntimeError("no free port below the ephemeral range")


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 for a test to give a process (:func:`_free_port`)."""
    return _free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 for a test to give a process (:func:`_free_port`)."""
    return _free_port(socket.SOCK_STREAM)
