"""Figures of the day optimum like the rehearsal report's: battery, altitude, airspeed and
power against the site's local time, the optimum's nodes solid, its re-simulation dashed
(matplotlib, Agg); and the solution as ``.npz``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sitl_aircraft.layout import AUX, STATE
from sitl_aircraft.model import dynamics
from sitl_aircraft.model.dynamics import SunSample

from .optimize import DayOptimum
from .resim import Resim

__all__ = ["day_figure", "save_npz", "plan_powers"]


def plan_powers(opt: DayOptimum) -> dict[str, np.ndarray]:
    """Solar, required and battery power (W) of each step of the optimum, at its right node
    (the model's own functions)."""
    st, u = opt.states[1:], opt.controls
    sun = SunSample(*opt.sun.sample(opt.t[1:]))
    pw = dynamics.powers(
        st[:, STATE.h], st[:, STATE.V], st[:, STATE.gamma], st[:, STATE.psi], u[:, 0], u[:, 1], u[:, 2], sun, opt.params
    )
    return {
        "p_solar": np.asarray(pw.solar, float),
        "p_required": np.asarray(pw.required, float),
        "p_battery": u[:, 3].copy(),
    }


def day_figure(opt: DayOptimum, resim: Resim | None, path: Path, title: str = "") -> Path:
    """Write the four-panel figure to ``path`` (PNG)."""
    from matplotlib.figure import Figure

    off = opt.params.site.utc_offset_h
    t0 = float(opt.t[0])
    midnight = np.floor((t0 + off * 3600.0) / 86400.0) * 86400.0 - off * 3600.0

    def clock(t: np.ndarray) -> np.ndarray:
        return (np.asarray(t, float) - midnight) / 3600.0

    fig = Figure(figsize=(10, 9), layout="constrained")
    ax = fig.subplots(4, 1, sharex=True)
    tp = clock(opt.t)
    st = opt.states
    lab = f"optimum ({opt.transcription}, {opt.final.dt:g} s)"
    ax[0].plot(tp, st[:, STATE.E] / 1e6, label=lab)
    ax[1].plot(tp, st[:, STATE.h] / 1e3, label=lab)
    ax[2].plot(tp, st[:, STATE.V], label=lab)
    pw = plan_powers(opt)
    for key, name in (("p_solar", "solar"), ("p_required", "required"), ("p_battery", "battery")):
        ax[3].plot(tp[1:], pw[key] / 1e3, label=f"{name} (optimum)")
    if resim is not None:
        tr = clock(resim.t)
        rl = "re-simulated (autopilot, 1 s truth)"
        ax[0].plot(tr, resim.states[:, STATE.E] / 1e6, "--", label=rl)
        ax[1].plot(tr, resim.states[:, STATE.h] / 1e3, "--", label=rl)
        ax[2].plot(tr, resim.states[:, STATE.V], "--", lw=0.6, label=rl)
        ax[3].plot(tr[1:], resim.aux[:, AUX.p_battery] / 1e3, "--", lw=0.6, label="battery (re-simulated)")
    ax[0].axhline(opt.params.battery.capacity / 1e6, color="0.6", lw=0.8)
    ax[0].set_ylabel("battery, MJ")
    ax[1].set_ylabel("altitude, km")
    ax[2].set_ylabel("airspeed, m/s")
    ax[3].set_ylabel("power, kW")
    ax[3].set_xlabel(f"local standard time (UTC{off:+g}), h")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7, loc="best")
    s = opt.summary()
    fig.suptitle(
        title
        or f"Day optimum: E_end {s['E_end_MJ']:.2f} MJ"
        + (f", re-simulated {resim.states[-1, STATE.E] / 1e6:.2f} MJ" if resim is not None else "")
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def save_npz(opt: DayOptimum, resim: Resim | None, path: Path) -> Path:
    """The solution (node times, states, controls, powers) and the re-simulation at 1 s."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data: dict[str, Any] = {
        "t": opt.t,
        "states": opt.states,
        "controls": opt.controls,
        "node_s": opt.final.dt,
        "state_names": np.array(list(STATE)),
        **plan_powers(opt),
    }
    if resim is not None:
        data.update(resim_t=resim.t, resim_states=resim.states, resim_aux=resim.aux)
    np.savez_compressed(path, **data)
    return path
