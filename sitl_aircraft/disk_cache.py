"""Tables the model computes once and keeps on disk: the sun over a span (:mod:`sitl_aircraft.sun`),
a day's sunrise and sunset times (:meth:`sitl_aircraft.sun.SunTable.rises_and_sets`, each dawn
:func:`sitl_aircraft.mission.sunrise_utc` finds) and the state machine's trim schedule
(:class:`sitl_aircraft.trim.TrimTable`).

Every process of a run (vehicle, ground station, NMPC solver) needs the same
tables, and computing them costs seconds (importing pandas and pvlib, or some 75 IPOPT trims).
A table is kept as one ``.npz`` in ``$HALE_SUN_CACHE``, else ``$XDG_CACHE_HOME/hale-sun`` or
``~/.cache/hale-sun`` (``HALE_SUN_CACHE=`` empty: nothing kept), named by a hash of everything
it depends on (the inputs, the library versions, the source of the code that computes it), and
read back instead of computed: the arrays read are the ones computed (float64, bit for bit). A
file that cannot be read or does not hold a whole table is computed again; a cache that cannot
be written is skipped.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CACHE_ENV", "cache_dir", "cache_file", "read_arrays", "write_arrays", "source_digest"]

#: The environment variable naming the directory of kept tables (empty: none).
CACHE_ENV = "HALE_SUN_CACHE"


def cache_dir() -> Path | None:
    """Where computed tables are kept (module docstring); None: not kept."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return Path(env) if env else None
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "hale-sun"


def cache_file(kind: str, key: Any) -> Path | None:
    """The file of the ``kind`` table (``sun``, ``crossings``, ``trim``) whose inputs ``repr(key)`` spells; None
    when nothing is kept."""
    d = cache_dir()
    if d is None:
        return None
    return d / f"{kind}-{hashlib.sha256(repr(key).encode()).hexdigest()[:32]}.npz"


def source_digest(paths: Iterable[Path]) -> str:
    """A hash of the source files ``paths``: a table computed by other code is another table."""
    h = hashlib.sha256()
    for p in sorted(paths):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def read_arrays(path: Path | None, names: Iterable[str]) -> dict[str, np.ndarray] | None:
    """The float arrays ``names`` kept in ``path``, all finite; None when there is no such file,
    it cannot be read, or an array is missing or not finite."""
    if path is None:
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {name: np.array(z[name], dtype=float) for name in names}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    if not all(np.all(np.isfinite(a)) for a in arrays.values()):
        return None
    return arrays


def write_arrays(path: Path | None, arrays: Mapping[str, np.ndarray]) -> None:
    """Keep ``arrays`` in ``path`` (written aside and renamed: a reader never sees half a file);
    a cache that cannot be written is skipped."""
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **arrays)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass
