"""The repository explains itself: documentation it cites is in it."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SOURCES = [p for d in ("sitl_aircraft", "gcs_planner", "benchmarks", "tests") for p in (ROOT / d).rglob("*.py")] + [
    ROOT / "tasks.py"
]


def test_no_source_points_outside_the_repository():
    bad = []
    for p in SOURCES:
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            if p.name == "test_repository.py":
                continue
            if re.search(r"(?<!docs/)(REFERENCE|DESIGN)\.md|\.\./shared/|seeds/0", line) and "shared" not in p.name:
                bad.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()}")
    # tests may read the shared reference data, the product may not
    assert not [b for b in bad if not b.startswith("tests/")], "\n".join(bad)


def test_cited_documents_and_sections_exist():
    cited = set()
    for p in SOURCES:
        for m in re.finditer(r'docs/(\w+\.md)(?:, "([^"]+)")?', p.read_text(encoding="utf-8")):
            cited.add((m.group(1), m.group(2)))
    assert cited
    for doc, section in cited:
        text = (ROOT / "docs" / doc).read_text(encoding="utf-8")
        if section:
            assert re.search(rf"^#+ {re.escape(section)}\s*$", text, re.M), f"docs/{doc} has no section {section!r}"


def test_the_cpu_profile_of_a_test_run_is_written_as_json_lines(tmp_path):
    """``HALE_CPU_PROFILE=FILE`` (README): each test's id, wall and CPU seconds, its xdist worker
    and the UNIX time it ended, one JSON line each."""
    import json
    import os
    import subprocess
    import sys
    import time

    out = tmp_path / "cpu.jsonl"
    here = Path(__file__).resolve().parent
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider", str(here / "test_geodesy.py")],
        cwd=here.parent,
        env={**{k: v for k, v in os.environ.items() if k != "PYTEST_XDIST_WORKER"}, "HALE_CPU_PROFILE": str(out)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout[-2000:]
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert rows and all(r["id"].startswith("tests/test_geodesy.py::") for r in rows)
    assert all(r["wall"] >= 0.0 and r["cpu"] >= 0.0 for r in rows)
    assert all(r["worker"] == "" and r["end"] <= time.time() for r in rows)  # -n 0: no worker


def test_setting_up_the_environment_keeps_stdout_for_the_job(tmp_path, monkeypatch, capsys):
    """``python3 tasks.py rehearse --json`` on a fresh clone: what the set-up says goes to stderr,
    so stdout is the rehearsal's JSON alone (the venv and the install themselves left out here)."""
    import importlib.util
    import subprocess
    import venv

    spec = importlib.util.spec_from_file_location("hale_tasks", ROOT / "tasks.py")
    tasks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tasks)
    monkeypatch.setattr(tasks, "BIN", tmp_path / "bin")
    monkeypatch.setattr(tasks, "STAMP", tmp_path / ".installed")
    monkeypatch.setattr(venv.EnvBuilder, "create", lambda self, env_dir: None)
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: subprocess.CompletedProcess(a, 0))
    tasks.ensure_env()
    out, err = capsys.readouterr()
    assert out == "" and "creating .venv" in err and "installing" in err


def test_every_test_modules_assertion_rewrite_is_written_before_the_workers_collect():
    """The controller writes pytest's rewritten code of each test module (tests/conftest.py,
    ``_rewrite_test_modules``), which the xdist workers read instead of rewriting every module
    each (under PYTHONDONTWRITEBYTECODE pytest itself writes none)."""
    from _pytest.assertion.rewrite import PYC_TAIL, _read_pyc, get_cache_dir

    here = Path(__file__).resolve().parent
    missing = [
        fn.name
        for fn in sorted(here.glob("test_*.py"))
        if _read_pyc(fn, get_cache_dir(fn) / (fn.name[:-3] + PYC_TAIL)) is None
    ]
    assert not missing
