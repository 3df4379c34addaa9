"""Where the ground station keeps what it computed once, for the next command on this machine:
the NMPC's functions compiled to machine code (:mod:`gcs_planner.nmpc.compiled`) and autopilot
logs as imported (:func:`gcs_planner.log.importer.as_recording`).

The directory is ``$GCS_PLANNER_CACHE``, else ``$XDG_CACHE_HOME/gcs-planner``, else
``~/.cache/gcs-planner``: the user's own (it holds machine code the planner loads).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["CACHE_ENV", "cache_dir"]

#: The environment variable that names the cache directory.
CACHE_ENV = "GCS_PLANNER_CACHE"


def cache_dir() -> Path:
    """The cache directory (module docstring); it may not exist yet."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "gcs-planner"
