"""The ground station: plans for a solar HALE aircraft over MAVLink and records every run.

* ``loop`` -- the planner loop (every 80 s of vehicle time: predict, plan, uplink, record) and
  its one failure policy; ``link`` / ``memory_link`` -- the vehicle over MAVLink 2/UDP, or in
  process (the standalone NMPC runs the same loop on it).
* ``planners`` -- the NMPC (``nmpc``: problem, transcription, solver, warm start) and the
  paper's baselines (``planners.baselines``), one interface; ``planning_config`` -- the timing
  grid, the station and the NMPC settings.
* ``log`` -- topics, MCAP writer and reader, run configuration, flight loader.
* ``tools`` -- replay, export, report.  ``rehearse`` -- a rehearsal or a live flight end to end;
  ``cli`` -- the ``gcs-planner`` command.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

try:
    __version__: str = _version("hale-gcs")
except PackageNotFoundError:  # run from a source tree that is not installed
    __version__ = "unknown"
