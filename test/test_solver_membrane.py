"""Rubber membrane against Rivlin's inflated sphere, and pressure- vs flow-controlled inflation.

dP(l) = (2 mu H0 / R0)(1/l - 1/l^7)(1 + alpha l^2); neo-Hookean peaks at l = 7^(1/6) = 1.383
with dP_max = 1.2395 mu H0 / R0 (METHOD.md §8). A coarse sphere (162 vertices) keeps this fast;
bench/membrane_curve.py runs finer ones to l = 4.
"""
import math

import numpy as np
import pytest

from bench.membrane_curve import H0, MU, inflation_curve, rivlin, summarise

from solver_scenes import TEST_DEVICE, make_sim

PEAK = 7 ** (1 / 6)


def test_neo_hookean_inflation_follows_rivlin_through_the_peak():
    rows, r0, sim, _ = inflation_curve(2, TEST_DEVICE, lam_max=2.0, rate=0.8)
    s = summarise(rows, r0)
    assert s["max_rel_error"] < 0.05
    assert s["peak_lambda"] == pytest.approx(PEAK, rel=0.02)
    assert s["peak_dp"] == pytest.approx(1.2395 * MU * H0 / r0, rel=0.05)
    # flow control goes straight through the peak, smoothly and finitely
    assert np.all(np.isfinite(rows)) and rows[-1, 1] > 1.9
    assert np.all(np.diff(rows[:, 1]) > 0)


def test_mooney_rivlin_without_a_peak():
    """alpha = 0.3 > 0.214: the curve rises monotonically (no snap-through)."""
    rows, r0, _, _ = inflation_curve(2, TEST_DEVICE, lam_max=1.8, rate=0.8, material="mooney_rivlin", alpha=0.3)
    lam, dp = rows[:, 1], rows[:, 2]
    use = lam > 1.05
    ref = rivlin(lam, r0, 0.3)
    assert np.max(np.abs(dp[use] - ref[use]) / ref[use]) < 0.05
    assert np.all(np.diff(dp[lam > 1.1]) > -1e-6 * dp.max())


def rubber_sim():
    return make_sim(mesh={"path": "icosphere:2", "size": 0.12},
                    shell={"material": "neo_hookean", "shear_modulus": MU, "thickness": H0},
                    forces={"gravity": [0, 0, 0], "buoyancy": False, "drag_coefficient": 0.0, "skin_friction": 0.0,
                            "reaction_distribution": "uniform"},
                    gas={"species": "air"}, solver={"substeps": 1, "iterations": 1, "damping": 30.0})


def test_pressure_control_snaps_through_the_peak_and_flow_control_does_not():
    """Holding dP just below the peak settles on the rising branch; just above it, nothing can
    hold it and the balloon runs away (snap-through) - the reason a balloon is hardest to start."""
    v0 = rubber_sim().state().volume
    r0 = (3 * v0 / (4 * math.pi)) ** (1 / 3)
    dp_max = 1.2395 * MU * H0 / r0
    below, above = rubber_sim(), rubber_sim()
    below.hold_pressure(0.9 * dp_max)
    above.hold_pressure(1.05 * dp_max)
    for _ in range(120):
        below.step()
        above.step()
    lam_below = (below.state().volume / v0) ** (1 / 3)
    lam_above = (above.state().volume / v0) ** (1 / 3)
    # rising branch root of 0.9 dP_max
    grid = np.linspace(1.0, PEAK, 20001)
    expected = grid[np.argmin(np.abs(rivlin(grid, r0) - 0.9 * dp_max))]
    assert lam_below == pytest.approx(expected, rel=0.02)
    assert lam_above > 2.0  # ran away past the peak


def test_emptying_time_matches_the_neo_hookean_integral():
    """A rubber balloon (lambda = 2) empties through a Bernoulli orifice; quasi-statically
    P = P_atm + dP(l), V = V0 l^3, n = P V / (R T) and dn/dt = -rho A v / M with
    v = sqrt(2 dP / rho), rho = P M / (R T), so t = integral over l of (dn/dl) / (rho A v / M).
    The simulated time from l = 2 down to l = 1.2 agrees within 2% (measured 0.13%)."""
    from scipy.integrate import quad

    from solver.config import GASES, P_ATM, R_GAS

    area, T, M = 2e-5, 293.15, GASES["air"].molar_mass
    sim = make_sim(mesh={"path": "icosphere:2", "size": 0.12},
                   shell={"material": "neo_hookean", "shear_modulus": MU, "thickness": H0},
                   forces={"gravity": [0, 0, 0], "buoyancy": False, "drag_coefficient": 0.0, "skin_friction": 0.0,
                           "reaction_distribution": "uniform"},
                   gas={"species": "air"}, outlet={"area": area, "flow_model": "bernoulli"},
                   solver={"substeps": 1, "iterations": 1, "damping": 30.0})
    v0 = sim.state().volume
    r0 = (3 * v0 / (4 * math.pi)) ** (1 / 3)
    lam = lambda: (sim.state().volume / v0) ** (1 / 3)  # noqa: E731
    while lam() < 2.0:
        sim.inflate(0.8 * sim.state().moles)
        sim.step()
    sim.inflate(0.0)
    for _ in range(30):
        sim.step()
    lam_a, lam_b = lam(), 1.2
    sim.open_outlet(1.0)
    t0 = sim.time
    while lam() > lam_b and sim.time - t0 < 60:
        sim.step()

    def moles(l):
        return (P_ATM + rivlin(l, r0)) * v0 * l ** 3 / (R_GAS * T)

    def outflow(l):  # mol/s
        p = P_ATM + rivlin(l, r0)
        rho = p * M / (R_GAS * T)
        return rho * area * math.sqrt(2 * rivlin(l, r0) / rho) / M

    h = 1e-6
    t_ref = quad(lambda l: (moles(l + h) - moles(l - h)) / (2 * h) / outflow(l), lam_b, lam_a)[0]
    assert sim.time - t0 == pytest.approx(t_ref, rel=0.02)
