"""Regenerate ``sitl_aircraft/dialect/hale.py`` from ``hale.xml`` with pymavlink's mavgen.

Usage::

    python sitl_aircraft/dialect/generate.py            # rewrite hale.py next to hale.xml
    python sitl_aircraft/dialect/generate.py --check    # exit 1 if hale.py is out of date

``hale.xml`` includes ``common.xml``; mavgen resolves includes next to the including file, so
the XML is copied into a temporary directory together with the ``common.xml``,
``standard.xml`` and ``minimal.xml`` that ship with the installed pymavlink (the exact versions
are part of the generated file's CRC extras, so regenerate after a pymavlink upgrade).

One post-processing step: the generated module reads the environment variable
``MAV_IGNORE_CRC`` at import time (a hidden switch that would turn CRC checking off); it is
replaced by a constant ``False`` (docs/design.md: no environment variables as switches).
Nothing is ever written into site-packages.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import sys
import tempfile
from pathlib import Path

__all__ = ["generate", "DIALECT_DIR", "XML_PATH", "PY_PATH"]

DIALECT_DIR = Path(__file__).resolve().parent
XML_PATH = DIALECT_DIR / "hale.xml"
PY_PATH = DIALECT_DIR / "hale.py"
_INCLUDES = ("common.xml", "standard.xml", "minimal.xml")
_ENV_LINE = 'MAVLINK_IGNORE_CRC = os.environ.get("MAV_IGNORE_CRC", 0)'
_ENV_REPLACEMENT = "MAVLINK_IGNORE_CRC = False  # env switch MAV_IGNORE_CRC removed by sitl_aircraft.dialect.generate"


class GenerateError(RuntimeError):
    """mavgen failed or produced something unexpected."""


def generate(xml: Path = XML_PATH) -> str:
    """Run mavgen (Python 3, wire protocol 2.0) on ``xml`` and return the module source."""
    import pymavlink
    from pymavlink.generator import mavgen, mavparse

    shipped = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory(prefix="hale-mavgen-") as tmp:
        tdir = Path(tmp)
        for name in _INCLUDES:
            shutil.copyfile(shipped / name, tdir / name)
        shutil.copyfile(xml, tdir / "hale.xml")
        out = tdir / "hale.py"
        opts = mavgen.Opts(str(out), wire_protocol=mavparse.PROTOCOL_2_0, language="Python3", validate=True)
        sink = io.StringIO()
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            ok = mavgen.mavgen(opts, [str(tdir / "hale.xml")])
        if not ok or not out.is_file():
            raise GenerateError(f"mavgen failed on {xml}:\n{sink.getvalue()}")
        src = out.read_text(encoding="utf-8")
    if _ENV_LINE not in src:
        raise GenerateError("generated module no longer has the MAV_IGNORE_CRC line; update generate.py")
    return src.replace(_ENV_LINE, _ENV_REPLACEMENT)


def main(argv: list[str] | None = None) -> int:
    """Command line: regenerate hale.py, or ``--check`` that it is current."""
    ap = argparse.ArgumentParser(description="Regenerate the HALE MAVLink dialect module")
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 when hale.py differs")
    args = ap.parse_args(argv)
    src = generate()
    if args.check:
        same = PY_PATH.is_file() and PY_PATH.read_text(encoding="utf-8") == src
        sys.stderr.write("hale.py is up to date\n" if same else "hale.py is OUT OF DATE\n")
        return 0 if same else 1
    PY_PATH.write_text(src, encoding="utf-8")
    sys.stderr.write(f"wrote {PY_PATH}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
