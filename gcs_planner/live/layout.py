"""``gcs-planner layout foxglove``: a Foxglove layout for the run's channels.

Built with the ``foxglove-sdk``'s layout types (:mod:`foxglove.layouts`) from the topic names
the recorder writes (:mod:`gcs_planner.log.topics`, :mod:`gcs_planner.log.foxglove`), so a
renamed topic changes the layout with it.  Import it in Foxglove (Layouts -> Import from file)
and open a recording or a ``--live foxglove`` run.

Panels (units as recorded, SI unless named):

* Flight tab: the map (``/telemetry/location`` followed, the station ``/map/station``, the
  planned horizon ``/map/horizon``), beside the battery ``/telemetry/state.E`` [J] with the night
  forecast (``/planner/forecast``: lowest battery, margin above the reserve and end battery
  [MJ]), altitude ``.h`` [m], airspeed ``.V`` [m/s], the planner's solve time
  ``/planner/solve.solve_s`` [s] and link health, and the event log ``/log``.
* 3D tab: the scene ``/scene`` (station cylinder, flown path, horizon, in frame ``station``).
* Run tab: the run's ``/config``, the vehicle's ``/params`` and the ``/summary``.

Link health here is what the recording shows over time: the vehicle's boot clock
``/telemetry/state.time_boot`` [s] (a restart drops it, a lost link flattens the states'
time line), whether the vehicle holds for a plan (``.holding``) and the breaches counted.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from gcs_planner.log import foxglove as fx
from gcs_planner.log import topics as tp
from gcs_planner.log.writer import LOCATION_TOPIC

__all__ = ["foxglove_layout", "layout_json", "layout_topics"]


def _plot(fl: Any, title: str, series: list[tuple[str, str]], y_label: str) -> Any:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=path, label=label, enabled=True, timestamp_method="receiveTime")
                for path, label in series
            ],
            show_legend=True,
            y_axis_label=y_label,
            x_axis_val="timestamp",
        ),
    )


def foxglove_layout() -> Any:
    """The layout (:class:`foxglove.layouts.Layout`)."""
    import foxglove.layouts as fl

    state, forecast, solve = tp.STATE_TOPIC, tp.FORECAST_TOPIC, tp.SOLVE_TOPIC
    map_panel = fl.MapPanel(
        title="station, flown track and planned horizon",
        config=fl.MapConfig(
            follow_topic=LOCATION_TOPIC,
            layer="map",
            zoom_level=13.0,
            topic_colors={LOCATION_TOPIC: "#1f77b4", fx.MAP_STATION_TOPIC: "#d62728", fx.MAP_HORIZON_TOPIC: "#2ca02c"},
        ),
    )
    battery = _plot(fl, "battery [J]", [(f"{state}.E", "battery E [J]")], "J")
    night = _plot(
        fl,
        "night forecast [MJ]",
        [
            (f"{forecast}.E_min_MJ", "lowest battery [MJ]"),
            (f"{forecast}.margin_MJ", "margin above reserve [MJ]"),
            (f"{forecast}.E_end_MJ", "battery at forecast end [MJ]"),
        ],
        "MJ",
    )
    altitude = _plot(fl, "altitude [m]", [(f"{state}.h", "h [m]")], "m")
    airspeed = _plot(fl, "airspeed [m/s]", [(f"{state}.V", "V [m/s]")], "m/s")
    solve_time = _plot(
        fl, "solve time [s]", [(f"{solve}.solve_s", "solve [s]"), (f"{solve}.total_s", "planner call [s]")], "s"
    )
    link = _plot(
        fl,
        "link health",
        [
            (f"{state}.time_boot", "vehicle boot clock [s]"),
            (f"{state}.holding", "holding for a plan"),
            (f"{state}.breaches", "breaches"),
        ],
        "",
    )
    log_panel = fl.LogPanel(
        title="events", config=fl.LogConfig(topic_to_render=fx.LOG_TOPIC, show_level=True, show_time=True)
    )

    def col(*panels: Any) -> Any:
        return fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=1.0, content=p) for p in panels])

    flight = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(
                proportion=1.2,
                content=fl.SplitContainer(
                    direction="column",
                    items=[
                        fl.SplitItem(proportion=2.0, content=map_panel),
                        fl.SplitItem(proportion=1.0, content=log_panel),
                    ],
                ),
            ),
            fl.SplitItem(proportion=1.0, content=col(battery, night, altitude)),
            fl.SplitItem(proportion=1.0, content=col(airspeed, solve_time, link)),
        ],
    )
    scene = fl.ThreeDeePanel(
        title="3D: station, flown path, horizon",
        config=fl.ThreeDeeConfig(
            topics={fx.SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
            follow_tf=fx.SCENE_FRAME,
            fixed_frame=fx.SCENE_FRAME,
        ),
    )
    run = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(
                proportion=1.0,
                content=fl.RawMessagesPanel(title="/config", config=fl.RawMessagesConfig(topic_path=tp.CONFIG_TOPIC)),
            ),
            fl.SplitItem(
                proportion=1.0,
                content=fl.RawMessagesPanel(title="/params", config=fl.RawMessagesConfig(topic_path=tp.PARAMS_TOPIC)),
            ),
            fl.SplitItem(
                proportion=1.0,
                content=fl.RawMessagesPanel(title="/summary", config=fl.RawMessagesConfig(topic_path=tp.SUMMARY_TOPIC)),
            ),
        ],
    )
    return fl.Layout(
        content=fl.TabContainer(
            selected_tab_index=0,
            tabs=[
                fl.TabItem(title="Flight", content=flight),
                fl.TabItem(title="3D", content=scene),
                fl.TabItem(title="Run", content=run),
            ],
        )
    )


def layout_json() -> dict[str, Any]:
    """The layout as the JSON object Foxglove imports."""
    return json.loads(foxglove_layout().to_json())


#: The keys of a layout's panel configurations that name a topic or a message path.
_TOPIC_KEYS = ("value", "topic_to_render", "topicToRender", "follow_topic", "followTopic", "topic_path", "topicPath")


def layout_topics(layout: dict[str, Any]) -> set[str]:
    """Every topic the layout names (message paths cut at the topic, ``topicColors`` and
    ``topics`` keys included)."""
    found: set[str] = set()

    def walk(obj: Any) -> None:
        if isinstance(obj, dict):
            for k, v in obj.items():
                if k in _TOPIC_KEYS and isinstance(v, str) and v.startswith("/"):
                    found.add(_topic_of(v))
                elif k in ("topic_colors", "topicColors", "topics") and isinstance(v, dict):
                    found.update(t for t in v if t.startswith("/"))
                walk(v)
        elif isinstance(obj, list):
            for v in obj:
                walk(v)

    walk(layout)
    return found


def _topic_of(path: str) -> str:
    """``/telemetry/state.E`` -> ``/telemetry/state`` (a topic's name has no dot here)."""
    return path.split(".", 1)[0].split("{", 1)[0].split("[", 1)[0]


def _cmd_layout(args: argparse.Namespace) -> int:
    text = json.dumps(layout_json(), indent=2) + "\n"
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text)
        print(f"wrote {args.out}; in Foxglove: Layouts -> Import from file", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def add_cli(add: Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser]) -> None:
    """Register ``layout foxglove [-o FILE]``."""
    sp = add(
        "layout",
        _cmd_layout,
        "Print a Foxglove layout for the recorded channels (map, 3D scene, battery with the night "
        "forecast, altitude, airspeed, solve time, link health, events)",
    )
    sp.add_argument("viewer", choices=["foxglove"], help="the viewer the layout is for")
    sp.add_argument("-o", "--out", default=None, metavar="FILE", help="write it to FILE (default: standard output)")
