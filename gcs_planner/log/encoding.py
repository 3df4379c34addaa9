"""Encoding of what a recording holds: values to JSON, raw MAVLink frames to their channel's
JSON, and the software versions a recording names.

Shared by the recorder (:mod:`gcs_planner.log.writer`), the run configuration's codec
(:mod:`gcs_planner.log.run_config`) and the tools that rewrite a recording.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as _dt
import enum
import importlib.metadata
import json
import math
import pathlib
import platform
from collections.abc import Mapping
from typing import Any, Final

import numpy as np

from gcs_planner.errors import RunError

__all__ = [
    "PROJECT_DISTRIBUTION",
    "RecorderError",
    "dumps",
    "fast_dumps",
    "frame_payload",
    "project_version",
    "to_jsonable",
    "version_metadata",
]

#: Distribution name of this project (``pyproject.toml``).
PROJECT_DISTRIBUTION: Final = "hale-gcs"


class RecorderError(RunError):
    """A recording could not be created or written; the message names the file and the call."""


def frame_payload(raw: bytes) -> bytes:
    """The ``hale.MavlinkFrame`` JSON of one frame: the bytes base64, the header's ids when the
    frame starts with a MAVLink 2 (0xFD) or 1 (0xFE) magic byte and is long enough to have them."""
    text = base64.b64encode(raw)
    if len(raw) >= 10 and raw[0] == 0xFD:
        ids = (raw[7] | raw[8] << 8 | raw[9] << 16, raw[5], raw[6])
    elif len(raw) >= 6 and raw[0] == 0xFE:
        ids = (raw[5], raw[3], raw[4])
    else:
        return b'{"frame":"%s"}' % text
    return b'{"frame":"%s","msgid":%d,"sysid":%d,"compid":%d}' % (text, *ids)


def to_jsonable(obj: Any, *, _path: str = "$") -> Any:
    """Convert ``obj`` into plain JSON types (dict/list/str/int/float/bool/None).

    * ``float`` NaN and +-inf (also numpy) become ``None`` (JSON has no NaN).
    * numpy scalars become Python scalars, numpy arrays become (nested) lists.
    * dataclass instances become dicts of their fields; mappings become dicts with ``str`` keys.
    * tuples, lists, sets and frozensets become lists; enums become their value; ``datetime``,
      ``date`` and ``Path`` become strings (ISO 8601 for dates).

    Raises:
        RecorderError: for a value of another type (the message names the offending JSON path).
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, enum.Enum):
        return to_jsonable(obj.value, _path=_path)
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item(), _path=_path)
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist(), _path=_path)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name), _path=f"{_path}.{f.name}") for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        out: dict[str, Any] = {}
        for key, value in obj.items():
            if isinstance(key, enum.Enum):
                key = key.value
            if isinstance(key, np.generic):
                key = key.item()
            key_ok = isinstance(key, (str, int, float, bool)) and not (
                isinstance(key, float) and not math.isfinite(key)
            )
            if not key_ok:
                raise RecorderError(
                    f"cannot serialize mapping key {key!r} of type {type(key).__name__} at "
                    f"{_path} to JSON; use str keys"
                )
            skey = key if isinstance(key, str) else json.dumps(key)
            out[skey] = to_jsonable(value, _path=f"{_path}.{skey}")
        return out
    if isinstance(obj, (list, tuple, set, frozenset)):
        items = sorted(obj, key=repr) if isinstance(obj, (set, frozenset)) else obj
        return [to_jsonable(v, _path=f"{_path}[{i}]") for i, v in enumerate(items)]
    if isinstance(obj, (_dt.datetime, _dt.date, _dt.time)):
        return obj.isoformat()
    if isinstance(obj, pathlib.PurePath):
        return str(obj)
    raise RecorderError(
        f"cannot serialize value of type {type(obj).__name__} at {_path} to JSON; convert it to "
        "numbers, strings, lists or dicts first"
    )


def fast_dumps(payload: dict[str, Any]) -> bytes | None:
    """Serialise plain JSON data directly (the common case: floats, lists, strings); None if the
    payload needs :func:`to_jsonable` (NaN/inf, numpy values, dataclasses, ...)."""
    try:
        return json.dumps(payload, allow_nan=False, separators=(",", ":"), ensure_ascii=False).encode()
    except (TypeError, ValueError):
        return None


def dumps(payload: Any) -> bytes:
    """Serialize an already JSON-able value to compact UTF-8 JSON bytes (NaN rejected)."""
    try:
        text = json.dumps(payload, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
        return text.encode()
    except (ValueError, UnicodeEncodeError) as exc:
        raise RecorderError(f"payload cannot be encoded as JSON: {exc}") from exc


def project_version() -> str:
    """Installed version of this project (``hale-gcs``), or ``"unknown"`` if not installed."""
    try:
        return importlib.metadata.version(PROJECT_DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def version_metadata() -> dict[str, str]:
    """Versions of Python and of the libraries that shape a run, for the ``versions`` metadata.

    casadi is included only if installed (its version is read from the package metadata, casadi
    itself is not imported).
    """
    versions = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        PROJECT_DISTRIBUTION: project_version(),
    }
    for dist in ("casadi", "pymavlink", "mcap"):
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            if dist != "casadi":
                versions[dist] = "unknown"
    return versions
