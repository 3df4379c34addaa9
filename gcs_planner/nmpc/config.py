"""Configuration of the NMPC (paper Sec. II.B, eq. 27, with the published-run details of
docs/reference.md, "Numerics"), a frozen dataclass loadable from a TOML table.

Units: SI, radians; energies in the objective are in MJ (as the published runs, whose
GEKKO objective was the total energy in MJ summed over every horizon node).  Weights:

* ``move_cost_*``: l1 cost of a control move per unit of the control per step (MJ/N, MJ/rad),
  the published runs' GEKKO ``DCOST`` (thrust 0.002, alpha 1.4, bank 2.0).
* ``radius_weight``: l1 cost of exceeding the soft station radius, MJ per metre per node
  (the published runs' ``WSPHI`` = 10).
* ``objective``: which stage terms the horizon maximises (docs/survey.md, "In the loop"):
  ``energy`` (the paper's eq. 27: the total energy E + m g (h - h0) in MJ summed over the
  nodes; the default, exactly the published runs' objective), ``coverage`` or
  ``coverage+energy``.  The coverage objectives sum dimensionless stage terms over the nodes
  k = 1..N: ``coverage_weight`` x c(h_k) / c_max (the smoothed coverage range of Hosseini &
  Mesbahi eq. 1 over its peak: the node's share of eq. 13's integral, c(h_k) dt, over the best
  possible c_max dt) plus, for ``coverage+energy``, ``energy_weight`` x (E_k + m g (h_k - h0)) /
  E_capacity (the total energy in full batteries); the move and radius costs are added as
  they are (their MJ read as units of this objective).  The
  defaults 1 and 0.1 weigh a full battery like a tenth of the best coverage, the survey's
  ``--soc-weight`` 0.1.  They need an aircraft with a sensor (``[sensor] model = "linear"``).

Loading validates every key: an unknown key, a wrong type or a value outside its range raises
:class:`~sitl_aircraft.params.ConfigError` naming the key (``nmpc.dt``), the style of
:func:`sitl_aircraft.params.build_config`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

from sitl_aircraft.params import ConfigError, build_config

__all__ = ["NmpcConfig", "IpoptOptions", "TRANSCRIPTIONS", "OBJECTIVES", "SCHEMES", "nmpc_config_from_dict"]

#: Selectable transcriptions (see :mod:`gcs_planner.nmpc.transcription`).
TRANSCRIPTIONS = ("implicit-euler", "trapezoidal", "rk4", "radau", "truth")

#: Selectable objectives (module docstring): the energy of eq. (27), the coverage of eq. (13), both.
OBJECTIVES = ("energy", "coverage", "coverage+energy")

#: How the warm re-plans are solved (:mod:`gcs_planner.nmpc.rti`): ``ipopt`` to convergence (the
#: reference), ``rti`` one SQP step on HPIPM's stage-wise QP (the real-time iteration; IPOPT for
#: the cold solves and where a step's plan fails its check).
SCHEMES = ("ipopt", "rti")


def _f(default: float, lo: float, hi: float, doc: str, unit: str = "") -> Any:
    return field(default=default, metadata={"range": (lo, hi), "doc": doc, "unit": unit})


def _i(default: int, lo: int, hi: int, doc: str) -> Any:
    return field(default=default, metadata={"range": (lo, hi), "doc": doc, "int": True})


@dataclass(frozen=True)
class IpoptOptions:
    """IPOPT settings (linear solver MUMPS: the PyPI casadi wheel has no HSL)."""

    linear_solver: str = field(default="mumps", metadata={"doc": "IPOPT linear solver", "choices": ("mumps", "spral")})
    # tolerances, acceptable_iter, mu_init_warm, MUMPS settings: why these values
    # (docs/design.md, "IPOPT settings")
    tol: float = _f(1e-4, 1e-12, 1e-1, "IPOPT tol (scaled NLP error)")
    acceptable_tol: float = _f(1e-3, 1e-12, 1.0, "IPOPT acceptable_tol")
    acceptable_iter: int = _i(3, 0, 1000, "IPOPT acceptable_iter")
    constr_viol_tol: float = _f(1e-6, 1e-12, 1.0, "IPOPT constr_viol_tol")
    max_iter: int = _i(200, 1, 100000, "IPOPT max_iter")
    max_cpu_time: float = _f(5.0, 0.01, 1e5, "IPOPT max_cpu_time", "s")
    mu_init_cold: float = _f(1e-1, 1e-12, 1e3, "IPOPT mu_init for a cold solve")
    mu_init_warm: float = _f(1e-5, 1e-12, 1e3, "IPOPT mu_init for a warm-started solve")
    warm_start_bound_push: float = _f(1e-6, 1e-12, 1.0, "IPOPT warm_start_bound_push")
    warm_start_mult_bound_push: float = _f(1e-6, 1e-12, 1.0, "IPOPT warm_start_mult_bound_push")
    warm_start_slack_bound_push: float = _f(1e-6, 1e-12, 1.0, "IPOPT warm_start_slack_bound_push")
    hessian_approximation: str = field(
        default="exact", metadata={"doc": "IPOPT hessian_approximation", "choices": ("exact", "limited-memory")}
    )
    print_level: int = _i(0, 0, 12, "IPOPT print_level")
    mumps_scaling: bool = field(
        default=False, metadata={"doc": "MUMPS's own scaling and permuting (off: faster per iteration here)"}
    )
    # MUMPS's fill-reducing ordering (ICNTL(7)): 2 = AMF, the same iterates as the automatic
    # choice and less CPU on the banded KKT system of this horizon
    mumps_pivot_order: int = _i(2, 0, 7, "MUMPS ordering (ICNTL 7): 0 AMD, 2 AMF, 4 PORD, 5 METIS, 6 QAMD, 7 auto")


@dataclass(frozen=True)
class NmpcConfig:
    """The receding-horizon problem on the planning grid (:class:`~sitl_aircraft.mission.TimingGrid`,
    15 min horizon of 8 s steps, re-solved every 80 s) for the station
    (:class:`~sitl_aircraft.mission.Station`); both are handed to the solver, not set here."""

    # trapezoidal, not the published runs' implicit Euler: the truth flies its plans (winter 24 h
    # in the loop, plan minus truth total energy per 80 s period 0.02 kJ against 2.8 kJ) and the
    # day ends higher, at the same iterations: winter 33.61 MJ against 33.42, spring 59.00 against
    # 58.69, summer 82.63 against 82.32 (docs/design.md, "Transcriptions")
    transcription: str = field(default="trapezoidal", metadata={"doc": "transcription", "choices": TRANSCRIPTIONS})
    rk4_substeps: int = _i(4, 1, 64, "RK4 sub-steps per grid step (transcription rk4)")
    radau_degree: int = _i(3, 1, 9, "collocation points per grid step (transcription radau)")
    # move limits per step and their l1 costs (published runs)
    move_max_thrust: float = _f(50.0, 0.0, 1e4, "thrust move limit per step", "N")
    move_max_alpha: float = _f(0.03, 0.0, 1.0, "angle-of-attack move limit per step", "rad")
    move_max_bank: float = _f(0.0213, 0.0, 1.0, "bank move limit per step", "rad")
    move_cost_thrust: float = _f(0.002, 0.0, 1e3, "l1 thrust move cost", "MJ/N")
    move_cost_alpha: float = _f(1.4, 0.0, 1e5, "l1 alpha move cost", "MJ/rad")
    move_cost_bank: float = _f(2.0, 0.0, 1e5, "l1 bank move cost", "MJ/rad")
    # station keeping (the radii are the station's)
    radius_weight: float = _f(10.0, 0.0, 1e6, "l1 cost beyond the soft station radius", "MJ/(m node)")
    # objective and envelope
    objective_scale: float = _f(0.01, 1e-6, 1e3, "factor on the whole objective (IPOPT sees O(1) numbers)")
    # prox_weight: a warm solve also pays w/2 sum_k |(u_k - u_k,warm) / scale|^2 for moving the
    # guidance controls (T, alpha, bank; scales 100 N, 0.05 rad, 0.05 rad) away from the shifted
    # previous plan.  It convexifies the step where the plan's far half is re-routed (the Hessian
    # needs IPOPT's inertia correction less often) and the plan converges across solves as a
    # proximal-point iteration.  Winter 24 h in the loop, in memory, E_end / mean / p95 warm
    # iterations: 0 -> 33.66 MJ / 12.4 / 36; 3e-4 -> 33.63 / 10.2 / 26; 1e-3 -> 33.47 / 9.2 / 23
    prox_weight: float = _f(
        3e-4,
        0.0,
        1.0,
        "weight of the warm solves' proximal term on the scaled guidance controls (0: the published objective)",
    )
    objective: str = field(
        default="energy",
        metadata={"doc": "stage terms maximised: energy (eq. 27), coverage (eq. 13), or both", "choices": OBJECTIVES},
    )
    coverage_weight: float = _f(
        1.0, 0.0, 1e6, "weight of c(h_k)/c_max per node (objectives coverage, coverage+energy)", "1/node"
    )
    energy_weight: float = _f(
        0.1, 0.0, 1e6, "weight of the total energy in full batteries per node (objective coverage+energy)", "1/node"
    )
    altitude_weight: float = _f(
        1.0,
        0.0,
        10.0,
        "weight of the potential energy m g (h - h0) against the battery's in the objective (1: the "
        "paper's total energy)",
    )
    v_min: float = _f(15.0, 1.0, 200.0, "airspeed lower bound (keeps 1/V finite)", "m/s")
    v_max: float = _f(60.0, 1.0, 300.0, "airspeed upper bound", "m/s")
    e_min: float = _f(0.0, 0.0, 1e12, "battery energy lower bound", "J")
    scheme: str = field(
        default="ipopt",
        metadata={
            "doc": "warm re-plans: ipopt (to convergence) or rti (one SQP step on HPIPM's QP)",
            "choices": SCHEMES,
        },
    )
    ipopt: IpoptOptions = field(default_factory=IpoptOptions, metadata={"doc": "IPOPT options"})

    def __post_init__(self) -> None:
        if self.v_min >= self.v_max:
            raise ConfigError("nmpc.v_min must be below nmpc.v_max")
        if self.scheme == "rti" and self.transcription == "radau":
            raise ConfigError(
                "nmpc.scheme = rti needs a transcription without collocation states: trapezoidal, implicit-euler or rk4"
            )

    def replace(self, **changes: Any) -> "NmpcConfig":
        """A copy with fields replaced (``ipopt`` may be a mapping of IPOPT fields to change)."""
        ip = changes.get("ipopt")
        if isinstance(ip, Mapping):
            changes["ipopt"] = dataclasses.replace(self.ipopt, **ip)
        return dataclasses.replace(self, **changes)


#: Keys that moved out of ``[nmpc]``: the grid and the station are the planning's, not the NMPC's.
_MOVED = {
    "dt": "grid.node_s",
    "shift_s": "grid.shift_s",
    "horizon_s": "grid.horizon_s",
    "radius_soft": "station.radius",
    "radius_hard": "station.radius_hard",
}


def nmpc_config_from_dict(data: Mapping[str, Any], path: str = "nmpc") -> NmpcConfig:
    """Validate a mapping (the ``[nmpc]`` TOML table, optional ``[nmpc.ipopt]``) into
    :class:`NmpcConfig`; missing keys take the published-run defaults."""
    if isinstance(data, Mapping):
        for key, where in _MOVED.items():
            if key in data:
                raise ConfigError(f"{path}.{key} is no longer an NMPC setting: set {where} instead")
    return build_config(NmpcConfig, data, path)
