"""The layering of the two packages, as pyproject.toml declares it ([tool.importlinter]).

import-linter reads every import of every module (also the ones inside functions and under
TYPE_CHECKING) and checks the contracts: sitl_aircraft never imports gcs_planner, each package's
layers import only the layers below them, and no package has an import circle among its
children, at any depth.  The second test breaks a copy of the code both ways and sees the
checker say so, so the first cannot pass by checking nothing.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
LINT = pathlib.Path(sys.executable).with_name("lint-imports")


def _lint(root: pathlib.Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(root), "NO_COLOR": "1"}
    return subprocess.run([str(LINT), "--no-cache"], cwd=root, env=env, capture_output=True, text=True, timeout=300)


def test_the_code_keeps_every_layer_contract() -> None:
    r = _lint(ROOT)
    assert r.returncode == 0 and "4 kept, 0 broken" in r.stdout, r.stdout + r.stderr


def test_an_upward_import_inside_a_function_and_an_import_circle_break_the_contracts(tmp_path: pathlib.Path) -> None:
    for pkg in ("sitl_aircraft", "gcs_planner"):
        shutil.copytree(
            ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.npz", "*.c")
        )
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    with open(
        tmp_path / "gcs_planner" / "log" / "topics.py", "a", encoding="utf-8"
    ) as f:  # the recording knows the CLI
        f.write("\n\ndef _upward() -> None:\n    from gcs_planner.cli import main  # noqa: F401\n")
    with open(tmp_path / "sitl_aircraft" / "vehicle" / "clock.py", "a", encoding="utf-8") as f:  # clock <-> vehicle
        f.write("\n\ndef _circle() -> None:\n    from sitl_aircraft.vehicle.vehicle import Vehicle  # noqa: F401\n")
    r = _lint(tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "gcs_planner: from the command line down to the NMPC BROKEN" in r.stdout, r.stdout
    assert "No import circle among the siblings of any package BROKEN" in r.stdout, r.stdout
    assert "gcs_planner.log.topics -> gcs_planner.cli" in r.stdout, r.stdout
