"""The simulated solar HALE aircraft: model, simulation and MAVLink autopilot.

``__version__`` is the installed distribution's (``hale-gcs``, the same as ``gcs_planner``'s),
read from its metadata on first use.
"""

import os
from typing import Any

# The problems solved here are small and sparse (10^3-10^5 unknowns): OpenBLAS threads (CasADi's
# IPOPT and MUMPS, numpy) only spin beside the solve and the run's other processes; measured on 2
# cores, a 4 h day optimum took 47 s wall and 51 s CPU with one thread against 51 s and 81 s with
# its default of one a core (benchmarks/bench_threads.py).  One thread, unless the environment
# says otherwise; set before CasADi or numpy is loaded (``import gcs_planner`` imports this
# package first), as every command of the project does.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__all__ = ["__version__"]


def __getattr__(name: str) -> Any:
    """``__version__`` from the installed metadata (PEP 562: ``import sitl_aircraft`` stays light)."""
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("hale-gcs")
        except PackageNotFoundError:  # run from a source tree that is not installed
            return "unknown"
    raise AttributeError(f"module 'sitl_aircraft' has no attribute {name!r}")
