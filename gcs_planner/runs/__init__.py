"""Runs: what flies the planner loop end to end.

* :mod:`.rehearse` -- a rehearsal (the SITL vehicle in a process of its own, over MAVLink on
  loopback, recorded to MCAP) and ``fly`` (a vehicle someone else started);
* :mod:`.standard_fly` -- ``fly`` over standard MAVLink (ArduPlane, PX4);
* :mod:`.standalone` -- the same loop in memory (no process, no socket, no recording): the
  day the forecasts' ``nmpc-loop`` and the day optimizer's seed fly;
* :mod:`.planners` -- the planner a run flies, by name.

The layers below (the loop, the planners, the forecasts, the day optimizer) never import a
run: what needs a whole flown day gets a flyer passed in (:data:`.standalone.nmpc_seed`,
:func:`.standalone.fly_nmpc_loop`).
"""
