"""The state machine's stage rule (paper Sec. II.D), one function for every flyer of it.

Stages: 1 level at h_min until the battery is full; 2 climb until h_max or until the battery
begins to drain; 3 level at the altitude where the climb ended until it drains; 4 glide down
to h_min; 5 level at h_min.  A new day begins at sunrise: stage 5 returns to stage 1 when the
sun rises, so multi-day runs and forecasts through a night repeat the day's plan (the paper
flies one day from dawn, where this never triggers).

The rule works on floats and on numpy arrays of cases alike (:func:`next_stage`): the 1 s
truth-model baseline (:class:`gcs_planner.planners.baselines.BaselineFlyer`) and the
vectorised quasi-steady forecast (:mod:`gcs_planner.forecast.steady`) both call it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl_aircraft.params import AircraftParams

__all__ = ["StageRule", "next_stage", "infer_stage", "DEFAULT_DRAIN_MARGIN", "DEFAULT_FULL_MARGIN", "LEVEL_OFF_M"]

DEFAULT_DRAIN_MARGIN = 0.02
DEFAULT_FULL_MARGIN = 0.001
#: The glide levels off this far above h_min (stage 4 -> 5), m.
LEVEL_OFF_M = 15.0


@dataclass(frozen=True)
class StageRule:
    """Thresholds of the stage changes, SI.

    "Full" is the battery within ``full_margin`` of capacity (0.1 %), "the battery begins to
    drain" more than ``drain_margin`` below it (2 %, 3.4 MJ for the published battery): the
    per-orbit swing of solar power would make one threshold chatter.
    """

    full: float  # J
    draining: float  # J
    h_min: float  # m
    h_max: float  # m

    @classmethod
    def of(
        cls, p: AircraftParams, drain_margin: float = DEFAULT_DRAIN_MARGIN, full_margin: float = DEFAULT_FULL_MARGIN
    ) -> "StageRule":
        cap = p.battery.capacity
        return cls(
            full=(1.0 - full_margin) * cap,
            draining=(1.0 - drain_margin) * cap,
            h_min=p.limits.h_min,
            h_max=p.limits.h_max,
        )

    def below(self, ceiling: float) -> "StageRule":
        """The rule with the climb ending at ``ceiling`` (m) where that is below h_max: the
        highest altitude at which the station's circle is flown steadily
        (:attr:`sitl_aircraft.trim.TrimTable.ceiling`)."""
        return dataclasses.replace(self, h_max=min(self.h_max, float(ceiling)))


def next_stage(rule: StageRule, stage: Any, h_level: Any, h: Any, e: Any, sunrise: Any = False) -> tuple[Any, Any]:
    """(stage, h_level) after seeing altitude ``h`` (m) and battery ``e`` (J); ``h_level`` is
    the altitude stage 3 holds (set where the climb ends); ``sunrise`` true where the sun rose
    since the last decision.  At most one change per call, as the paper's state machine."""
    stage = np.asarray(stage)
    h_level = np.asarray(h_level, dtype=float)
    to2 = (stage == 1) & (e >= rule.full)
    to3 = (stage == 2) & ((h >= rule.h_max - 1.0) | (e < rule.draining))
    to4 = (stage == 3) & (e < rule.draining)
    to5 = (stage == 4) & (h <= rule.h_min + LEVEL_OFF_M)
    to1 = (stage == 5) & np.asarray(sunrise, dtype=bool)
    new = np.where(to2, 2, np.where(to3, 3, np.where(to4, 4, np.where(to5, 5, np.where(to1, 1, stage)))))
    h_level = np.where(to3, np.maximum(h, rule.h_min), h_level)
    if new.ndim == 0:
        return int(new), float(h_level)
    return new, h_level


def infer_stage(rule: StageRule, h: Any, surplus: Any, e: Any) -> tuple[Any, Any]:
    """The stage a state machine would be in at a state seen without its history (a recorded
    or live state), from the energy balance rather than one instant's flight-path angle (an
    NMPC climbs and dives on every orbit): at h_min, stage 1 (it climbs if the battery
    fills); above it with a battery not draining, stage 2 (climbing) where the sun carries the
    level flight there (``surplus``, solar power minus the level orbit's power, W, > 0), else
    stage 3 (holding ``h`` until the battery drains); with a draining battery stage 4
    (gliding down).  Returns (stage, h_level)."""
    h = np.asarray(h, dtype=float)
    up = h > rule.h_min + LEVEL_OFF_M
    ok = np.asarray(e) >= rule.draining
    climbing = np.asarray(surplus) > 0.0
    stage = np.where(~up, 1, np.where(ok & climbing, 2, np.where(ok, 3, 4)))
    h_level = np.maximum(h, rule.h_min)
    if stage.ndim == 0:
        return int(stage), float(h_level)
    return stage, h_level
