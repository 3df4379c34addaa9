"""``gcs-planner layout foxglove``: valid JSON naming only recorded channels and fields."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_planner.live.layout import layout_json, layout_topics
from gcs_planner.log.reader import open_recording
from gcs_planner.log.writer import KNOWN_TOPICS

GCS = [sys.executable, "-m", "gcs_planner.cli"]

#: What the layout must show (the issue's list).
WANTED = {
    "/telemetry/location",
    "/map/station",
    "/map/horizon",
    "/scene",
    "/telemetry/state",
    "/planner/forecast",
    "/planner/solve",
    "/log",
}


def _paths(obj) -> list[str]:
    """Every message path of the plot panels (``/topic.field``)."""
    out = []
    if isinstance(obj, dict):
        if obj.get("panelType") == "Plot":
            out += [p["value"] for p in obj["config"]["paths"]]
        for v in obj.values():
            out += _paths(v)
    elif isinstance(obj, list):
        for v in obj:
            out += _paths(v)
    return out


def _panel_types(obj) -> set[str]:
    if isinstance(obj, dict):
        return ({obj["panelType"]} if "panelType" in obj else set()).union(*(_panel_types(v) for v in obj.values()))
    if isinstance(obj, list):
        return set().union(*(_panel_types(v) for v in obj))
    return set()


def test_cli_prints_the_layout_as_json(tmp_path: Path) -> None:
    out = subprocess.run([*GCS, "layout", "foxglove"], capture_output=True, text=True, check=True).stdout
    layout = json.loads(out)
    assert layout == layout_json()
    assert layout["version"] == 1 and layout["content"]["type"] == "tabs"
    assert {"Map", "Plot", "Log", "ThreeDee", "RawMessages"} <= _panel_types(layout)
    f = tmp_path / "hale.json"
    subprocess.run([*GCS, "layout", "foxglove", "-o", str(f)], capture_output=True, text=True, check=True)
    assert json.loads(f.read_text()) == layout


def test_layout_names_known_topics_and_fields() -> None:
    layout = layout_json()
    named = layout_topics(layout)
    assert WANTED <= named
    assert named <= set(KNOWN_TOPICS), named - set(KNOWN_TOPICS)
    paths = _paths(layout)
    assert len(paths) >= 8
    for path in paths:  # each plotted field is a property of its topic's schema
        topic, field = path.split(".", 1)
        assert field in KNOWN_TOPICS[topic].schema["properties"], path


@pytest.mark.slow
def test_layout_names_only_channels_a_recording_has(orbit_cli_run: dict) -> None:
    """The recording of ``gcs-planner rehearse --planner orbit --hours 0.1`` (conftest.py's, flown once a test run)."""
    rec = open_recording(Path(orbit_cli_run["mcap"]))
    channels = set(rec.channels())
    assert layout_topics(layout_json()) <= channels, layout_topics(layout_json()) - channels
    with_messages = {t for t, n in rec.topics().items() if n > 0}
    assert WANTED <= with_messages
