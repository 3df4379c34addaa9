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
