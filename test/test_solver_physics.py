"""Solver against physics (METHOD.md §8) and exact kinematics. Each test states its reference."""
import math

import numpy as np
import pytest

from solver.config import GASES, P_ATM, R_GAS

from bench import scenes
from solver_scenes import make_sim, mesh_volume, momenta, still_air

G = 9.80665


def test_free_fall_follows_half_g_t_squared():
    """z(t) = -1/2 g t^2. Symplectic Euler with substep h adds exactly -1/2 g t h (first order in
    h), so the tolerance is derived from dt: the bias must equal h/t and the rest be < 1e-4."""
    sim = make_sim(forces=still_air(gravity=[0.0, 0.0, -G]), solver={"dt": 1 / 60, "substeps": 4})
    z0 = sim.state().com[2]
    h = sim.cfg.solver.dt / sim.cfg.solver.substeps
    for _ in range(60):
        sim.step()
    t = sim.time
    z = sim.state().com[2] - z0
    exact = -0.5 * G * t * t
    discrete = exact - 0.5 * G * t * h
    assert abs(z - discrete) / abs(exact) < 1e-4
    assert abs(discrete - exact) / abs(exact) == pytest.approx(h / t, rel=1e-9)
    # the shell falls as one body: constraints did not move it relative to its CoM
    assert sim.state().spring_residual < 1e-4  # float32 positions about a floating origin


def test_constraints_conserve_momentum_of_spinning_drifting_balloon():
    """Internal forces change neither P nor L: drift < 1e-5 relative over 1 s.
    The corrections are exactly central, so the drift left is float32 rounding of the vertex
    positions turned into velocity (~ulp(x)/h per substep): measured 2.5e-6 at h = 1/120 s and
    2.4e-5 at h = 1/240 s (no constraints at all: 4e-15). Hence two substeps here."""
    sim = make_sim(forces=still_air(), solver={"substeps": 2})
    sim.set_motion(linear=(0.3, -0.2, 0.1), angular=(0.5, 1.0, -2.0))
    p0, L0 = momenta(sim)
    for _ in range(60):
        sim.step()
    p1, L1 = momenta(sim)
    assert np.linalg.norm(p1 - p0) / np.linalg.norm(p0) < 1e-5
    assert np.linalg.norm(L1 - L0) / np.linalg.norm(L0) < 1e-5
    # and the orientation turned by |omega| t about omega (a sphere: I is isotropic)
    q = sim.state().orientation
    angle = 2 * math.atan2(np.linalg.norm(q[:3]), q[3])
    assert angle == pytest.approx(np.linalg.norm([0.5, 1.0, -2.0]) * sim.time % (2 * math.pi), rel=1e-3)


def test_ideal_gas_law_every_step_and_inflation_adds_rate_times_time():
    sim = make_sim(forces=still_air())
    rate = 0.05  # mol/s
    n0 = sim.state().moles
    sim.inflate(rate)
    rt = R_GAS * sim.cfg.gas.temperature
    for _ in range(60):
        sim.step()
        st = sim.state()
        v = mesh_volume(sim.vertices(), sim.mesh.faces)
        assert st.pressure * v / (st.moles * rt) == pytest.approx(1.0, abs=1e-6)
    assert sim.state().moles - n0 == pytest.approx(rate * sim.time, rel=1e-9)
    assert sim.state().volume > 1.2 * sim.rest_volume0  # the shell followed the gas


def rigid_vessel(dp0, area, cd, species="air", substeps=4):
    """10 L vessel that cannot change volume (bench/scenes.py, the benchmark's scene too)."""
    return make_sim(**scenes.rigid_vessel(dp0, area, cd, species, substeps))


def test_rigid_vessel_release_follows_closed_form():
    """METHOD.md §8: dP(t) = dP0 (1 - t/tau)^2, tau = 2 V sqrt(dP0) / (Cd A R_s T sqrt(2 rho)).
    The closed form holds rho constant (ambient); the solver uses the gas density at the current
    pressure, a 1.5% effect at 3 kPa, inside the 1% of dP0 asked for."""
    dp0, area, cd = 3000.0, math.pi * 0.005 ** 2, 0.62
    sim = rigid_vessel(dp0, area, cd)
    st = sim.state()
    V = st.volume
    M = GASES["air"].molar_mass
    rs, T = R_GAS / M, sim.cfg.gas.temperature
    rho = P_ATM * M / (R_GAS * T)
    tau = 2 * V * math.sqrt(dp0) / (cd * area * rs * T * math.sqrt(2 * rho))
    assert tau == pytest.approx(0.17, abs=0.01)  # METHOD.md's worked example
    sim.open_outlet(1.0)
    worst = 0.0
    while sim.time < 1.2 * tau:
        sim.step()
        st = sim.state()
        ref = dp0 * max(0.0, 1 - sim.time / tau) ** 2
        worst = max(worst, abs(st.excess_pressure - ref) / dp0)
    assert worst < 0.01
    # the release stopped at ambient pressure and stays there
    n_end = sim.state().moles
    for _ in range(20):
        sim.step()
    st = sim.state()
    # float32 vertices resolve the volume to ~1e-7, i.e. the pressure to ~1e-7 P_atm
    assert abs(st.excess_pressure) < 1e-6 * P_ATM
    assert st.moles == pytest.approx(n_end, rel=1e-6)  # only volume jitter (~1e-7) moves it
    assert st.mass_flow == 0.0 and np.linalg.norm(st.thrust) == 0.0


def test_thrust_identity():
    """F = 2 Cd A dP (momentum flux of the Bernoulli jet), dP taken at the start of the step."""
    dp0, area, cd = 2000.0, 3e-5, 0.7
    sim = rigid_vessel(dp0, area, cd, substeps=1)
    sim.open_outlet(0.5)
    for _ in range(10):
        p_before = sim.state().pressure
        sim.step()
        st = sim.state()
        expected = 2 * cd * (0.5 * area) * (p_before - P_ATM)
        assert np.linalg.norm(st.thrust) == pytest.approx(expected, rel=1e-6)
        # pointing against the jet (outward normal at the outlet)
        assert np.dot(st.thrust, st.outlet_normal) < 0


def helium_balloon(**forces):
    """An 11-inch helium balloon, skin friction off (bench/scenes.py, the benchmark's scene too)."""
    return make_sim(**scenes.helium_balloon(**forces))


def test_buoyant_acceleration_at_rest():
    """a = (F_b - m g) / m with m = shell + gas mass, F_b = rho_air V g (no added mass)."""
    sim = helium_balloon(drag_coefficient=0.0)
    st = sim.state()
    m = 0.003 + st.moles * GASES["helium"].molar_mass
    fb = sim.cfg.gas.ambient_density * st.volume * G
    expected = (fb - m * G) / m
    assert expected == pytest.approx(17.7, abs=0.3)  # METHOD.md: ~17.7 m/s^2 without added mass
    sim.step()
    a = sim.state().linear_velocity[2] / sim.time
    assert a == pytest.approx(expected, rel=0.01)


def test_terminal_ascent_speed():
    """v_t = sqrt(2 F_net / (rho Cd A)), A = pi r^2 of the equivalent sphere (METHOD.md: ~2.2 m/s)."""
    sim = helium_balloon()
    for _ in range(360):
        sim.step()
    st = sim.state()
    m = 0.003 + st.moles * GASES["helium"].molar_mass
    rho = sim.cfg.gas.ambient_density
    f_net = rho * st.volume * G - m * G
    r = (3 * st.volume / (4 * math.pi)) ** (1 / 3)
    vt = math.sqrt(2 * f_net / (rho * 0.47 * math.pi * r * r))
    assert vt == pytest.approx(2.2, abs=0.15)
    assert st.linear_velocity[2] == pytest.approx(vt, rel=0.02)


def test_first_step_angular_acceleration_is_inverse_inertia_times_torque():
    """An outlet at +x jetting along +y: tau = r x F about -z; d omega/dt = I^-1 tau."""
    # a small hole in an air vessel: the pressure (so the thrust) changes < 0.1% in the frame
    area = 2e-6
    sim = rigid_vessel(3000.0, area, 1.0, species="air", substeps=4)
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
    r = x[outlet] - st0.com
    alpha_ref = np.linalg.solve(inertia, np.cross(r, F))
    alpha = st.angular_velocity / sim.time
    assert np.linalg.norm(alpha - alpha_ref) / np.linalg.norm(alpha_ref) < 0.01
    axis = alpha / np.linalg.norm(alpha)
    assert axis[2] < -0.999  # spins about r x F


@pytest.mark.parametrize("substeps", [4, 16])
def test_taut_balloon_does_not_spin_without_torque(substeps):
    """No external torque, no spin: an inflating, pre-strained shell under Gauss-Seidel stays at
    rest in rotation (the ordered sweep used to leave ~0.7 rad/s after 1 s at 4 substeps)."""
    sim = make_sim(forces=still_air(), gas={"initial_excess_pressure": 3000.0}, solver={"substeps": substeps})
    sim.inflate(0.05)
    for _ in range(60):
        sim.step()
    assert np.linalg.norm(sim.state().angular_velocity) < 1e-6
