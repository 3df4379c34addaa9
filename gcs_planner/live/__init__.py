"""Watch a run live (``rehearse`` / ``fly`` ``--live``): outputs fed by a tee at the recorder.

Every live output takes the messages the recorder writes to the MCAP, from the same call
(:meth:`gcs_planner.log.writer.Recorder.add_tee`), through a bounded queue that drops and
counts when the output is slow or gone (:class:`~gcs_planner.live.tee.LiveTee`), so a viewer
never slows or stops the run and what is shown live is what is recorded.

* ``foxglove[:[HOST:]PORT]``: a Foxglove WebSocket server (:mod:`gcs_planner.live.foxglove`).
* ``rerun[:URL|:FILE.rrd]``: the replay's Rerun blueprint, live (:mod:`gcs_planner.live.rerun`).

``--mirror udpout:HOST:PORT`` outputs are fed the same way: the vehicle's frames to a second
ground station (:mod:`gcs_planner.live.mirror`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator
from typing import Any

from gcs_planner.live.foxglove import LiveError

__all__ = ["LiveError", "LiveOutputs", "open_live", "parse_live"]

#: The kinds of ``--live`` outputs.
KINDS = ("foxglove", "rerun")


def parse_live(spec: str) -> tuple[str, str | None]:
    """``KIND[:REST]`` -> (kind, rest or None).

    Raises:
        LiveError: an unknown kind (one line naming the known ones).
    """
    kind, sep, rest = str(spec).partition(":")
    if kind not in KINDS:
        raise LiveError(f"--live {spec}: unknown output {kind!r}; give one of {', '.join(k + '[:...]' for k in KINDS)}")
    if kind == "foxglove":
        from gcs_planner.live.foxglove import parse_foxglove_spec

        parse_foxglove_spec(rest or None)  # validated now, before a vehicle starts
    if kind == "rerun":
        from gcs_planner.live.rerun import parse_rerun_spec

        parse_rerun_spec(rest or None)
    return kind, (rest if sep else None)


class LiveOutputs:
    """The live outputs of a run: started by :func:`open_live`, attached to its recorder, their
    counters reported in the run's summary (:meth:`summary`)."""

    def __init__(self, outputs: list[Any]) -> None:
        self.outputs = outputs

    def attach(self, recorder: Any) -> None:
        """Tee ``recorder`` (a :class:`~gcs_planner.log.writer.Recorder`) into every output."""
        for out in self.outputs:
            recorder.add_tee(out.tee)

    def attach_link(self, link: Any) -> None:
        """Hand the vehicle's link (:class:`gcs_planner.link.VehicleLink`) to the outputs that
        send to the vehicle (``--mirror-control``)."""
        for out in self.outputs:
            if hasattr(out, "attach_link"):
                out.attach_link(link)

    def summary(self) -> dict[str, Any]:
        """``live_dropped`` / ``live_sent`` (messages, all outputs) and ``live`` (each output's
        counters), for the run's summary."""
        each = {out.name: out.stats() for out in self.outputs}
        return {
            "live_sent": sum(s["delivered"] for s in each.values()),
            "live_dropped": sum(s["dropped"] for s in each.values()),
            "live": each,
        }

    def close(self) -> None:
        for out in self.outputs:
            out.close()


@contextlib.contextmanager
def open_live(
    specs: Iterable[str] | None,
    announce: Any = None,
    *,
    mirrors: Iterable[str] | None = None,
    mirror_control: bool = False,
) -> Iterator[LiveOutputs | None]:
    """Start the outputs of ``specs`` (``--live`` values) and ``mirrors`` (``--mirror`` URLs,
    forwarding the mirror's commands to the vehicle only with ``mirror_control``); None if
    there are none.  ``announce``: called with one line per output started (where to connect).

    Raises:
        LiveError: a bad spec or an output that cannot start (the ones started are stopped).
    """
    specs = list(specs or ())
    mirrors = list(mirrors or ())
    if not specs and not mirrors:
        yield None
        return
    outputs: list[Any] = []
    try:
        for spec in specs:
            kind, rest = parse_live(spec)
            if kind == "foxglove":
                from gcs_planner.live.foxglove import FoxgloveLive, parse_foxglove_spec

                host, port = parse_foxglove_spec(rest)
                out = FoxgloveLive(host, port)
                outputs.append(out)
                if announce is not None:
                    announce(
                        f"live: Foxglove WebSocket server at {out.url} (Foxglove: Open connection "
                        f"-> Foxglove WebSocket)"
                    )
            elif kind == "rerun":
                from gcs_planner.live.rerun import RerunLive, parse_rerun_spec

                out = RerunLive(*parse_rerun_spec(rest))
                outputs.append(out)
                if announce is not None:
                    announce(f"live: Rerun to {out.target}")
        for url in mirrors:
            from gcs_planner.live.mirror import MavlinkMirror

            out = MavlinkMirror(url, control=mirror_control)
            outputs.append(out)
            if announce is not None:
                announce(
                    f"live: the vehicle's MAVLink to {url}"
                    + (" (its commands forwarded)" if mirror_control else " (read-only)")
                )
        live = LiveOutputs(outputs)
        yield live
    finally:
        for out in outputs:
            out.close()
