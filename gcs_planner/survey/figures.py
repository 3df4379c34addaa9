"""Figures of a survey like the seed's Figs. 4-13 (Hosseini & Mesbahi 2013): trajectory in
3-D and X-Y, speed and altitude, heading and sun incidence, bank and path angle, SOC and power
allocation, coverage range.  The plan's nodes as markers, the 1 s re-flight as lines; local
clock hours on the time axes; SI values (km where the seed draws km)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sitl_aircraft.integrator import StepAux
from sitl_aircraft.layout import STATE
from sitl_aircraft.model import sensor

from .audit import Audit
from .nlp import SurveyPlan, interval_values

__all__ = ["save_npz", "survey_figures"]

_AUX = {n: i for i, n in enumerate(StepAux._fields)}


def _hours(plan: SurveyPlan, t: np.ndarray) -> np.ndarray:
    return plan.mission.start_local_h + (np.asarray(t) - plan.t[0]) / 3600.0


def survey_figures(plan: SurveyPlan, aud: Audit, sun: Any, out: Path, stem: str) -> list[Path]:
    """Write the five figures into ``out`` and return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    st = aud.states
    th = _hours(plan, aud.t)
    tn = _hours(plan, plan.t)
    iv = interval_values(plan, sun)
    title = f"{plan.params.name}, {plan.objective}, {len(plan.t)} nodes"
    paths = []

    def save(fig: Any, name: str) -> None:
        fig.suptitle(title)
        fig.tight_layout()
        path = out / f"{stem}-{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    # Fig. 4 / 9: trajectory
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(st[:, STATE.y] / 1e3, st[:, STATE.x] / 1e3, st[:, STATE.h] / 1e3, lw=0.6)
    ax.scatter(plan.col("y") / 1e3, plan.col("x") / 1e3, plan.col("h") / 1e3, s=8, c="k")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_zlabel("altitude (km)")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(st[:, STATE.y] / 1e3, st[:, STATE.x] / 1e3, lw=0.6, label="flown at 1 s")
    ax2.plot(plan.col("y") / 1e3, plan.col("x") / 1e3, "k.", label="plan nodes")
    ax2.set_xlabel("east (km)")
    ax2.set_ylabel("north (km)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.legend()
    save(fig, "trajectory")

    # Fig. 5 / 10: speed and altitude
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    axs[0].plot(th, st[:, STATE.V], lw=0.6)
    axs[0].plot(tn, plan.col("V"), "k.")
    axs[0].set_ylabel("V (m/s)")
    axs[1].plot(th, st[:, STATE.h], lw=0.6)
    axs[1].plot(tn, plan.col("h"), "k.")
    axs[1].set_ylabel("altitude (m)")
    axs[1].set_xlabel("local time (h)")
    save(fig, "speed-altitude")

    # Fig. 6 / 11: heading and sun incidence, bank, path angle
    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    axs[0].plot(th, np.degrees(st[:, STATE.psi]), lw=0.6, label="heading psi")
    mu = np.clip(aud.aux[:, _AUX["mu"]], -1.0, 1.0)
    axs[0].plot(th[:-1], np.degrees(np.arccos(mu)), lw=0.6, label="sun incidence i")
    axs[0].set_ylabel("deg")
    axs[0].legend()
    axs[1].plot(th[:-1], np.degrees(aud.refs[:, 8]), lw=0.6)
    axs[1].step(tn[:-1], np.degrees(plan.ctrl("phi")), "k", where="post", lw=0.8)
    axs[1].set_ylabel("bank phi (deg)")
    axs[2].plot(th, np.degrees(st[:, STATE.gamma]), lw=0.6)
    axs[2].step(tn[:-1], np.degrees(plan.ctrl("gamma")), "k", where="post", lw=0.8)
    axs[2].set_ylabel("path angle gamma (deg)")
    axs[2].set_xlabel("local time (h)")
    save(fig, "attitude")

    # Fig. 7 / 12: SOC and power allocation
    fig, axs = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    axs[0].plot(th, aud.soc, lw=0.8, label="flown at 1 s")
    axs[0].plot(tn, plan.soc, "k.", label="plan")
    axs[0].set_ylabel("SOC")
    axs[0].legend()
    p_batt_out = -plan.ctrl("P_battery")
    axs[1].step(tn[:-1], iv["p_sun"], where="post", label="sun")
    axs[1].step(tn[:-1], p_batt_out, where="post", label="battery (out)")
    axs[1].step(tn[:-1], iv["p_eng"], where="post", label="engine")
    axs[1].step(tn[:-1], iv["p_sun"] + p_batt_out - iv["p_eng"], where="post", label="total P_Tot (eq. 16)")
    axs[1].set_ylabel("power (W), plan")
    axs[1].set_xlabel("local time (h)")
    axs[1].legend(fontsize=8)
    save(fig, "power")

    # Fig. 8 / 13: coverage range
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(th, sensor.coverage_range_exact(st[:, STATE.h], plan.params.sensor), lw=0.6, label="flown at 1 s, eq. (1)")
    ax.step(tn[:-1], iv["cov"], "k", where="post", lw=0.8, label="plan, interval mean")
    ax.set_ylabel("coverage range c (m)")
    ax.set_xlabel("local time (h)")
    ax.legend()
    save(fig, "coverage")
    return paths


def save_npz(plan: SurveyPlan, aud: Audit, path: Path) -> Path:
    """The plan (nodes, controls) and its 1 s re-flight as a NumPy archive."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, t=plan.t, X=plan.X, U=plan.U, audit_t=aud.t, audit_states=aud.states, audit_aux=aud.aux)
    return path
