"""The aircraft and energy model (paper eqs. 1-26) against published values and physics."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from sitl_aircraft.integrator import TruthStep
from sitl_aircraft.model import (
    SunSample,
    density,
    flight_rates,
    lift_drag,
    obliquity,
    panel_efficiency,
    power_required,
    powers,
    viscosity,
)
from sitl_aircraft.model.dynamics import ModelConstants


def test_reference_constants(params):
    """docs/reference.md: rho(18 288 m) = 0.11534, mu = 1.4217e-5, capacity 172.242 MJ, E0 34.448 MJ."""
    assert density(18288.0, params.atmosphere) == pytest.approx(0.11534, abs=1e-5)
    assert viscosity(params.atmosphere, params.aero) == pytest.approx(1.4217e-5, rel=1e-4)
    assert params.battery.capacity == pytest.approx(172.242e6, abs=1e3)
    assert params.battery.initial_energy == pytest.approx(34.448e6, abs=1e3)
    assert params.aero.chord == pytest.approx(1.41421, abs=1e-5)


def test_panel_efficiency_at_1000(params):
    """Eq. (15), Table 7: about 27.4 % at 1000 W/m^2."""
    assert panel_efficiency(1000.0, params.panel) == pytest.approx(0.2745, abs=5e-4)


def test_power_required_at_trim(params):
    """docs/reference.md, "Minimum-power trim": T = 74.42 N at V = 32.589 m/s needs P_N = 2863.3 W (eqs. 18-22)."""
    rho = density(18288.0, params.atmosphere)
    assert power_required(74.42, 32.589, rho, params.propulsion) == pytest.approx(2863.3, abs=3.0)


def _random_inputs(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.array([18288, 20, -0.087, -math.pi, 0.01, 0.0, -0.087, -1, -1, 0.0, 0.0, 1.0])
    hi = np.array([24289, 55, 0.087, math.pi, 500, 0.1745, 0.087, 1, 1, 1.0, 1420, 38.0])
    return lo + (hi - lo) * rng.random((n, lo.size))


def _model_outputs(row, params, mu):
    h, v, gam, psi, t, a, phi, sn, se, su, e0, am = row
    norm = (sn * sn + se * se + su * su) ** 0.5
    sun = SunSample(sn / norm, se / norm, su / norm, e0, am)
    r = flight_rates(h, v, gam, psi, t, a, phi, params, mu)
    pw = powers(h, v, gam, psi, t, a, phi, sun, params)
    return list(r) + list(pw)


def test_float_numpy_casadi_agree(params):
    """One model on floats, numpy arrays and CasADi symbols: equal to 1e-12 relative."""
    mu = ModelConstants.of(params).mu
    rows = _random_inputs(200)
    sym = ca.SX.sym("z", rows.shape[1])
    fn = ca.Function("m", [sym], [ca.vertcat(*_model_outputs([sym[i] for i in range(rows.shape[1])], params, mu))])
    vec = np.array(_model_outputs(rows.T, params, mu))  # numpy, all rows at once
    for k, row in enumerate(rows):
        f = np.array(_model_outputs([float(v) for v in row], params, mu))
        c = np.asarray(fn(row)).ravel()
        scale = np.maximum(np.abs(f), 1e-300)
        assert np.all(np.abs(c - f) <= 1e-12 * scale + 1e-300), (k, f, c)
        assert np.all(np.abs(vec[:, k] - f) <= 1e-12 * scale + 1e-300), (k, f, vec[:, k])


def test_glide_energy_rate_is_minus_drag_power(params):
    """No thrust: d(E_kin + E_pot)/dt = m V V_dot + m g h_dot = -D V (eqs. 4, 7)."""
    mu = ModelConstants.of(params).mu
    for row in _random_inputs(50, seed=3):
        h, v, gam, psi, _, a, phi = (float(x) for x in row[:7])
        r = flight_rates(h, v, gam, psi, 0.0, a, phi, params, mu)
        _, drag = lift_drag(density(h, params.atmosphere), v, a, mu, params.aero)
        de = params.mass * v * r.v_dot + params.mass * params.atmosphere.g * r.h_dot
        assert de == pytest.approx(-drag * v, rel=1e-12)


def test_simulated_glide_loses_drag_work(params):
    """The truth integrator (RK4, 1 s) over 200 s of dark unpowered glide: the mechanical
    energy lost equals the drag work within 0.1 % (and the battery pays only the payload)."""
    step = TruthStep(params, 1.0)
    mu = ModelConstants.of(params).mu
    x = np.array([0.0, 0.0, 20000.0, 34.0, 0.0, 0.0, 1e8])
    u = np.array([0.0, 0.07, 0.0])
    dark = SunSample(0.0, 0.0, -1.0, 0.0, 37.9)
    m, g = params.mass, params.atmosphere.g
    e_mech0 = 0.5 * m * x[3] ** 2 + m * g * x[2]
    work = 0.0
    for _ in range(200):
        _, drag0 = lift_drag(density(x[2], params.atmosphere), x[3], u[1], mu, params.aero)
        xn, aux = step(x, u, dark)
        _, drag1 = lift_drag(density(xn[2], params.atmosphere), xn[3], u[1], mu, params.aero)
        work += 0.5 * (drag0 * x[3] + drag1 * xn[3])
        assert aux.p_solar == 0.0
        assert aux.p_battery == pytest.approx(-params.propulsion.payload_power, rel=1e-9)
        x = xn
    e_mech1 = 0.5 * m * x[3] ** 2 + m * g * x[2]
    assert (e_mech0 - e_mech1) == pytest.approx(work, rel=1e-3)


def test_battery_never_exceeds_capacity_or_goes_negative(params):
    step = TruthStep(params, 1.0)
    bright = SunSample(0.0, 0.0, 1.0, 1400.0, 1.0)
    x = np.array([0.0, 0.0, 18288.0, 32.59, 0.0, 0.0, params.battery.capacity - 5e3])
    u = np.array([74.42, 0.0683, 0.0])
    for _ in range(20):
        x, aux = step(x, u, bright)
        assert x[6] <= params.battery.capacity
    assert x[6] == params.battery.capacity
    assert aux.p_curtailed > 1000.0
    dark = SunSample(0.0, 0.0, -1.0, 0.0, 37.9)
    x[6] = 3000.0
    for _ in range(5):
        x, aux = step(x, u, dark)
        assert x[6] >= 0.0
    assert aux.thrust == 0.0  # empty battery: no thrust, the aircraft glides


class TestObliquity:
    """Frame: north-east-up, heading clockwise from north, bank right wing down positive."""

    def test_level_wing_sees_cos_zenith(self):
        z = math.radians(11.65)  # summer noon at Albuquerque
        sun = (math.cos(math.pi) * math.sin(z), math.sin(math.pi) * math.sin(z), math.cos(z))  # due south
        assert obliquity(0.0, 0.0, 0.3, *sun) == pytest.approx(math.cos(z), abs=1e-12)

    def test_banking_toward_sun_raises_it(self):
        z = math.radians(58.5)  # winter noon, sun due south
        sun = (-math.sin(z), 0.0, math.cos(z))
        heading_east = math.pi / 2  # right wing points south
        level = obliquity(0.068, 0.0, heading_east, *sun)
        toward = obliquity(0.068, math.radians(5), heading_east, *sun)
        away = obliquity(0.068, math.radians(-5), heading_east, *sun)
        assert toward > level > away
        assert toward == pytest.approx(math.cos(z - math.radians(5)), abs=0.01)

    def test_pitching_up_flying_away_from_sun_raises_it(self):
        """Pitch tilts the normal backwards: flying north with the sun in the south."""
        z = math.radians(58.5)
        sun = (-math.sin(z), 0.0, math.cos(z))
        assert obliquity(0.1, 0.0, 0.0, *sun) > obliquity(0.0, 0.0, 0.0, *sun)
        assert obliquity(0.1, 0.0, math.pi, *sun) < obliquity(0.0, 0.0, math.pi, *sun)
