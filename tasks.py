#!/usr/bin/env python3
"""Set up the project's virtual environment and run its two jobs.

    python3 tasks.py rehearse [ARGS...]   # the main job: a full-day SITL rehearsal on loopback
    python3 tasks.py test [PYTEST ARGS...] # the test suite (pytest-xdist, a worker a core)

Needs only Python >= 3.11 and access to the package registry.  The environment lives in
``.venv`` next to this file; it is (re)installed when pyproject.toml or constraints.txt change.
``rehearse`` also compiles the NMPC's functions for this machine the first time
(``gcs-planner rehearse --compile``: about 1-2 min once, with gcc; without a compiler the
rehearsal runs as it is, a little slower).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
STAMP = VENV / ".installed"


def _digest() -> str:
    h = hashlib.sha256()
    for name in ("pyproject.toml", "constraints.txt"):
        h.update((ROOT / name).read_bytes())
    return h.hexdigest()


def ensure_env() -> None:
    """Create .venv and install the project with its pinned dependencies, once (what it says on
    stderr: the job's stdout stays the job's, e.g. ``rehearse --json``)."""
    if sys.version_info < (3, 11):
        sys.exit(f"tasks.py: Python >= 3.11 is needed, this is {sys.version.split()[0]}")
    if not (BIN / "python").exists():
        print("tasks.py: creating .venv", file=sys.stderr, flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    digest = _digest()
    if STAMP.exists() and STAMP.read_text() == digest:
        return
    print("tasks.py: installing the project and its pinned dependencies into .venv", file=sys.stderr, flush=True)
    pip = [str(BIN / "python"), "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "install", "-c", str(ROOT / "constraints.txt"), "-e", f"{ROOT}[test]"], check=True)
    STAMP.write_text(digest)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("rehearse", "test"):
        print(__doc__, file=sys.stderr)
        return 2
    ensure_env()
    job, rest = argv[0], argv[1:]
    if job == "test":
        cmd = [str(BIN / "python"), "-m", "pytest", *rest]
    else:
        cmd = [str(BIN / "gcs-planner"), "rehearse", "--compile", *rest]
    return subprocess.call(cmd, cwd=ROOT)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
