"""The hale MAVLink dialect for stock tools: ``gcs-planner dialect path|xml|install|uninstall``.

The project's dialect (``sitl_aircraft/dialect/hale.xml``: ``common.xml`` plus HALE_STATE,
HALE_PLAN_CHUNK and HALE_PLAN_ACK, ids 54000-54099) and the module pymavlink's mavgen made from
it (``hale.py``) ship with the package.  Stock pymavlink tools and MAVProxy look a dialect up by
name as the module ``pymavlink.dialects.v20.<name>`` (MAVLink 2; ``mavlogdump.py`` and
``mavproxy.py`` select v20 unless given ``--mav10``), and mavgen looks for ``<name>.xml`` in the
same directory.  So :func:`install` copies both files into ``dialects/v20/`` of a pymavlink
installation, by default the one the running interpreter imports, after which::

    mavlogdump.py --dialect hale run.tlog
    mavproxy.py --master udpin:127.0.0.1:14550 --dialect hale

decode the HALE messages.  :func:`uninstall` removes exactly those two files (and their
compiled copies) again, and only while they are the ones this project installed.  Nothing
else in the installation is touched.  For ground stations that build their own MAVLink code
(QGroundControl: MAVLink's ``mavgen`` or ``mavgenerate`` with the C generator, on
``hale.xml`` beside the standard ``common.xml``), ``gcs-planner dialect xml`` prints the XML.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pathlib
import sys
import tempfile
from collections.abc import Callable
from typing import Final, Literal

from gcs_planner.errors import InputError
from sitl_aircraft.dialect import DIALECT_NAME
from sitl_aircraft.dialect.generate import PY_PATH, XML_PATH

__all__ = ["Change", "DialectError", "add_cli", "install", "pymavlink_dir", "shipped", "target_dir", "uninstall"]

#: Where in a pymavlink installation MAVLink 2 dialects live.
V20_SUBDIR: Final = pathlib.Path("dialects", "v20")
#: A line every version of the project's files has (another version of ours is replaced freely).
_MARKERS: Final = {
    "py": b"removed by sitl_aircraft.dialect.generate",
    "xml": b"HALE ground-station planner dialect (sitl_aircraft / gcs_planner)",
}


class DialectError(InputError):
    """The dialect cannot be installed or removed: the message names the file and the reason."""


@dataclasses.dataclass(frozen=True)
class Change:
    """What :func:`install` or :func:`uninstall` did to one file."""

    path: pathlib.Path
    action: Literal["created", "replaced", "unchanged", "removed", "absent"]

    def __str__(self) -> str:
        return f"{self.action:<9} {self.path}"


def shipped() -> dict[str, pathlib.Path]:
    """The dialect files shipped with the project: ``{"xml": hale.xml, "py": hale.py}``."""
    return {"xml": XML_PATH, "py": PY_PATH}


def pymavlink_dir() -> pathlib.Path:
    """The directory of the pymavlink package the running interpreter imports."""
    import pymavlink

    return pathlib.Path(pymavlink.__file__).resolve().parent


def target_dir(pymavlink: pathlib.Path | str | None = None) -> pathlib.Path:
    """``dialects/v20`` of the pymavlink package at ``pymavlink`` (default: the active one).

    Raises:
        DialectError: ``pymavlink`` is not a pymavlink package directory.
    """
    root = pathlib.Path(pymavlink) if pymavlink is not None else pymavlink_dir()
    v20 = root / V20_SUBDIR
    if not (root / "mavutil.py").is_file() or not (v20 / "common.xml").is_file():
        raise DialectError(
            f"{root} is not a pymavlink package directory (no mavutil.py and {V20_SUBDIR}/common.xml in it)"
        )
    return v20


def _state(kind: str, src: pathlib.Path, dst: pathlib.Path) -> Literal["absent", "same", "ours", "foreign"]:
    """Whether ``dst`` is missing, this very file, another version of the project's, or not ours."""
    if not dst.exists():
        return "absent"
    data = dst.read_bytes()
    if data == src.read_bytes():
        return "same"
    return "ours" if _MARKERS[kind] in data else "foreign"


def _copy(src: pathlib.Path, dst: pathlib.Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", dir=dst.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(src.read_bytes())
        os.chmod(tmp, 0o644)
        os.replace(tmp, dst)
    except OSError:
        pathlib.Path(tmp).unlink(missing_ok=True)
        raise


def install(pymavlink: pathlib.Path | str | None = None, *, force: bool = False) -> list[Change]:
    """Copy ``hale.py`` and ``hale.xml`` into ``dialects/v20/`` of a pymavlink package (default:
    the active environment's), so ``mavutil`` tools and MAVProxy accept ``--dialect hale``.

    Identical files are left as they are, another version of the project's files is replaced, a
    file that is not the project's only with ``force``.

    Returns:
        What was done to each of the two files.

    Raises:
        DialectError: not a pymavlink package, a foreign ``hale`` dialect there (without
            ``force``), or the files cannot be written (permissions).
    """
    v20 = target_dir(pymavlink)
    files = shipped()
    plan = []
    for kind in ("py", "xml"):
        src, dst = files[kind], v20 / files[kind].name
        state = _state(kind, src, dst)
        if state == "absent":
            plan.append((src, dst, "created"))
        elif state == "same":
            plan.append((src, dst, "unchanged"))
        elif state == "ours" or force:
            plan.append((src, dst, "replaced"))
        else:
            raise DialectError(f"{dst} exists and is not this project's {src.name}; pass --force to replace it")
    changes = []
    for src, dst, action in plan:
        if action != "unchanged":
            try:
                _copy(src, dst)
            except OSError as exc:
                raise DialectError(f"cannot write {dst}: {exc.strerror or exc}") from exc
        changes.append(Change(dst, action))  # type: ignore[arg-type]
    return changes


def uninstall(pymavlink: pathlib.Path | str | None = None, *, force: bool = False) -> list[Change]:
    """Remove the files :func:`install` put into a pymavlink package (and their compiled
    ``__pycache__`` copies), also of another version of the project; a ``hale`` file there that
    is not the project's is kept unless ``force``.

    Raises:
        DialectError: not a pymavlink package, a foreign file (without ``force``), or a file
            cannot be removed.
    """
    v20 = target_dir(pymavlink)
    files = shipped()
    targets = [(files[k], v20 / files[k].name) for k in ("py", "xml")]
    for kind, (src, dst) in zip(("py", "xml"), targets, strict=True):
        if not force and _state(kind, src, dst) == "foreign":
            raise DialectError(f"{dst} is not this project's {src.name} (not removed); pass --force to remove it")
    changes = []
    try:
        for _src, dst in targets:
            changes.append(Change(dst, "removed" if dst.exists() else "absent"))
            dst.unlink(missing_ok=True)
        for pyc in sorted((v20 / "__pycache__").glob(f"{DIALECT_NAME}.*.pyc")):
            pyc.unlink()
            changes.append(Change(pyc, "removed"))
    except OSError as exc:
        raise DialectError(f"cannot remove {exc.filename}: {exc.strerror or exc}") from exc
    return changes


# ---------------------------------------------------------------------------------------- cli
def _cmd_dialect(args: argparse.Namespace) -> int:
    try:
        if args.action == "path":
            for kind, path in shipped().items():
                print(f"{kind:<4} {path}")
            return 0
        if args.action == "xml":
            sys.stdout.write(shipped()["xml"].read_text(encoding="utf-8"))
            return 0
        fn = install if args.action == "install" else uninstall
        changes = fn(args.pymavlink, force=args.force)
    except DialectError as exc:
        print(f"gcs-planner: {exc}", file=sys.stderr)
        return 1
    for change in changes:
        print(change)
    if args.action == "install":
        print(
            f"pymavlink tools and MAVProxy now accept --dialect {DIALECT_NAME} "
            f"(e.g. mavlogdump.py --dialect {DIALECT_NAME} run.tlog); undo with: gcs-planner dialect uninstall"
        )
    return 0


def add_cli(
    add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser],
) -> None:
    """Register ``dialect {path,xml,install,uninstall} [--pymavlink DIR] [--force]``."""
    sp = add(
        "dialect",
        _cmd_dialect,
        "The hale MAVLink dialect for stock tools: show its files, print the XML, or install it into "
        "pymavlink (mavlogdump.py/mavproxy.py --dialect hale) and remove it again",
    )
    sp.add_argument(
        "action",
        choices=["path", "xml", "install", "uninstall"],
        help="path: the shipped hale.xml and hale.py; xml: print hale.xml (for mavgen, e.g. for "
        "QGroundControl); install: copy both into pymavlink's dialects/v20/; uninstall: remove them",
    )
    sp.add_argument(
        "--pymavlink",
        type=pathlib.Path,
        default=None,
        metavar="DIR",
        help="the pymavlink package directory to install into (default: the one this Python imports)",
    )
    sp.add_argument(
        "--force",
        action="store_true",
        help="replace (install) or remove (uninstall) a hale dialect there that is not this project's",
    )
