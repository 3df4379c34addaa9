"""Hostile traffic for tests and benchmarks: what an outsider sends at a ground station's port.

:func:`hostile_frames` draws frames from a seeded generator: HEARTBEATs spoofing the vehicle
(sysid 1), HALE_STATEs with NaN, inf, 1e38 or a position far off, forged HALE_PLAN_ACKs,
frames signed with a wrong key and the timestamp 2^48 - 10 (the signing lockout), and
garbage.  :class:`Flooder` sends them to a UDP port from a socket of its own, at a given rate,
in a thread; :func:`flood_process` (``python -m gcs_planner.testing.flood PORT``) in a process of its
own, as an outsider would (no share of the ground station's interpreter).
"""

from __future__ import annotations

import argparse
import random
import socket
import subprocess
import sys
import threading
import time

from sitl_aircraft.dialect import hale

__all__ = ["hostile_frames", "Flooder", "flood_process", "LOCKOUT_TIMESTAMP"]

#: The signing timestamp of the lockout attack (10 us units): any later real frame is "older".
LOCKOUT_TIMESTAMP = 2**48 - 10


def _mav(sysid: int = 1, compid: int = 1, key: bytes | None = None, timestamp: int = 0) -> hale.MAVLink:
    m = hale.MAVLink(None, sysid, compid)
    if key is not None:
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.timestamp = timestamp
        m.signing.link_id = 0
    return m


def _state(mav: hale.MAVLink, t_us: int, x: float, h: float, V: float, E: float) -> bytes:
    return bytes(
        mav.hale_state_encode(
            t_us,
            1000,
            x,
            -3000.0,
            h,
            V,
            0.0,
            0.0,
            E,
            0,
            2863,
            -2863,
            0,
            0.5,
            74,
            0.068,
            0.036,
            74,
            0.068,
            0.036,
            15,
            0,
            0,
            0,
            0,
        ).pack(mav)
    )


def hostile_frames(rng: random.Random, n: int, *, t_us: int = 1482329710_000000) -> list[bytes]:
    """``n`` hostile datagrams (each one frame or garbage) around vehicle time ``t_us``."""
    plain = _mav()
    bad = [float("nan"), float("inf"), -float("inf"), 1e38, -1e38]
    out: list[bytes] = []
    for _ in range(n):
        kind = rng.randrange(6)
        t = t_us + rng.randrange(0, 86400_000000)
        if kind == 0:  # the vehicle's heartbeat, spoofed
            out.append(
                bytes(
                    plain.heartbeat_encode(
                        hale.MAV_TYPE_FIXED_WING,
                        hale.MAV_AUTOPILOT_ARDUPILOTMEGA,
                        1,
                        rng.choice([12, 15, 0]),
                        hale.MAV_STATE_ACTIVE,
                    ).pack(plain)
                )
            )
        elif kind == 1:  # absurd states
            v = rng.choice(bad)
            field = rng.randrange(4)
            out.append(_state(plain, t, *[v if i == field else d for i, d in enumerate((0.0, 18288.0, 32.6, 3e7))]))
        elif kind == 2:  # plausible-looking states far from the vehicle
            out.append(
                _state(
                    plain, t, rng.uniform(-9e5, 9e5), rng.uniform(0, 39000), rng.uniform(1, 200), rng.uniform(0, 2e8)
                )
            )
        elif kind == 3:  # forged acknowledgements
            out.append(
                bytes(
                    plain.hale_plan_ack_encode(
                        255,
                        190,
                        rng.randrange(2**32),
                        rng.randrange(10),
                        rng.randrange(20),
                        rng.randrange(2**64),
                        rng.randrange(2**32),
                    ).pack(plain)
                )
            )
        elif kind == 4:  # wrong key, timestamp at the end of time (the lockout)
            forged = _mav(key=bytes(rng.randrange(256) for _ in range(32)), timestamp=LOCKOUT_TIMESTAMP)
            if rng.random() < 0.5:
                out.append(
                    bytes(
                        forged.heartbeat_encode(
                            hale.MAV_TYPE_FIXED_WING, hale.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 15, hale.MAV_STATE_ACTIVE
                        ).pack(forged)
                    )
                )
            else:
                out.append(_state(forged, t, 5e5, 18288.0, 32.6, 1e8))
        else:  # garbage, sometimes with a MAVLink 2 magic byte in front
            g = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280)))
            out.append((b"\xfd" + g) if rng.random() < 0.5 else g)
    return out


class Flooder(threading.Thread):
    """Send ``n`` hostile datagrams (:func:`hostile_frames`, seeded) to ``127.0.0.1:port`` at
    about ``rate`` per second from a port of its own; ``sent`` counts them.  ``stop()`` ends it early."""

    def __init__(
        self, port: int, n: int = 30000, rate: float = 3000.0, seed: int = 11, host: str = "127.0.0.1"
    ) -> None:
        super().__init__(name="flooder", daemon=True)
        self.target = (host, port)
        self.frames = hostile_frames(random.Random(seed), n)
        self.rate = rate
        self.sent = 0
        self._stop_evt = threading.Event()

    def run(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            t0 = time.monotonic()
            for i, f in enumerate(self.frames):
                if self._stop_evt.is_set():
                    return
                ahead = i / self.rate - (time.monotonic() - t0)
                if ahead > 0:
                    time.sleep(ahead)
                try:
                    s.sendto(f, self.target)
                    self.sent += 1
                except OSError:
                    pass

    def stop(self) -> None:
        self._stop_evt.set()


def flood_process(port: int, n: int, rate: float, *, delay_s: float = 0.0, seed: int = 11) -> subprocess.Popen:
    """Start ``python -m gcs_planner.testing.flood`` sending ``n`` hostile datagrams to
    ``127.0.0.1:port`` at ``rate`` per wall second, ``delay_s`` wall seconds after it has drawn
    them; it prints the number sent on stdout when done (``stdout=PIPE``)."""
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs_planner.testing.flood",
            str(port),
            "--n",
            str(n),
            "--rate",
            str(rate),
            "--delay",
            str(delay_s),
            "--seed",
            str(seed),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="send hostile MAVLink datagrams to a UDP port on 127.0.0.1")
    ap.add_argument("port", type=int)
    ap.add_argument("--n", type=int, default=100000, help="datagrams (default 100000)")
    ap.add_argument(
        "--rate", type=float, default=100000 / 7.0, help="datagrams per wall second (default 100000 in 7 s)"
    )
    ap.add_argument("--delay", type=float, default=0.0, help="wall seconds to wait before the first, s")
    ap.add_argument("--seed", type=int, default=11)
    a = ap.parse_args(argv)
    f = Flooder(a.port, n=a.n, rate=a.rate, seed=a.seed)
    time.sleep(max(0.0, a.delay))
    f.run()
    print(f.sent, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
