"""The force pass's drag (solver/forces.py) against a float64 NumPy face sum written the plain way
(speed, projected area = a . vf / |vf|, unit normal), and against the drag of a sphere.

The kernel's form avoids |vf| and the unit normal (a . vf is projected area x speed; area x |vt| is
one square root), so this checks the rewrite term by term, per vertex, on a jittered shell in a
side wind with spin, where every face has a tangential flow of its own.
"""
import numpy as np
import pytest
import warp as wp

from solver import forces
from solver.sim import MOMENT_COLUMNS
from solver_scenes import make_sim, still_air

RHO_CD, RHO_CF = 0.47, 0.02  # the drag and skin-friction coefficients of these tests


def kernel_drag(sim) -> np.ndarray:
    """(N, 3) per-vertex force of the force pass, N: with gravity and buoyancy off, a closed
    outlet (no thrust) and a spring shell (no pressure force), the moment table's last three
    columns (every force but the reaction) hold the drag alone."""
    n, dev = sim.n_vertices, sim.device
    v_out = wp.zeros_like(sim.v)
    moments = wp.zeros((MOMENT_COLUMNS, n), dtype=wp.float64, device=dev)
    model, state = sim.force_pass_inputs(1.0 / 60.0)
    wp.launch(forces.apply_forces, n, device=dev, inputs=model + state, outputs=[v_out, moments])
    return moments.numpy()[19:22].T


def face_sum_drag(x, v, faces, com, omega, wind, rho, cd, cf) -> np.ndarray:
    """(N, 3): each face's pressure drag 1/2 rho Cd A_proj |vf| vf (A_proj = max(0, n . vf) area / |vf|)
    and skin friction 1/2 rho Cf area |vt| vt, a third on each corner; float64."""
    tri = x[faces]
    centre = tri.mean(axis=1)
    vf = v[faces].mean(axis=1) + np.cross(omega, centre - com) - wind
    speed = np.linalg.norm(vf, axis=1)
    area_normal = 0.5 * np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(area_normal, axis=1)
    n = area_normal / area[:, None]
    projected = np.maximum(0.0, np.einsum("ij,ij->i", n, vf) / speed) * area
    f = -(0.5 * rho * cd * projected * speed)[:, None] * vf
    vt = vf - np.einsum("ij,ij->i", vf, n)[:, None] * n
    f -= (0.5 * rho * cf * area * np.linalg.norm(vt, axis=1))[:, None] * vt
    out = np.zeros_like(x)
    for corner in range(3):
        np.add.at(out, faces[:, corner], f / 3.0)
    return out


def drag_scene(cd: float, cf: float, jitter: float, linear, angular, wind, seed: int = 0):
    sim = make_sim(forces=still_air(drag_coefficient=cd, skin_friction=cf))
    rng = np.random.default_rng(seed)
    if jitter:
        x = sim.x.numpy().astype(np.float64)
        sim.x.assign((x * (1.0 + jitter * rng.uniform(-1.0, 1.0, size=(len(x), 1)))).astype(np.float32))
    sim.set_motion(linear=linear, angular=angular)
    if jitter:  # each vertex its own velocity: the face mean matters
        v = sim.v.numpy() + rng.normal(scale=0.2, size=(sim.n_vertices, 3)).astype(np.float32)
        sim.v.assign(v)
    sim.set_wind(wind)
    sim._upload_control()
    return sim


def test_drag_per_vertex_matches_the_plain_face_sum():
    """Per vertex within 1e-5 of the largest vertex force (float32 kernel against float64), and the
    total within 1e-5 of its size."""
    sim = drag_scene(RHO_CD, RHO_CF, 0.03, (0.8, -0.3, 0.5), (0.0, 4.0, 9.0), (2.0, -1.0, 0.0))
    b = sim.body.numpy()[0]
    ref = face_sum_drag(sim.x.numpy().astype(np.float64), sim.v.numpy().astype(np.float64), sim.mesh.faces,
                        np.array(b["com"]), np.array(b["omega"]), np.array([2.0, -1.0, 0.0]),
                        sim.cfg.gas.ambient_density, RHO_CD, RHO_CF)
    got = kernel_drag(sim)
    scale = np.abs(ref).max()
    assert scale > 0
    assert np.abs(got - ref).max() < 1e-5 * scale
    assert np.linalg.norm(got.sum(0) - ref.sum(0)) < 1e-5 * np.linalg.norm(ref.sum(0))


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (0.3, -0.5, 0.8)])
def test_pressure_drag_of_a_sphere_is_half_rho_cd_pi_r2_v2(direction):
    """A round shell moving through still air, no friction: |F| = 1/2 rho Cd A |v|^2, A the frontal
    area = pi r^2 of the mesh's mean vertex radius, within 1.5% (icosphere:3's faces lie inside
    its sphere: measured 0.5% smaller in four directions)."""
    d = np.asarray(direction) / np.linalg.norm(direction)
    vel = 2.5 * d
    sim = drag_scene(RHO_CD, 0.0, 0.0, tuple(vel), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    x = sim.x.numpy().astype(np.float64)
    r = np.linalg.norm(x - x.mean(0), axis=1).mean()
    total = kernel_drag(sim).sum(0)
    exact = -0.5 * sim.cfg.gas.ambient_density * RHO_CD * np.pi * r * r * np.linalg.norm(vel) * vel
    assert np.linalg.norm(total) == pytest.approx(np.linalg.norm(exact), rel=0.015)
