"""Absolute physics checks (METHOD.md section 8), reported as numbers. The measurements
(measure_*) are shared with test/test_solver_physics.py, which asserts on them, and the scenes
with bench/scenes.py. Default solver settings unless stated."""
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


# ---- measurements (test/test_solver_physics.py asserts on the same numbers) --------------------
def measure_free_fall(sim, frames: int = 60) -> dict:
    """CoM drop z (m) after `frames` against -1/2 g t^2 (exact) and the symplectic-Euler
    -1/2 g t (t + h) (discrete, substep h)."""
    z0 = sim.state().com[2]
    h = sim.cfg.solver.dt / sim.cfg.solver.substeps
    for _ in range(frames):
        sim.step()
    t = sim.time
    z = sim.state().com[2] - z0
    return {"z": z, "exact": -0.5 * G * t * t, "discrete": -0.5 * G * t * (t + h), "h": h, "t": t}


def vessel_tau(sim, dp0: float, area: float, cd: float) -> float:
    """METHOD.md section 8: tau = 2 V sqrt(dP0) / (Cd A R_s T sqrt(2 rho)), rho at ambient (s)."""
    from solver.config import GASES, R_GAS

    M = GASES[sim.cfg.gas.species].molar_mass
    rs, T = R_GAS / M, sim.cfg.gas.temperature
    rho = P_ATM * M / (R_GAS * T)
    return 2 * sim.state().volume * math.sqrt(dp0) / (cd * area * rs * T * math.sqrt(2 * rho))


def measure_vessel_decay(sim, dp0: float, area: float, cd: float) -> dict:
    """Open the outlet; worst |dP - dP0 (1 - t/tau)^2| / dP0 over 1.2 tau."""
    tau = vessel_tau(sim, dp0, area, cd)
    sim.open_outlet(1.0)
    worst = 0.0
    while sim.time < 1.2 * tau:
        sim.step()
        ref = dp0 * max(0.0, 1 - sim.time / tau) ** 2
        worst = max(worst, abs(sim.state().excess_pressure - ref) / dp0)
    return {"tau": tau, "worst": worst}


def measure_thrust_identity(sim, area: float, cd: float, opening: float = 0.5, frames: int = 10) -> dict:
    """Per frame |thrust| against 2 Cd (opening A) dP, dP at the start of the frame: the worst
    relative error, and the least cosine between thrust and the outward outlet normal (< 0: against the jet)."""
    sim.open_outlet(opening)
    worst, along = 0.0, -1.0
    for _ in range(frames):
        p_before = sim.state().pressure
        sim.step()
        st = sim.state()
        expected = 2 * cd * (opening * area) * (p_before - P_ATM)
        worst = max(worst, abs(np.linalg.norm(st.thrust) - expected) / expected)
        along = max(along, float(np.dot(st.thrust, st.outlet_normal) / np.linalg.norm(st.thrust)))
    return {"worst": worst, "max_cos_to_normal": along}


def balloon_mass(sim, shell_mass: float = 0.003) -> float:
    """Shell + helium mass, kg."""
    from solver.config import GASES

    return shell_mass + sim.state().moles * GASES[sim.cfg.gas.species].molar_mass


def measure_buoyancy(sim) -> dict:
    """First-frame acceleration (m/s^2) against (rho_air V g - m g) / m (no added mass)."""
    st = sim.state()
    m = balloon_mass(sim)
    expected = (sim.cfg.gas.ambient_density * st.volume * G - m * G) / m
    sim.step()
    return {"a": sim.state().linear_velocity[2] / sim.time, "expected": expected}


def measure_terminal_ascent(sim, frames: int = 360, cd: float = 0.47) -> dict:
    """Rise speed after `frames` against v_t = sqrt(2 F_net / (rho Cd A)), A = pi r^2 of the
    equivalent sphere (m/s)."""
    for _ in range(frames):
        sim.step()
    st = sim.state()
    m = balloon_mass(sim)
    rho = sim.cfg.gas.ambient_density
    f_net = rho * st.volume * G - m * G
    r = (3 * st.volume / (4 * math.pi)) ** (1 / 3)
    return {"v": st.linear_velocity[2], "v_terminal": math.sqrt(2 * f_net / (rho * cd * math.pi * r * r))}


def measure_angular_acceleration(sim, area: float, cd: float = 1.0) -> dict:
    """An outlet at +x jetting along +y; first-frame d omega/dt against I^-1 (r x F), F = 2 Cd A dP."""
    x = sim.vertices()
    outlet = int(np.argmax(x[:, 0]))
    sim.set_outlet_vertex(outlet)
    sim.set_jet_direction([0.0, 1.0, 0.0])
    st0 = sim.state()
    inertia = sim.inertia_now()
    sim.open_outlet(1.0)
    sim.step()
    F = np.array([0.0, -2 * cd * area * (st0.pressure - P_ATM), 0.0])
    return {"alpha": sim.state().angular_velocity / sim.time,
            "alpha_ref": np.linalg.solve(inertia, np.cross(x[outlet] - st0.com, F))}


# ---- the bench's rows ----------------------------------------------------------------------------
def free_fall(device):
    sim = _sim(device, forces=still_air(gravity=[0.0, 0.0, -G]), solver={"dt": 1 / 60, "substeps": 4})
    m = measure_free_fall(sim)
    z, exact, discrete, h, t = m["z"], m["exact"], m["discrete"], m["h"], m["t"]
    return [{"check": "free fall z(1 s) vs -1/2 g t^2", "value": z, "reference": exact,
             "rel_error": abs(z - exact) / abs(exact),
             "note": f"first-order bias h/t = {h / t:.3g} expected; vs discrete -1/2 g t (t+h): "
                     f"{abs(z - discrete) / abs(exact):.2e}"}]


def rigid_vessel(device, dp0, area, cd, species="air", substeps=4, flow="bernoulli"):
    return _sim(device, **scenes.rigid_vessel(dp0, area, cd, species, substeps, flow))


def vessel_decay(device):
    dp0, area, cd = 3000.0, math.pi * 0.005 ** 2, 0.62
    rows = []
    for flow in ("bernoulli", "isentropic"):
        m = measure_vessel_decay(rigid_vessel(device, dp0, area, cd, flow=flow), dp0, area, cd)
        worst, tau = m["worst"], m["tau"]
        rows.append({"check": f"rigid vessel dP(t) = dP0 (1 - t/tau)^2 [{flow} outlet]", "value": worst,
                     "reference": 0.0, "rel_error": worst,
                     "note": f"worst |dP - closed form| / dP0 over 1.2 tau, tau = {tau:.4f} s (METHOD: ~0.17 s); "
                             "the closed form holds rho at ambient" + ("; isentropic is the solver default"
                                                                        if flow == "isentropic" else "")})
    return rows


def thrust_identity(device):
    dp0, area, cd = 2000.0, 3e-5, 0.7
    worst = measure_thrust_identity(rigid_vessel(device, dp0, area, cd, substeps=1), area, cd)["worst"]
    return [{"check": "thrust identity F = 2 Cd A dP [bernoulli]", "value": worst, "reference": 0.0,
             "rel_error": worst, "note": "max over 10 frames"}]


def helium_balloon(device, **forces):
    return _sim(device, **scenes.helium_balloon(**forces))


def buoyancy(device):
    m = measure_buoyancy(helium_balloon(device, drag_coefficient=0.0))
    a, expected = m["a"], m["expected"]
    return [{"check": "buoyant acceleration at rest (F_b - m g) / m", "value": a, "reference": expected,
             "rel_error": abs(a - expected) / expected, "note": "METHOD: ~17.7 m/s^2 without added mass"}]


def terminal_ascent(device):
    m = measure_terminal_ascent(helium_balloon(device))
    v, vt = m["v"], m["v_terminal"]
    return [{"check": "terminal ascent speed after 3 s vs sqrt(2 F / (rho Cd A))", "value": v, "reference": vt,
             "rel_error": abs(v - vt) / vt, "note": f"closed form {vt:.3f} m/s vs METHOD's ~2.2 m/s "
                                                    f"({abs(vt - 2.2) / 2.2:.1%} apart)"}]


def angular_acceleration(device):
    area = 2e-6
    m = measure_angular_acceleration(rigid_vessel(device, 3000.0, area, 1.0, species="air", substeps=4), area)
    alpha, alpha_ref = m["alpha"], m["alpha_ref"]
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
