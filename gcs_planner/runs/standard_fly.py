"""``gcs-planner fly --autopilot ardupilot|px4``: the planner loop of ``fly`` on the standard-MAVLink
link (:class:`gcs_planner.standard_link.StandardLink`) instead of the hale one.

The same loop, planner, recording and summary as :func:`gcs_planner.runs.rehearse.fly`; what differs
is the link and what it needs before the first plan: the vehicle's HEARTBEAT, the parameters it
reads by name (BATT_CAPACITY, the fence), a usable state (a 3D fix, a clock, fresh position,
attitude, airspeed and battery).  A vehicle that gives none of these within ``wait_s`` wall
seconds ends the run before anything is planned or sent, with one line saying what was missing
(HEARTBEAT only, garbage, a stale position, ...).  The vehicle is paced by its own clock
(ArduPlane and PX4 have no lockstep).  The summary adds what the commands did (``commands_*``) and the
guidance's stops and resumptions.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import threading
import time
from typing import Any

from gcs_planner.link import LinkTimeout, StateEnvelope
from gcs_planner.log.run_config import config_record
from gcs_planner.log.topics import CONFIG_TOPIC, SUMMARY_TOPIC
from gcs_planner.log.writer import Recorder
from gcs_planner.standard_link import StandardLink, detect_autopilot

__all__ = ["fly_standard", "resolve_autopilot"]


def resolve_autopilot(url: str, autopilot: str, wait_s: float = 30.0, *, standard_only: bool = False) -> str:
    """``autopilot`` as given, or for ``auto`` what the vehicle at ``url`` needs
    (:func:`gcs_planner.standard_link.detect_autopilot`: ``hale``, ``ardupilot`` or ``px4``;
    ``standard_only``: from its HEARTBEAT's autopilot alone, ``ardupilot`` or ``px4``, looked for
    at most 5 s, ``ardupilot`` without one)."""
    from gcs_planner.runs.rehearse import RehearsalError

    if autopilot == "auto" and standard_only:
        try:  # a short look: without a HEARTBEAT the link's own wait says what was wrong, in one line
            return detect_autopilot(url, timeout_s=min(wait_s, 5.0), hale_wait_s=0.0, hale=False)
        except LinkTimeout:
            return "ardupilot"
    if autopilot == "auto":
        try:
            autopilot = detect_autopilot(url, timeout_s=wait_s)
        except LinkTimeout as exc:
            raise RehearsalError(f"no vehicle at {url}: {exc}") from None
    return autopilot


def fly_standard(
    url: str, cfg: Any, *, autopilot: str = "ardupilot", take_control: bool = False, wait_s: float = 30.0
) -> dict[str, Any]:
    """Plan for a running vehicle over standard MAVLink (module docstring); the summary of
    :func:`gcs_planner.runs.summary.summarise` plus the command counts."""
    from gcs_planner.runs import rehearse as R

    cfg = dataclasses.replace(cfg, signing=False, lockstep=False)
    params = cfg.vehicle_params()
    station = cfg.station.resolve(params)
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    mcap = cfg.out_dir / (cfg.mcap_name or f"fly-{cfg.planner}-{dt.datetime.now():%Y%m%d-%H%M%S}.mcap")
    stop = getattr(R, "StopFlag", threading.Event)()  # set by Ctrl-C (rehearse._sigint_sets), read by the loop
    tic = time.monotonic()
    with R._planner_model(cfg, params, station) as model, Recorder(mcap, flush_period_s=R.FLUSH_PERIOD_S) as rec:
        link = StandardLink(
            url,
            params=params,
            station=station,
            recorder=rec,
            envelope=StateEnvelope.of(params, station.radius_hard),
            autopilot=autopilot,
            take_control=take_control,
        )
        try:
            with R._sigint_sets(stop):
                try:
                    link.wait_heartbeat(timeout_s=wait_s)
                    link.fetch_params(timeout_s=min(5.0, wait_s))
                    st = link.wait_state(timeout_s=wait_s)
                except LinkTimeout as exc:
                    raise R.RehearsalError(f"no plan sent to {url}: {exc}") from None
                if take_control and st.mode != link.guided_mode:
                    link.set_mode("GUIDED")
                rec.write(
                    CONFIG_TOPIC,
                    config_record(
                        cfg,
                        vehicle_params=params,
                        planner_params=model[0],
                        t_start=st.t,
                        connect=url,
                        loop=R._loop_config(cfg),
                        nmpc=R._flown_nmpc(model),
                    ),
                    st.t,
                )
                res = R._loop(link, model, cfg, rec, st.t, stop, station)
        finally:
            link.close()
        summary = R.summarise(
            res,
            params,
            cfg,
            time.monotonic() - tic,
            mcap,
            link,
            t_start=st.t,
            station=station,  # type: ignore[arg-type]
            coverage_kms=rec.coverage_kms,
            solver=model[1],
        )
        cs = link.command_stats
        evs = link.events()
        summary.update(
            autopilot=autopilot,
            commands_sent=cs.get("sent", 0),
            commands_resent=cs.get("resent", 0),
            commands_acknowledged=cs.get("acknowledged", 0),
            commands_accepted=cs.get("accepted", 0),
            commands_accepted_unsupported=cs.get("accepted_unsupported", 0),
            commands_refused=cs.get("refused", 0),
            commands_unacknowledged=cs.get("unacknowledged", 0),
            commands_superseded=cs.get("superseded", 0),
            commands_dropped=cs.get("dropped", 0),
            guidance_stops=sum(1 for e in evs if e.kind == "guidance" and "guidance stopped" in e.text),
            guidance_resumes=sum(1 for e in evs if e.kind == "guidance" and "guidance resumes" in e.text),
            fence_radius_m=link._fence()[0],
        )
        rec.write(SUMMARY_TOPIC, summary, res.final_state.t if res.final_state else 0.0)
    return summary
