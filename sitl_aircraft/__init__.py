"""The simulated solar HALE aircraft: model, simulation and MAVLink autopilot.

``__version__`` is the installed distribution's (``hale-gcs``, the same as ``gcs_planner``'s),
read from its metadata on first use.
"""

from typing import Any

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
