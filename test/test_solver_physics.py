"""Solver against physics (METHOD.md §8) and exact kinematics. Each test states its reference."""
import math

import numpy as np
import pytest

from solver.config import P_ATM, R_GAS

from bench import physics, scenes
from solver_scenes import make_sim, mesh_volume, momenta, still_air

G = 9.80665


def test_free_fall_follows_half_g_t_squared():
    """z(t) = -1/2 g t^2. Symplectic Euler with substep h adds exactly -1/2 g t h (first order in
    h), so the tolerance is derived from dt: the bias must equal h/t and the rest be < 1e-4."""
    sim = make_sim(forces=still_air(gravity=[0.0, 0.0, -G]), solver={"dt": 1 / 60, "substeps": 4})
    m = physics.measure_free_fall(sim)
    z, exact, discrete, h, t = m["z"], m["exact"], m["discrete"], m["h"], m["t"]
    assert abs(z - discrete) / abs(exact) < 1e-4
    assert abs(discrete - exact) / abs(exact) == pytest.approx(h / t, rel=1e-9)
    # the shell falls as one body: constraints did not move it relative to its CoM
    assert sim.state().spring_residual < 1e-4  # float32 positions about a floating origin


@pytest.mark.parametrize("stretched", [False, True])
def test_constraints_conserve_momentum_of_spinning_drifting_balloon(stretched):
    """Internal forces change neither P nor L: drift < 1e-5 relative over 1 s.
    The corrections are exactly central, so the drift left is float32 rounding of the vertex
    positions turned into velocity (~ulp(x)/h per substep): measured 2.5e-6 at h = 1/120 s and
    2.4e-5 at h = 1/240 s (no constraints at all: 4e-15). Hence two substeps here. `stretched`:
    the shell starts 4% out of round, so the whole-body shape spring works too (its goal sits on
    the CoM; the torque it leaves is stripped with the vertices' spin)."""
    sim = make_sim(forces=still_air(), solver={"substeps": 2})
    if stretched:
        x = sim.vertices()
        c = x.mean(0)
        sim.x.assign((c + (x - c) * np.array([1.04, 0.98, 0.98])).astype(np.float32))  # (origin 0 at the start)
    sim.set_motion(linear=(0.3, -0.2, 0.1), angular=(0.5, 1.0, -2.0))
    p0, L0 = momenta(sim)
    for _ in range(60):
        sim.step()
    p1, L1 = momenta(sim)
    assert np.linalg.norm(p1 - p0) / np.linalg.norm(p0) < 1e-5
    assert np.linalg.norm(L1 - L0) / np.linalg.norm(L0) < 1e-5
    if stretched:
        return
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
    m = physics.measure_vessel_decay(sim, dp0, area, cd)
    assert m["tau"] == pytest.approx(0.17, abs=0.01)  # METHOD.md's worked example
    assert m["worst"] < 0.01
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
    m = physics.measure_thrust_identity(rigid_vessel(dp0, area, cd, substeps=1), area, cd, opening=0.5)
    assert m["worst"] < 1e-6
    assert m["max_cos_to_normal"] < -0.999  # against the jet (the outward normal at the outlet)


def helium_balloon(**forces):
    """An 11-inch helium balloon, skin friction off (bench/scenes.py, the benchmark's scene too)."""
    return make_sim(**scenes.helium_balloon(**forces))


def test_buoyant_acceleration_at_rest():
    """a = (F_b - m g) / m with m = shell + gas mass, F_b = rho_air V g (no added mass)."""
    m = physics.measure_buoyancy(helium_balloon(drag_coefficient=0.0))
    assert m["expected"] == pytest.approx(17.7, abs=0.3)  # METHOD.md: ~17.7 m/s^2 without added mass
    assert m["a"] == pytest.approx(m["expected"], rel=0.01)


def test_terminal_ascent_speed():
    """v_t = sqrt(2 F_net / (rho Cd A)), A = pi r^2 of the equivalent sphere (METHOD.md: ~2.2 m/s)."""
    m = physics.measure_terminal_ascent(helium_balloon())
    assert m["v_terminal"] == pytest.approx(2.2, abs=0.15)
    assert m["v"] == pytest.approx(m["v_terminal"], rel=0.02)


def test_first_step_angular_acceleration_is_inverse_inertia_times_torque():
    """An outlet at +x jetting along +y: tau = r x F about -z; d omega/dt = I^-1 tau."""
    # a small hole in an air vessel: the pressure (so the thrust) changes < 0.1% in the frame
    area = 2e-6
    m = physics.measure_angular_acceleration(rigid_vessel(3000.0, area, 1.0, species="air", substeps=4), area)
    alpha, alpha_ref = m["alpha"], m["alpha_ref"]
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
