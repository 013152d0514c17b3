"""The `rigid` fidelity against the full shell: same gas, forces and commands, no membrane."""
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from solver import RigidBalloon, SimConfig, make_simulator
from solver.rigid import DRAG_PATCHES

from solver_scenes import TEST_DEVICE


def run(fidelity, frames=240, release_at=None):
    cfg = SimConfig.from_dict({"mesh": {"path": "icosphere:4", "size": 0.12},
                               "solver": {"device": TEST_DEVICE, "fidelity": fidelity}})
    sim = make_simulator(cfg)
    sim.inflate(0.15)
    traj = []
    t0 = time.perf_counter()
    for k in range(frames):
        if k == 180:
            sim.inflate(0.0)
        if release_at is not None and k == release_at:
            sim.open_outlet(1.0)
        sim.step()
        traj.append(sim.state())
    return sim, traj, time.perf_counter() - t0


def test_rigid_and_shell_agree_through_inflate_and_hold(capsys):
    """A round balloon inflated for 3 s and held for 1 s rises ~5 m: both levels agree on the
    CoM within 10 cm (2% of the rise; measured 7 cm in session 5, 4.0 cm in session 9: the shell
    flattens a little in the drag and rises slightly slower) and on the volume within 1%. (On release they part: the shell's jet tilts
    off the CoM as it deforms and the balloon tumbles, which a rigid body cannot do; bench
    charts that.)"""
    shell, a, ta = run("shell")
    rigid, b, tb = run("rigid")
    assert isinstance(rigid, RigidBalloon)
    com_a = np.array([s.com for s in a])
    com_b = np.array([s.com for s in b])
    assert com_a[-1, 2] > 4.0
    assert np.abs(com_a - com_b).max() < 0.10
    vol_a = np.array([s.volume for s in a])
    vol_b = np.array([s.volume for s in b])
    assert np.abs(vol_a / vol_b - 1).max() < 0.01
    with capsys.disabled():
        print(f"\n  rigid vs shell over 4 s: max CoM gap {np.abs(com_a - com_b).max() * 100:.2f} cm, "
              f"cost {ta:.2f} s vs {tb:.2f} s ({ta / tb:.0f}x)")


def test_rigid_vertices_are_the_rest_shape_scaled_and_moved():
    rigid, traj, _ = run("rigid", frames=60)
    x = rigid.vertices()
    st = traj[-1]
    r = np.linalg.norm(x - st.com, axis=1)
    radius = (3 * st.volume / (4 * np.pi)) ** (1 / 3)
    assert r.mean() == pytest.approx(radius, rel=0.02)  # the icosphere's volume is a bit less than the sphere's
    assert rigid.state().spring_residual == 0.0


# ---- the drag proxy: patches of faces on a fine mesh (rigid.drag_patches) ---------------------
MESHES = Path(__file__).resolve().parents[1] / "meshes"
FINE = ["icosphere:5", str(MESHES / "sausage_8k3.obj"), str(MESHES / "dog_8k4.obj")]
SIZE = 0.28


def rigid_sim(path, **forces):
    return RigidBalloon(SimConfig.from_dict({"mesh": {"path": path, "size": SIZE}, "forces": forces,
                                             "solver": {"fidelity": "rigid"}}))


def face_sum_drag(sim, R, s, vel, wind, omega):
    """Drag and its torque about the CoM summed over every face of the rest mesh scaled by s and
    rotated by R, in the world frame, as the shell's kernel writes it (forces.py): plain NumPy,
    nothing of rigid.py's but the CoM it turns about. Also the scaled surface area."""
    rho, cd, cf = sim.cfg.gas.ambient_density, sim.cfg.forces.drag_coefficient, sim.cfg.forces.skin_friction
    x = (sim.mesh.vertices - sim.com_rest) @ (s * R).T
    tri = x[sim.mesh.faces]
    centre = tri.mean(axis=1)
    area_normal = 0.5 * np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vf = vel - wind + np.cross(omega, centre)
    speed = np.linalg.norm(vf, axis=1)
    facing = np.einsum("ij,ij->i", area_normal, vf) / speed
    f = -(0.5 * rho * cd * np.maximum(facing, 0.0) * speed)[:, None] * vf
    area = np.linalg.norm(area_normal, axis=1)
    n = area_normal / area[:, None]
    vt = vf - np.einsum("ij,ij->i", vf, n)[:, None] * n
    f -= (0.5 * rho * cf * area * np.linalg.norm(vt, axis=1))[:, None] * vt
    return f.sum(0), np.cross(centre, f).sum(0), area.sum()


def random_flows(rng, count, spins):
    """(R, s, vel, wind, omega, spin): random attitude, size, flow and spin with omega L = spin |v|."""
    for k in range(count):
        q = rng.normal(size=4)
        R = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
        s = rng.uniform(0.8, 1.3)
        wind = rng.normal(size=3) * 0.5
        d = rng.normal(size=3)
        speed = rng.uniform(0.2, 4.0)
        w = rng.normal(size=3)
        spin = spins[k % len(spins)]
        yield R, s, wind + speed * d / np.linalg.norm(d), wind, w / np.linalg.norm(w) * spin * speed / (s * SIZE / 2), spin


def test_drag_of_a_coarse_mesh_is_the_face_sum():
    """At most DRAG_PATCHES faces: _drag sums the faces themselves (to rounding)."""
    sim = rigid_sim("icosphere:3")
    assert sim.n_faces <= DRAG_PATCHES and sim.n_drag_terms == sim.n_faces
    for R, s, vel, wind, omega, _ in random_flows(np.random.default_rng(1), 8, (0.0, 1.0, 3.0)):
        sim.vel = vel
        sim.set_wind(wind)
        force, torque = sim._drag(R, s, omega)
        f_ref, t_ref, _ = face_sum_drag(sim, R, s, vel, wind, omega)
        assert np.linalg.norm(force - f_ref) < 1e-12 * np.linalg.norm(f_ref)
        # (a sphere's torque without spin is zero: rounding, so on the scale of force x arm)
        assert np.linalg.norm(torque - t_ref) < 1e-12 * (np.linalg.norm(t_ref) + np.linalg.norm(f_ref) * s * SIZE / 2)


@pytest.mark.parametrize("path", FINE)
def test_drag_proxy_matches_the_face_sum(path, capsys):
    """A fine mesh's patches give its faces' drag and torque within (pi/K)(1 + spin) of the drag
    scale F0 = 0.5 rho Cd |v|^2 area/4 (a convex body's drag averaged over directions; torques
    over F0 L, L half the size), K = DRAG_PATCHES, spin = omega L / |v| <= 0.5. Why: a patch
    wholly facing the flow or away is exact (a.v is linear in the face). Across the silhouette
    both the face sum and the model's E max(X, 0) lie between max(mu, 0) and (mu + sqrt(mu^2 +
    sd^2))/2 for X of mean mu and scatter sd, so they differ by at most sd/2 of the patch's area,
    sd ~ l/(sqrt(12) R) for a patch of side l: over the ~2 pi R/l patches along a sphere's
    silhouette, ~0.3 (l/R)^2 ~ pi/K of its drag (l^2 = 4 pi R^2/K). Spin adds what one centre
    per patch misses of the correlation of a.v and place over it, ~(l/R)^2/4 ~ pi/K of the
    spin's share. Measured: up to 3e-4 F0 without spin, 9e-4 with."""
    sim = rigid_sim(path)
    assert sim.n_faces > 4 * DRAG_PATCHES and sim.n_drag_terms <= DRAG_PATCHES
    rho, cd = sim.cfg.gas.ambient_density, sim.cfg.forces.drag_coefficient
    worst = {0.0: [0.0, 0.0], 0.5: [0.0, 0.0]}
    for R, s, vel, wind, omega, spin in random_flows(np.random.default_rng(2), 24, (0.0, 0.25, 0.5)):
        sim.vel = vel
        sim.set_wind(wind)
        force, torque = sim._drag(R, s, omega)
        f_ref, t_ref, area = face_sum_drag(sim, R, s, vel, wind, omega)
        f0 = 0.5 * rho * cd * np.sum((vel - wind) ** 2) * area / 4
        tol = np.pi / DRAG_PATCHES * (1 + spin)
        err_f = np.linalg.norm(force - f_ref) / f0
        err_t = np.linalg.norm(torque - t_ref) / (f0 * s * SIZE / 2)
        assert err_f < tol and err_t < tol, (spin, err_f, err_t, tol)
        w = worst[0.0 if spin == 0 else 0.5]
        w[:] = max(w[0], err_f), max(w[1], err_t)
    with capsys.disabled():
        print(f"\n  {Path(path).name}: proxy vs face sum, force / torque error over F0 (F0 L): "
              f"{worst[0.0][0]:.1e} / {worst[0.0][1]:.1e} without spin, "
              f"{worst[0.5][0]:.1e} / {worst[0.5][1]:.1e} with (tolerance {np.pi / DRAG_PATCHES:.1e} x (1 + spin))")


@pytest.mark.parametrize("mesh, bound", [("sausage_8k3.obj", 0.06), ("sausage_2k5.obj", 0.08)])
def test_drag_proxy_on_the_end_on_sausage(mesh, bound):
    """The proxy's worst case: a sausage flying end-on. Its cylinder's faces zig-zag about the
    grazing flow and the face sum counts the forward-tilted ones: 45% more drag than the end cap's
    pi r^2 alone. A patch's a.v scatter is modelled as normal, a zig-zag's is two-valued: 4.4%
    (8.3k faces) and 7.1% (2.5k) less drag than the face sum (measured; a patch's plain
    max(sum a.v, 0) would be 29% less). A few degrees off the axis it is below 1%."""
    sim = rigid_sim(str(MESHES / mesh))
    for d in ([0, 0, 1], [0, 0, -1], [0, 0.03, 1]):
        vel = np.array(d, float) / np.linalg.norm(d)
        sim.vel = vel
        sim.set_wind((0.0, 0.0, 0.0))
        force, _ = sim._drag(np.eye(3), 1.0, np.zeros(3))
        f_ref, _, _ = face_sum_drag(sim, np.eye(3), 1.0, vel, np.zeros(3), np.zeros(3))
        assert np.linalg.norm(force - f_ref) < bound * np.linalg.norm(f_ref)


@pytest.mark.parametrize("path", FINE)
def test_drag_proxy_damps_a_pure_spin_like_the_face_sum(path):
    """A balloon spinning in still air (no pressure drag: cd 0): skin friction's torque against the
    spin. |v_t| v_t is quadratic across a patch, whose centre sits inside the surface, so the
    patches' damping comes out low by ~(patch size / radius)^2 ~ 4 pi / K (~1%: measured 0.1-1.3%
    on these meshes and a star); within 1.5%."""
    sim = rigid_sim(path, drag_coefficient=0.0)
    rng = np.random.default_rng(3)
    for _ in range(4):
        omega = rng.normal(size=3)
        omega *= 3.0 / np.linalg.norm(omega)
        sim.vel = np.zeros(3)
        sim.set_wind((0.0, 0.0, 0.0))
        _, torque = sim._drag(np.eye(3), 1.0, omega)
        _, t_ref, _ = face_sum_drag(sim, np.eye(3), 1.0, np.zeros(3), np.zeros(3), omega)
        along, along_ref = torque @ omega, t_ref @ omega
        assert along_ref < 0 and abs(along - along_ref) < 0.015 * abs(along_ref)
        assert np.linalg.norm(torque - t_ref) < 0.02 * np.linalg.norm(t_ref)


def test_reset_clears_the_motion_state():
    """After a spinning, drifting run, reset() gives back the state of a new balloon: no spin, the
    rest inertia, the outlet where the rest shape has it (not where the last step left it)."""
    sim = rigid_sim("icosphere:3")
    fresh = sim.state()
    sim.vel, sim.L = np.array([0.5, 0.0, 1.0]), sim.inertia_rest @ np.array([0.0, 1.0, 4.0])
    sim.inflate(0.3)
    for _ in range(30):
        sim.step()
    assert np.linalg.norm(sim.state().angular_velocity) > 0.01  # (slowed by the gas taken in)
    sim.reset()
    st = sim.state()
    assert np.array_equal(st.angular_velocity, np.zeros(3)) and np.array_equal(st.angular_momentum, np.zeros(3))
    np.testing.assert_allclose(st.inertia, fresh.inertia, rtol=1e-12)
    np.testing.assert_allclose(st.outlet_position, fresh.outlet_position, atol=1e-12)
    np.testing.assert_allclose(sim.velocities(), 0.0, atol=1e-15)


def rise(path, frames=240):
    """Inflate for 0.5 s, then rise to terminal speed in a 1 m/s side wind: drag-dominated."""
    sim = rigid_sim(path, wind=[1.0, 0.0, 0.0])
    sim.inflate(0.4)
    com = []
    for k in range(frames):
        if k == 30:
            sim.inflate(0.0)
        sim.step()
        com.append(sim.state().com)
    return sim, np.array(com)


@pytest.mark.parametrize("path", [FINE[0], FINE[2]])
def test_drag_proxy_keeps_the_trajectory(path, monkeypatch):
    """Proxy against every face (DRAG_PATCHES above the face count) on a terminal ascent in a side
    wind: drag-limited, the speed errs by half the drag's error, so the CoM gap stays under
    (pi/K)/2 of the distance travelled (the translation tolerance above; measured 3e-5 and 6e-5)."""
    proxy, a = rise(path)
    monkeypatch.setattr("solver.rigid.DRAG_PATCHES", 10 ** 9)
    exact, b = rise(path)
    assert proxy.n_drag_terms <= DRAG_PATCHES and exact.n_drag_terms == exact.n_faces
    travel = np.linalg.norm(np.diff(b, axis=0), axis=1).sum()
    assert travel > 4.0 and b[-1, 2] - b[0, 2] > 3.0
    assert np.linalg.norm(a - b, axis=1).max() < 0.5 * np.pi / DRAG_PATCHES * travel


def test_fine_mesh_drag_has_at_most_DRAG_PATCHES_terms():
    """The drag runs over at most DRAG_PATCHES terms (so a step's cost does not grow with the
    mesh: timed in the accuracy benchmark's rigid rows, not here); a coarse mesh keeps its faces."""
    fine, coarse = rigid_sim("icosphere:5"), rigid_sim("icosphere:3")
    assert fine.n_faces > 10 * DRAG_PATCHES and 0.9 * DRAG_PATCHES <= fine.n_drag_terms <= DRAG_PATCHES
    assert coarse.n_drag_terms == coarse.n_faces <= DRAG_PATCHES
