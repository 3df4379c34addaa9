"""The code is clean for ruff as pyproject.toml configures it ([tool.ruff]: line length 120,
pyflakes, pycodestyle, sorted imports) and formatted as `ruff format` leaves it."""

from __future__ import annotations

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
RUFF = pathlib.Path(sys.executable).with_name("ruff")
PATHS = ["gcs_planner", "sitl_aircraft", "tests", "benchmarks", "tasks.py"]


def test_ruff_check_is_clean() -> None:
    r = subprocess.run(
        [str(RUFF), "check", "--no-cache", *PATHS], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr


def test_ruff_format_leaves_the_code_as_it_is() -> None:
    r = subprocess.run(
        [str(RUFF), "format", "--check", "--no-cache", *PATHS], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr
