"""The model variants of Hosseini & Mesbahi 2013 inside the one aircraft model: drag polar,
constant propeller efficiency (eq. 2), constant cells and irradiance (eq. 3) with the
incidence of eqs. (4)-(5), the Li-S equivalent circuit (eqs. 6-9), the coverage range (eq. 1),
and the map of the seed's controls (n_v, n_h, T) onto ours (eqs. 10-12)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from sitl_aircraft.integrator import TruthStep
from sitl_aircraft.layout import STATE
from sitl_aircraft.model import battery, dynamics, sensor
from sitl_aircraft.model.aero import lift_drag
from sitl_aircraft.model.atmosphere import density
from sitl_aircraft.params import ConfigError, apply_overrides, load_params


@pytest.fixture(scope="module")
def hp():
    return load_params("hosseini2013")


def test_presets_and_defaults(hp):
    m = load_params("martin2018")
    assert (m.aero.model, m.propulsion.model, m.battery.model, m.panel.model, m.solar.model, m.sensor.model) == (
        "fits",
        "actuator_disk",
        "ideal",
        "fit",
        "dni_fit",
        "none",
    )
    assert m.battery.energy_min == 0.0 and m.battery.energy_max == m.battery.capacity
    assert hp.aero.wing_area == 1.566 and math.isclose(hp.aero.aspect_ratio, 7.11**2 / 1.566, rel_tol=1e-6)
    assert math.isclose(hp.battery.capacity, 26.4 * 3600 * 12.6)
    pr = load_params("hosseini2013-printed")
    assert pr.aero.wing_area == 0.1566 and math.isclose(pr.aero.aspect_ratio, 0.711**2 / 0.1566, rel_tol=1e-6)
    assert pr.mass == hp.mass == 4.201 and pr.sensor == hp.sensor


def test_drag_polar(hp):
    rho, v, alpha = 1.1, 12.0, math.radians(5.0)
    lift, drag = lift_drag(rho, v, alpha, 1.8e-5, hp.aero)
    qs = 0.5 * rho * v * v * hp.aero.wing_area
    cl = hp.aero.cl_alpha * alpha
    k = 1.0 / (math.pi * 0.992 * hp.aero.aspect_ratio)
    assert lift == pytest.approx(qs * cl, rel=1e-12)
    assert drag == pytest.approx(qs * (0.020 + k * cl * cl), rel=1e-12)


def _seed_rates(n_v, n_h, thrust, h, v, gamma, psi, p):
    """Hosseini & Mesbahi eqs. (10)-(12), written out."""
    g, m, s = p.atmosphere.g, p.mass, p.aero.wing_area
    n = math.hypot(n_v, n_h)
    q = 0.5 * density(h, p.atmosphere) * v * v
    cl = n * m * g / (q * s)
    drag = q * s * (p.aero.cd0 + p.aero.induced_drag_factor * cl * cl)
    return (
        v * math.cos(psi) * math.cos(gamma),
        v * math.sin(psi) * math.cos(gamma),
        v * math.sin(gamma),
        ((thrust - drag) / (m * g) - math.sin(gamma)) * g,
        g / v * (n_v - math.cos(gamma)),
        g / v * n_h / math.cos(gamma),
    )


def test_seed_controls_map_onto_ours(hp):
    rng = np.random.default_rng(12)
    mu = dynamics.ModelConstants.of(hp).mu
    for _ in range(50):
        n_v, n_h, thrust = rng.uniform(0.3, 2.0), rng.uniform(-0.5, 0.5), rng.uniform(0.0, 10.0)
        h, v, gamma, psi = rng.uniform(0, 3000), rng.uniform(10, 25), rng.uniform(-0.1, 0.1), rng.uniform(-7, 7)
        t, alpha, phi = dynamics.controls_from_load_factors(n_v, n_h, thrust, h, v, hp)
        ours = dynamics.flight_rates(h, v, gamma, psi, t, alpha, phi, hp, mu)
        seed = _seed_rates(n_v, n_h, thrust, h, v, gamma, psi, hp)
        assert ours.x_dot == pytest.approx(seed[0], rel=1e-12, abs=1e-12)
        assert ours.y_dot == pytest.approx(seed[1], rel=1e-12, abs=1e-12)
        assert ours.h_dot == pytest.approx(seed[2], rel=1e-12, abs=1e-12)
        assert ours.v_dot == pytest.approx(seed[3], rel=1e-10, abs=1e-12)
        assert ours.gamma_dot == pytest.approx(seed[4], rel=1e-10, abs=1e-12)
        assert ours.psi_dot == pytest.approx(seed[5], rel=1e-10, abs=1e-12)
        assert dynamics.load_factors(h, v, alpha, phi, hp, mu) == pytest.approx((n_v, n_h), rel=1e-12, abs=1e-12)
    with pytest.raises(ValueError):
        dynamics.controls_from_load_factors(1.0, 0.0, 0.0, 20000.0, 30.0, load_params("martin2018"))


def _rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    if axis == 1:
        return np.array([[1, 0, 0], [0, c, s], [0, -s, c]])
    if axis == 2:
        return np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])
    return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])


def test_incidence_of_eqs_3_to_5(hp):
    """cos i = s_A . z, s_A = R1(phi) R2(gamma) R3(psi) s_E (eqs. 4-5) in the right-handed
    north-east-down frame (body z down, so the upper wing normal is -z), against eq. (14)."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        az, el = rng.uniform(0, 2 * math.pi), rng.uniform(0.05, 1.5)
        phi, gamma, psi = rng.uniform(-0.5, 0.5), rng.uniform(-0.15, 0.15), rng.uniform(-4, 4)
        s_e = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)])
        s_a = _rot(1, phi) @ _rot(2, gamma) @ _rot(3, psi) @ s_e
        cos_i = -s_a[2]
        sun = dynamics.SunSample(math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el), 1000.0, 1.5)
        pw = dynamics.powers(500.0, 10.0, gamma, psi, 2.0, math.radians(4.0), phi, sun, hp)
        assert pw.mu == pytest.approx(cos_i, abs=1e-12)
        # eq. (3); the smooth max(cos i, 0) of width 1e-3 moves it by less than 1e-6 / (4 cos i)
        assert pw.solar == pytest.approx(0.22 * 380.0 * 1.566 * max(cos_i, 0.0), abs=131.0 * 3e-4)
    night = dynamics.SunSample(0.0, 0.0, -0.2, 0.0, 37.92)
    assert dynamics.powers(500.0, 10.0, 0.0, 0.0, 2.0, 0.05, 0.3, night, hp).solar == 0.0


def test_propeller_power_eq2(hp):
    pw = dynamics.powers(100.0, 12.0, 0.0, 0.0, 3.0, 0.05, 0.0, dynamics.SunSample(0, 0, 1, 0, 1), hp)
    assert pw.required == pytest.approx(3.0 * 12.0 / 0.7, rel=1e-12)


def test_li_s_circuit_eqs_6_to_9(hp):
    b = hp.battery
    for p in (-30.0, -10.0, 0.0, 5.0, 30.0):  # W at the terminals, positive charging
        sd = battery.soc_rate(p, b)
        # eq. (6): the seed's P_Batt (positive discharging) from its SOC rate
        assert battery.seed_terminal_power(sd, b) == pytest.approx(-p, abs=1e-9)
        # eq. (9) as printed
        voc, r, q = b.open_circuit_voltage, b.internal_resistance, b.capacity_Ah * 3600.0
        if p != 0.0:
            assert sd == pytest.approx(-(voc - math.sqrt(voc * voc + 4 * p * r)) / (2 * q * r), rel=1e-9)
        i = battery.current(p, b)
        assert battery.energy_rate(p, b) == pytest.approx(p - r * i * i, rel=1e-12, abs=1e-12)
        assert battery.loss(p, b) >= 0.0
    assert battery.energy_rate(-30.0, b) < -30.0 and battery.energy_rate(30.0, b) < 30.0
    ideal = load_params("martin2018").battery
    assert battery.energy_rate(123.0, ideal) == 123.0
    x = ca.SX.sym("p")
    f = ca.Function("f", [x], [battery.energy_rate(x, b)])
    assert float(f(-20.0)) == pytest.approx(battery.energy_rate(-20.0, b), rel=1e-14)
    assert np.allclose(
        battery.energy_rate(np.array([-20.0, 20.0]), b), [battery.energy_rate(-20.0, b), battery.energy_rate(20.0, b)]
    )


def test_truth_step_stores_what_the_circuit_gives(hp):
    """The project's integrator flies the circuit: level flight at night drains P + R I^2."""
    step = TruthStep(hp, 1.0)
    _, alpha, phi = dynamics.controls_from_load_factors(1.0, 0.0, 0.0, 0.0, 10.0, hp)
    mu = dynamics.ModelConstants.of(hp).mu
    drag = lift_drag(density(0.0, hp.atmosphere), 10.0, alpha, mu, hp.aero)[1]
    x = np.array([0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.5 * hp.battery.capacity])
    xn, aux = step(x, np.array([drag, alpha, phi]), dynamics.SunSample(0.0, 0.0, -0.3, 0.0, 37.92))
    p_term = -drag * 10.0 / 0.7
    assert xn[STATE.E] - x[STATE.E] == pytest.approx(battery.energy_rate(p_term, hp.battery), rel=1e-6)
    # the battery management stops charging at soc_max and discharging at soc_min
    x[STATE.E] = hp.battery.energy_min
    xn, aux = step(x, np.array([drag, alpha, phi]), dynamics.SunSample(0.0, 0.0, -0.3, 0.0, 37.92))
    assert xn[STATE.E] == hp.battery.energy_min and aux.thrust == pytest.approx(0.0, abs=1e-12)
    x[STATE.E] = hp.battery.energy_max
    xn, aux = step(x, np.array([drag, alpha, phi]), dynamics.SunSample(0.0, 0.0, 1.0, 1360.0, 1.0))
    assert xn[STATE.E] == hp.battery.energy_max and aux.p_curtailed > 0.0


def test_coverage_range_eq1_smoothing_bound(hp):
    s = hp.sensor
    assert s.c_max == pytest.approx(500.0 * math.tan(math.radians(30.0)))
    z = np.linspace(-200.0, 2000.0, 220001)
    exact = sensor.coverage_range_exact(z, s)
    smooth = sensor.coverage_range(z, s)
    err = np.abs(smooth - exact)
    bound = sensor.COVERAGE_SMOOTHING / 2
    assert err.max() <= bound + 1e-9
    assert err.max() > 0.9 * bound  # the bound is attained near a corner: it is the right number
    assert np.all(exact[z >= s.h_0] == 0.0) and np.all(smooth[z >= s.h_0] <= bound)  # clamped above h_0
    assert sensor.coverage_range_exact(250.0, s) == pytest.approx(250.0 * math.tan(math.radians(30.0)))
    assert sensor.coverage_range_exact(625.0, s) == pytest.approx(0.5 * s.c_max)
    zs = ca.SX.sym("z")
    f = ca.Function("c", [zs], [sensor.coverage_range(zs, s)])
    assert float(f(333.0)) == pytest.approx(sensor.coverage_range(333.0, s), rel=1e-14)
    assert sensor.coverage_range(400.0, load_params("martin2018").sensor) == 0.0


def test_troposphere():
    hp = load_params("hosseini2013")
    assert density(0.0, hp.atmosphere) == pytest.approx(1.2250, abs=1e-4)
    assert density(3000.0, hp.atmosphere) == pytest.approx(0.9093, abs=1e-3)  # 1976 standard: 0.90925


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("battery.specific_energy_Wh_per_kg", 350.0, "specific_energy_Wh_per_kg"),
        ("battery.soc_min", 0.95, "soc_min"),
        ("sensor.h_0", 400.0, "sensor.h_0"),
        ("aero.model", "polar", "aero.model"),
        ("battery.discharge_limit", 5000.0, "V_oc^2"),
    ],
)
def test_bad_variant_values_refused(hp, key, value, words):
    with pytest.raises(ConfigError, match=words.replace("^", r"\^")):
        apply_overrides(hp, {key: value})
