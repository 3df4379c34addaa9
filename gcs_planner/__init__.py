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

from typing import Any

import sitl_aircraft  # noqa: F401  (first: its import sets OpenBLAS to one thread before CasADi or numpy loads)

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
