"""Absolute physics checks (METHOD.md section 8), with the setups of test/test_solver_physics.py,
reported as numbers (the tests only assert them). Default solver settings unless stated."""
from __future__ import annotations

import math

import numpy as np

from . import scenes
from .common import deep_update, log, make_sim, still_air

G = 9.80665
P_ATM = 101325.0


def _sim(device, **sections):
    base = {"mesh": {"path": "icosphere:3", "size": 0.2}, "solver": {"device": device}}
    return make_sim(deep_update(base, sections))


def free_fall(device):
    sim = _sim(device, forces=still_air(gravity=[0.0, 0.0, -G]), solver={"dt": 1 / 60, "substeps": 4})
    z0 = sim.state().com[2]
    h = sim.cfg.solver.dt / sim.cfg.solver.substeps
    for _ in range(60):
        sim.step()
    t = sim.time
    z = sim.state().com[2] - z0
    exact = -0.5 * G * t * t
    discrete = exact - 0.5 * G * t * h
    return [{"check": "free fall z(1 s) vs -1/2 g t^2", "value": z, "reference": exact,
             "rel_error": abs(z - exact) / abs(exact),
             "note": f"first-order bias h/t = {h / t:.3g} expected; vs discrete -1/2 g t (t+h): "
                     f"{abs(z - discrete) / abs(exact):.2e}"}]


def rigid_vessel(device, dp0, area, cd, species="air", substeps=4, flow="bernoulli"):
    return _sim(device, **scenes.rigid_vessel(dp0, area, cd, species, substeps, flow))


def vessel_decay(device):
    from solver.config import GASES, R_GAS

    dp0, area, cd = 3000.0, math.pi * 0.005 ** 2, 0.62
    rows = []
    for flow in ("bernoulli", "isentropic"):
        sim = rigid_vessel(device, dp0, area, cd, flow=flow)
        st = sim.state()
        V = st.volume
        M = GASES["air"].molar_mass
        rs, T = R_GAS / M, sim.cfg.gas.temperature
        rho = P_ATM * M / (R_GAS * T)
        tau = 2 * V * math.sqrt(dp0) / (cd * area * rs * T * math.sqrt(2 * rho))
        sim.open_outlet(1.0)
        worst = 0.0
        while sim.time < 1.2 * tau:
            sim.step()
            st = sim.state()
            ref = dp0 * max(0.0, 1 - sim.time / tau) ** 2
            worst = max(worst, abs(st.excess_pressure - ref) / dp0)
        rows.append({"check": f"rigid vessel dP(t) = dP0 (1 - t/tau)^2 [{flow} outlet]", "value": worst,
                     "reference": 0.0, "rel_error": worst,
                     "note": f"worst |dP - closed form| / dP0 over 1.2 tau, tau = {tau:.4f} s (METHOD: ~0.17 s); "
                             "the closed form holds rho at ambient" + ("; isentropic is the solver default"
                                                                        if flow == "isentropic" else "")})
    return rows


def thrust_identity(device):
    dp0, area, cd = 2000.0, 3e-5, 0.7
    sim = rigid_vessel(device, dp0, area, cd, substeps=1)
    sim.open_outlet(0.5)
    worst = 0.0
    for _ in range(10):
        p_before = sim.state().pressure
        sim.step()
        st = sim.state()
        expected = 2 * cd * (0.5 * area) * (p_before - P_ATM)
        worst = max(worst, abs(np.linalg.norm(st.thrust) - expected) / expected)
    return [{"check": "thrust identity F = 2 Cd A dP [bernoulli]", "value": worst, "reference": 0.0,
             "rel_error": worst, "note": "max over 10 frames"}]


def helium_balloon(device, **forces):
    return _sim(device, **scenes.helium_balloon(**forces))


def buoyancy(device):
    from solver.config import GASES

    sim = helium_balloon(device, drag_coefficient=0.0)
    st = sim.state()
    m = 0.003 + st.moles * GASES["helium"].molar_mass
    expected = (sim.cfg.gas.ambient_density * st.volume * G - m * G) / m
    sim.step()
    a = sim.state().linear_velocity[2] / sim.time
    return [{"check": "buoyant acceleration at rest (F_b - m g) / m", "value": a, "reference": expected,
             "rel_error": abs(a - expected) / expected, "note": "METHOD: ~17.7 m/s^2 without added mass"}]


def terminal_ascent(device):
    from solver.config import GASES

    sim = helium_balloon(device)
    for _ in range(360):
        sim.step()
    st = sim.state()
    m = 0.003 + st.moles * GASES["helium"].molar_mass
    rho = sim.cfg.gas.ambient_density
    f_net = rho * st.volume * G - m * G
    r = (3 * st.volume / (4 * math.pi)) ** (1 / 3)
    vt = math.sqrt(2 * f_net / (rho * 0.47 * math.pi * r * r))
    v = st.linear_velocity[2]
    return [{"check": "terminal ascent speed after 3 s vs sqrt(2 F / (rho Cd A))", "value": v, "reference": vt,
             "rel_error": abs(v - vt) / vt, "note": f"closed form {vt:.3f} m/s vs METHOD's ~2.2 m/s "
                                                    f"({abs(vt - 2.2) / 2.2:.1%} apart)"}]


def angular_acceleration(device):
    area = 2e-6
    sim = rigid_vessel(device, 3000.0, area, 1.0, species="air", substeps=4)
    x = sim.vertices()
    outlet = int(np.argmax(x[:, 0]))
    sim.set_outlet_vertex(outlet)
    sim.set_jet_direction([0.0, 1.0, 0.0])
    st0 = sim.state()
    inertia = sim.inertia_now()
    sim.open_outlet(1.0)
    sim.step()
    st = sim.state()
    F = np.array([0.0, -2 * 1.0 * area * (st0.pressure - P_ATM), 0.0])
    alpha_ref = np.linalg.solve(inertia, np.cross(x[outlet] - st0.com, F))
    alpha = st.angular_velocity / sim.time
    err = float(np.linalg.norm(alpha - alpha_ref) / np.linalg.norm(alpha_ref))
    return [{"check": "first-step angular acceleration vs I^-1 (r x F)", "value": float(np.linalg.norm(alpha)),
             "reference": float(np.linalg.norm(alpha_ref)), "rel_error": err, "note": "tangential jet at +x"}]


def spin_without_torque(device):
    """A taut balloon at rest in still air, outlet shut: nothing exerts a torque, so it must not
    turn. 12 kPa initial excess pressure against the rubber's 3 kPa: V0 = 1.086 x the mesh
    volume, the shell inflates in the first frames and then sits pre-strained (springs ~1% long)."""
    rows = []
    for method in ("gauss_seidel", "jacobi"):
        for substeps in (4, 16):
            sim = _sim(device, mesh={"path": "icosphere:3", "size": 0.28},
                       gas={"species": "helium", "initial_excess_pressure": 12000.0},
                       forces=still_air(), solver={"substeps": substeps, "iterations": 10, "method": method,
                                                   **({"guards": False} if _has_guards() else {})})
            for _ in range(60):
                sim.step()
            st = sim.state()
            w = float(np.linalg.norm(st.angular_velocity))
            rows.append({"check": f"spin without torque, {method}, substeps {substeps} x iterations 10",
                         "value": w, "reference": 0.0, "rel_error": w,
                         "note": "|omega| rad/s after 1 s of a taut balloon at rest (value is absolute)"})
    return rows


def _has_guards():
    from .common import solver_has

    return solver_has("guards")


def run_all(device) -> list[dict]:
    rows = []
    for fn in (free_fall, vessel_decay, thrust_identity, buoyancy, terminal_ascent, angular_acceleration,
               spin_without_torque):
        try:
            new = fn(device)
        except Exception as exc:  # a check that cannot run is reported, not fatal
            new = [{"check": fn.__name__, "note": f"failed: {type(exc).__name__}: {exc}"[:300]}]
        for r in new:
            log(f"  {r['check']}: value {r.get('value', float('nan')):.5g}, reference "
                f"{r.get('reference', float('nan')):.5g}, error {r.get('rel_error', float('nan')):.2e}")
        rows += new
    return rows
