"""The simulated solar HALE aircraft: model, simulation and MAVLink autopilot.

``__version__`` is the installed distribution's (``hale-gcs``, the same as ``gcs_planner``'s).
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

try:
    __version__: str = _version("hale-gcs")
except PackageNotFoundError:  # run from a source tree that is not installed
    __version__ = "unknown"

__all__ = ["__version__"]
