"""Real-time factor of the SITL vehicle: a 24 h day flying the LOITER orbit with full telemetry.

The vehicle runs in free-run lockstep (never waits for a plan, so it measures the vehicle
alone) and encodes and sends every telemetry stream at its default simulated-time rate to a
UDP sink on localhost.  Prints the real-time factor, CPU seconds per simulated hour and the
frames sent.  Usage::

    .venv/bin/python benchmarks/bench_sitl.py [--hours 24] [--season winter]
"""

from __future__ import annotations

import argparse
import socket
import threading
import time

from sitl_aircraft.link import Link
from sitl_aircraft.mission import SEASONS, dawn_utc, season
from sitl_aircraft.vehicle import COMPONENT_ID, Clock, Vehicle, VehicleConfig, VehicleModel


def _drain(sock: socket.socket, stop: threading.Event, counter: list[int]) -> None:
    sock.settimeout(0.1)
    while not stop.is_set():
        try:
            sock.recv(65535)
            counter[0] += 1
        except socket.timeout:
            continue
        except OSError:
            return


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--season", choices=list(SEASONS), default="winter")
    args = ap.parse_args()
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    stop, counter = threading.Event(), [0]
    th = threading.Thread(target=_drain, args=(sink, stop, counter), daemon=True)
    th.start()
    tic = time.perf_counter()
    cfg = VehicleConfig()
    model = VehicleModel(cfg)
    t0 = dawn_utc(season(args.season), model.params.site)
    with Link(f"udpout:127.0.0.1:{sink.getsockname()[1]}", source_system=1, source_component=COMPONENT_ID) as link:
        vehicle = Vehicle(cfg, link, start=t0, clock=Clock.free_run(), hours=args.hours, model=model)
        setup = time.perf_counter() - tic
        vehicle.ap.set_mode(12, float(vehicle.xa[2]))  # LOITER: the orbit all day
        s = vehicle.run()
    time.sleep(0.2)
    stop.set()
    th.join()
    sink.close()
    print(f"simulated {s.sim_seconds / 3600:.1f} h ({s.steps} steps of {cfg.dt:g} s) flying LOITER, {args.season}")
    print(f"setup (trim, closed loops, sun table): {setup:.2f} s")
    print(f"wall {s.wall_seconds:.2f} s  ->  real-time factor {s.real_time_factor:.0f}x (target >= 2000x)")
    print(f"CPU  {s.cpu_seconds:.2f} s  ->  {s.cpu_seconds / (s.sim_seconds / 3600):.3f} CPU s per simulated hour")
    print(
        f"telemetry frames sent {s.frames_sent} ({s.frames_sent / s.sim_seconds:.1f} per simulated s), received by "
        f"the sink {counter[0]}"
    )
    print(f"end: battery {s.final_state[6] / 1e6:.2f} MJ, altitude {s.final_state[2]:.0f} m, mode {s.mode}")


if __name__ == "__main__":
    main()
