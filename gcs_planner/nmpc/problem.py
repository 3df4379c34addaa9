"""The NMPC problem of the paper, eq. (27), independent of its transcription.

Decision variables, in N = horizon/dt blocks (one per grid interval k = 0..N-1, so that the
warm start shifts whole blocks):

    u_k  = (T, alpha, bank, P_battery)       controls held on [t_k, t_{k+1})
    s_k  = (s_T, s_alpha, s_bank, s_r)        l1 slacks: |u_k - u_{k-1}| <= s <= move limit,
                                             radius beyond the soft limit <= s_r
    x_k+1 = (x, y, h, V, gamma, psi, E)      the state at node k+1 (node 0 is a parameter)
    z_k                                      transcription-specific (collocation states)

Parameters: the initial state x_0 (7), the previous applied controls (3, for the first
move limit), the sun at every node (5 per node, :class:`~sitl_aircraft.model.dynamics.SunSample`
from :meth:`~sitl_aircraft.sun.SunTable.sample`) and h_0 of the potential energy.

Objective (published runs): minimise  scale * sum_k [ -E_total(x_k+1)/MJ + c . s_k ],
E_total = E_batt + m g (h - h_0), so the total energy is maximised at every horizon node.
A warm solve adds a proximal term on the guidance controls (``NmpcConfig.prox_weight``).

Constraints per block: the transcription's dynamics defects and power balance
(eq. 23: P_solar - P_battery - P_N >= 0, dt-integrated by some transcriptions), the soft radius
(x^2 + y^2 - R^2)/(2R) - s_r <= 0 (~ r - R near the circle, smooth, no sqrt), the hard radius
(x^2 + y^2)/R_hard^2 <= 1, and the move limits -s <= u_k - u_{k-1} <= s.
Bounds: envelope (alpha, bank, thrust, gamma, h, V), |P_battery| <= 11 kW, E <= E_max.

Everything IPOPT sees is scaled to O(1): a variable w is stored as w / scale (E in MJ, x and
y in km, power in kW ...) and each constraint is divided by a typical magnitude.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_planner.nmpc.config import NmpcConfig
from sitl_aircraft.layout import CONTROL, STATE, Field, Layout
from sitl_aircraft.mission import Station, TimingGrid
from sitl_aircraft.model import dynamics
from sitl_aircraft.model.dynamics import SunSample
from sitl_aircraft.params import AircraftParams

__all__ = [
    "NmpcProblem",
    "N_X",
    "N_U",
    "N_S",
    "N_SUN",
    "N_WIND",
    "N_ENV",
    "SLACK",
    "BLOCK_U",
    "BLOCK_S",
    "BLOCK_X",
    "BLOCK_EXTRA",
    "STATE_SCALE",
    "CONTROL_SCALE",
]

N_X = len(STATE)  # x, y, h, V, gamma, psi, E
N_U = len(CONTROL)  # T, alpha, bank, P_battery
#: The l1 slacks of a block: the three control moves and the excess over the soft radius.
SLACK = Layout(
    "slack",
    (
        Field("s_T", "N", "thrust move"),
        Field("s_alpha", "rad", "angle-of-attack move"),
        Field("s_bank", "rad", "bank move"),
        Field("s_r", "m", "excess over the soft radius"),
    ),
)
N_S = len(SLACK)
N_SUN = len(SunSample._fields)
#: The wind over the horizon in the parameters (north, east, m/s).
N_WIND = 2
#: A node's environment in the NLP: the sun sample, then the wind.
N_ENV = N_SUN + N_WIND


def _size(v: Any) -> int:
    """Entries of a node's environment (a CasADi vector, a sequence or a SunSample)."""
    numel = getattr(v, "numel", None)
    return int(numel()) if callable(numel) else len(v)


#: One block of decision variables (grid interval k): its controls, its slacks, the state at its
#: right node, then the transcription's extra variables from ``BLOCK_EXTRA`` on.
BLOCK_U = slice(0, N_U)
BLOCK_S = slice(N_U, N_U + N_S)
BLOCK_X = slice(N_U + N_S, N_U + N_S + N_X)
BLOCK_EXTRA = N_U + N_S + N_X
#: The guidance controls (T, alpha, bank) whose moves are limited, and the slack of each move.
MOVES = ((CONTROL.T, SLACK.s_T), (CONTROL.alpha, SLACK.s_alpha), (CONTROL.bank, SLACK.s_bank))
N_G = len(MOVES)
#: Constraints of a block beyond the transcription's: soft and hard radius, two per move limit.
N_G_STATION = 2
N_G_MOVES = 2 * N_G

#: Scales of the states (x, y, h, V, gamma, psi, E): m, m, m, m/s, rad, rad, J.
STATE_SCALE = np.array([1000.0, 1000.0, 1000.0, 10.0, 0.05, 1.0, 1e6])
#: Scales of the controls (T, alpha, bank, P_battery): N, rad, rad, W.
CONTROL_SCALE = np.array([100.0, 0.05, 0.05, 1000.0])
#: Scales of the slacks (s_T, s_alpha, s_bank in control units per step, s_r in m).
SLACK_SCALE = np.array([10.0, 0.01, 0.01, 10.0])
#: Typical magnitudes that divide the constraints: power balance (W), soft radius (m).
POWER_SCALE = 1000.0
RADIUS_G_SCALE = 100.0


@dataclass
class NmpcProblem:
    """Sizes, scales, bounds and the model functions of eq. (27) for one parameter set, on
    the planning grid (``grid``) for the station (default: the aircraft's)."""

    params: AircraftParams
    config: NmpcConfig
    grid: TimingGrid = field(default_factory=TimingGrid)
    station: Station | None = None

    def __post_init__(self) -> None:
        if self.station is None:
            self.station = Station.of(self.params)
        self.n = self.grid.n_steps
        self.dt = self.grid.node_s
        self.mass_g = self.params.mass * self.params.atmosphere.g
        self._mu_air = dynamics.ModelConstants.of(self.params).mu

    # ---- the model, written once in sitl_aircraft.model --------------------------------------
    def rates(self, x: Any, u: Any, sun: Any) -> list[Any]:
        """Time derivative of the 7 states under controls (T, alpha, bank, P_battery):
        eqs. (4)-(9) and E_dot = P_battery (24), the ground track carried by the wind as in the
        truth (:mod:`sitl_aircraft.integrator`): ``sun`` is a node's environment, the sun
        sample (5) and, in the NLP, the wind (north, east, m/s) after it.  Works on CasADi
        symbols."""
        h, v, gam, psi = x[STATE.h], x[STATE.V], x[STATE.gamma], x[STATE.psi]
        r = dynamics.flight_rates(
            h, v, gam, psi, u[CONTROL.T], u[CONTROL.alpha], u[CONTROL.bank], self.params, self._mu_air
        )
        x_dot, y_dot = r.x_dot, r.y_dot
        if _size(sun) >= N_ENV:
            x_dot, y_dot = x_dot + sun[N_SUN], y_dot + sun[N_SUN + 1]
        return [x_dot, y_dot, r.h_dot, r.v_dot, r.gamma_dot, r.psi_dot, u[CONTROL.P_battery]]  # the STATE layout

    def net_power(self, x: Any, u: Any, sun: Any) -> Any:
        """P_solar - P_N (W), the power the battery may take (eq. 23 with P_battery moved out)."""
        h, v, gam, psi = x[STATE.h], x[STATE.V], x[STATE.gamma], x[STATE.psi]
        s = SunSample(*(sun[i] for i in range(N_SUN)))
        pw = dynamics.powers(h, v, gam, psi, u[CONTROL.T], u[CONTROL.alpha], u[CONTROL.bank], s, self.params)
        return pw.solar - pw.required

    def total_energy(self, x: Any, h0: Any) -> Any:
        """E_batt + m g (h - h0), J (eqs. 25-26)."""
        return dynamics.total_energy(x[STATE.E], x[STATE.h], h0, self.params)

    # ---- bounds -------------------------------------------------------------------------------
    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Physical lower/upper bounds of the 7 states."""
        lim, c, r = self.params.limits, self.config, self.station.radius_hard
        inf = np.inf
        lb = np.array([-r, -r, lim.h_min, c.v_min, -lim.gamma_max, -inf, c.e_min])
        ub = np.array([r, r, lim.h_max, c.v_max, lim.gamma_max, inf, self.params.battery.capacity])
        return lb, ub

    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Physical lower/upper bounds of (T, alpha, bank, P_battery)."""
        lim, b = self.params.limits, self.params.battery
        lb = np.array([lim.thrust_min, lim.alpha_min, -lim.bank_max, -b.discharge_limit])
        ub = np.array([lim.thrust_max, lim.alpha_max, lim.bank_max, b.charge_limit])
        return lb, ub

    def slack_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Physical bounds of the slacks: the move limits are the slacks' upper bounds."""
        c = self.config
        return (np.zeros(N_S), np.array([c.move_max_thrust, c.move_max_alpha, c.move_max_bank, np.inf]))

    @property
    def move_costs(self) -> np.ndarray:
        """l1 costs of (s_T, s_alpha, s_bank, s_r) in MJ per unit."""
        c = self.config
        return np.array([c.move_cost_thrust, c.move_cost_alpha, c.move_cost_bank, c.radius_weight])

    # ---- parameters ---------------------------------------------------------------------------
    @property
    def n_par(self) -> int:
        return N_X + N_G + N_SUN * (self.n + 1) + 1 + N_WIND

    def pack_params(
        self, x0: np.ndarray, u_prev: np.ndarray, sun: SunSample, h0: float, wind: tuple[float, float] = (0.0, 0.0)
    ) -> np.ndarray:
        """Parameter vector: x0 (7), u_prev (the 3 guidance controls), sun at the N+1 nodes
        (node-major, 5 each), h0, the wind over the horizon (north, east, m/s)."""
        sun_m = np.vstack([np.broadcast_to(np.asarray(a, dtype=float), (self.n + 1,)) for a in sun])  # (5, N+1)
        return np.concatenate(
            [
                np.asarray(x0, float),
                np.asarray(u_prev, float)[:N_G],
                sun_m.T.ravel(),
                [float(h0)],
                np.asarray(wind, dtype=float).reshape(N_WIND),
            ]
        )

    def unpack_params(self, p: Any) -> tuple[Any, Any, list[Any], Any]:
        """(x0, u_prev, [sun_0 .. sun_N], h0) of a (symbolic) parameter vector."""
        x0 = p[0:N_X]
        u_prev = p[N_X : N_X + N_G]
        o = N_X + N_G
        suns = [p[o + N_SUN * i : o + N_SUN * (i + 1)] for i in range(self.n + 1)]
        return x0, u_prev, suns, p[o + N_SUN * (self.n + 1)]

    def wind_of(self, p: Any) -> Any:
        """The wind (north, east, m/s) of a (symbolic) parameter vector."""
        return p[self.n_par - N_WIND : self.n_par]
