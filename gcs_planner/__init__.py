"""The ground station: plans for a solar HALE aircraft over MAVLink and records every run.

The public Python API (:mod:`gcs_planner.api`, imported on first use so that ``import
gcs_planner`` stays fast and loads neither CasADi nor pandas):

* :func:`load` -- a recording decoded into numpy tables (SI units);
  :func:`dataframes` -- its states, solves, plans and events as pandas DataFrames;
* :func:`trim` -- the minimum-power orbit (paper eq. 28); :func:`baseline` -- the paper's
  orbit and state-machine days with the model alone;
* :func:`run_rehearsal` -- a day in the loop with the SITL vehicle, recorded;
  :func:`forecast_from` -- will the battery last the night, from a recorded state;
* ``__version__`` -- the installed version (``gcs-planner --version``).

The modules: ``loop`` (the 80 s planner loop and its failure policy), ``link`` /
``memory_link`` (the vehicle over MAVLink 2/UDP or in process), ``planners`` and ``nmpc``,
``planning_config``, ``log`` (topics, MCAP writer and reader, run configuration, flight
loader), ``tools`` (replay, export, report), ``forecast``, ``sweep``, ``dayopt``, ``rehearse``
and ``cli`` (the ``gcs-planner`` command).
"""

import os
from typing import Any

# The problems solved here are small and sparse (10^3-10^5 unknowns): OpenBLAS threads (CasADi's
# IPOPT and MUMPS, numpy) only spin beside the solve and the run's other processes; measured on 2
# cores, a 4 h day optimum took 47 s wall and 51 s CPU with one thread against 51 s and 81 s with
# its default of one a core (benchmarks/bench_threads.py).  One thread, unless the environment
# says otherwise; set before CasADi or numpy is loaded, as every command of the project does.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: The public functions, all from :mod:`gcs_planner.api`.
_API = ("load", "dataframes", "trim", "baseline", "run_rehearsal", "forecast_from")

__all__ = ["__version__", "baseline", "dataframes", "forecast_from", "load", "run_rehearsal", "trim"]


def __getattr__(name: str) -> Any:
    """``__version__`` and the API functions, imported from :mod:`gcs_planner.api` on first use
    (PEP 562; their names are no submodule's, so importing a submodule never hides one)."""
    if name == "__version__":  # the installed distribution's, read on first use
        from sitl_aircraft import __version__

        return __version__
    if name in _API:
        from gcs_planner import api

        return getattr(api, name)
    raise AttributeError(f"module 'gcs_planner' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), "__version__", *_API})
