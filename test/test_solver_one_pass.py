"""The one-pass Jacobi iteration (solver.jacobi_one_pass, constraints.project_springs_one_pass).

One launch does what the two-pass iteration does in two or three: the pending volume step, the
springs on the corrected shape q, and grad V(q) with the shares of V(q + dp) to first order,
added by the last block to finish. Checked here:
- one launch against the same step composed from the separate kernels (apply_volume,
  project_springs_fused with no step pending, volume_partials) and against the host: the gradient
  of the divergence-theorem volume, and V(q) + sum grad V . dp from float64 NumPy;
- the first-order volume: |V(q + dp) - prediction| is second order in dp;
- in the sim: the same scene as the two-pass iteration within the lag's effect, and the volume
  it reports is the mesh's. (How far each is from a converged reference: the accuracy sweep.)
On the CPU the multi-block cases run in Warp's cooperative CPU blocks (the GPU's block code path;
blocks run one after another, so the ticket order is the launch order); on a GPU the blocks
finish in any order, which is what the fence and the ticket are for.
"""
import numpy as np
import pytest

import warp as wp

from solver import constraints
from solver.reduce import TILE, n_blocks
from solver_scenes import TEST_DEVICE, inflate_then_release, make_sim, mesh_volume


def use_cpu_blocks(monkeypatch):
    if TEST_DEVICE == "cpu":
        monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)


def host_gradient(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """grad V of the divergence-theorem volume, float64: each face adds (x_b x x_c) / 6 to a, etc."""
    g = np.zeros_like(x)
    a, b, c = x[faces[:, 0]], x[faces[:, 1]], x[faces[:, 2]]
    np.add.at(g, faces[:, 0], np.cross(b, c) / 6.0)
    np.add.at(g, faces[:, 1], np.cross(c, a) / 6.0)
    np.add.at(g, faces[:, 2], np.cross(a, b) / 6.0)
    return g


def prepared(mesh: str):
    sim = make_sim(mesh={"path": mesh, "size": 0.2}, solver={"method": "jacobi", "guards": False,
                                                             "jacobi_one_pass": True})
    inflate_then_release(sim, 0.2, 5, 3)
    return sim


@pytest.mark.parametrize("split", [False, True])
def test_one_launch_is_the_composed_step(split, monkeypatch):
    """From a perturbed state with a volume step pending (its gradient and totals from the
    two-pass kernels at p), one launch gives: positions = springs projected on q = p + step
    (project_springs_fused after apply_volume), grad_out = grad V(q) (volume_partials; host float64
    within float32 rounding), totals = V(q) + sum grad V(q) . dp and sum w |grad V(q)|^2 (host)."""
    if split or TEST_DEVICE == "cpu":
        use_cpu_blocks(monkeypatch)  # several blocks: the ticket and the last block's sum
    sim = prepared("icosphere:4")
    dev, n = sim.device, sim.n_vertices
    sim.jacobi_split = split
    rng = np.random.default_rng(5)
    p_in = wp.array(sim.x.numpy() + rng.normal(0.0, 2e-4, (n, 3)).astype(np.float32), dtype=wp.vec3, device=dev)
    lam_in = wp.array(rng.normal(0.0, 1e-6, sim.lam[0].shape[0]).astype(np.float32), device=dev)
    inv_h2 = 3600.0
    # the pending step: grad V and the totals at p_in (condensed: count 1)
    pending, count = sim._volume_partials(p_in)
    grad_p = wp.clone(sim.grad)
    totals_in = wp.clone(pending)
    assert count == 1
    # reference: apply the step, then a plain Jacobi pass on q, then grad V(q)
    q = wp.clone(p_in)
    vol_lam_ref = wp.zeros(4, dtype=wp.float64, device=dev)
    sim.volume_lambda, keep = vol_lam_ref, sim.volume_lambda
    sim._apply_volume(inv_h2, totals_in, 1, 0, q, grad_p)
    sim.volume_lambda = keep
    p_ref, lam_ref, res_ref = wp.zeros_like(q), wp.zeros_like(lam_in), wp.zeros(1, dtype=float, device=dev)
    w = sim.width
    model = [sim.params, inv_h2, sim.d_inv_mass, sim.d_spring_offsets, sim.d_spring_other, sim.d_spring_index,
             sim.d_rest_length, sim.d_jacobi_scale]
    wp.launch(constraints.project_springs_fused, (sim.blocks, w), block_dim=w, device=dev,
              inputs=model + [w, 1, sim.body, q, sim.grad, sim.volume_partials, 0, wp.zeros(4, dtype=wp.float64,
                                                                                               device=dev), 0, lam_in],
              outputs=[p_ref, lam_ref, res_ref])
    # one launch
    kernel = constraints.project_springs_one_pass_split if split else constraints.project_springs_one_pass
    width = TILE if split else w
    blocks = n_blocks(n, constraints.SPLIT_VERTICES if split else width)
    assert blocks > 1
    p_out, lam_out, res = wp.zeros_like(p_in), wp.zeros_like(lam_in), wp.zeros(1, dtype=float, device=dev)
    grad_out, totals_out = wp.zeros_like(sim.grad), wp.zeros((2, 1), dtype=wp.float64, device=dev)
    partials, arrived = wp.zeros((2, blocks), dtype=wp.float64, device=dev), wp.zeros(1, dtype=wp.int32, device=dev)
    vol_lam = wp.zeros(4, dtype=wp.float64, device=dev)
    wp.launch(kernel, (blocks, width), block_dim=width, device=dev,
              inputs=model + [sim.d_face_offsets, sim.d_face_pair, width, 1, sim.body, p_in, grad_p, totals_in, 1,
                              vol_lam, 0, lam_in],
              outputs=[p_out, lam_out, res, grad_out, partials, arrived, totals_out])
    assert arrived.numpy()[0] == 0  # the last block reset the ticket counter for the next launch
    np.testing.assert_array_equal(vol_lam.numpy()[:2], vol_lam_ref.numpy()[:2])  # the same step taken
    qn, po, pr = q.numpy().astype(np.float64), p_out.numpy(), p_ref.numpy()
    size = np.ptp(qn, axis=0).max()
    assert np.abs(po - qn).max() > 1e-6  # the springs moved it
    # same operands; q is formed in the launch (in registers) instead of stored: float32 rounding
    assert np.abs(po - pr).max() < 4 * np.finfo(np.float32).eps * size
    np.testing.assert_allclose(lam_out.numpy(), lam_ref.numpy(), rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(res.numpy(), res_ref.numpy(), rtol=1e-4)
    # grad V(q) and the totals against float64 on the host
    faces = sim.mesh.faces
    g_host = host_gradient(qn, faces)
    np.testing.assert_allclose(grad_out.numpy(), g_host, atol=1e-5 * np.abs(g_host).max())
    dp = po.astype(np.float64) - qn
    w_v = sim.d_inv_mass.numpy().astype(np.float64) / float(sim.body.numpy()[0]["mass_scale"])
    v_pred = mesh_volume(qn, faces) + np.einsum("ij,ij->", g_host, dp)
    t = totals_out.numpy()[:, 0]
    assert abs(t[0] - v_pred) < 1e-5 * v_pred
    np.testing.assert_allclose(t[1], (w_v * (g_host ** 2).sum(1)).sum(), rtol=1e-4)
    # first order: the true volume after the pass differs from the prediction by O(dp^2), far
    # less than the first-order change itself
    first = abs(np.einsum("ij,ij->", g_host, dp))
    assert abs(mesh_volume(po.astype(np.float64), faces) - v_pred) < 0.05 * first


def test_same_scene_as_two_pass():
    """Inflate then release with the one-pass iteration against the two-pass one (6 iterations,
    2 substeps): the same balloon within a small fraction of its size, and the volume the sim
    reports is the mesh's (host float64)."""
    runs = []
    for one in (False, True):
        sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2},
                       solver={"method": "jacobi", "iterations": 6, "substeps": 2, "guards": False,
                               "jacobi_one_pass": one})
        inflate_then_release(sim, 0.2, 20, 20)
        runs.append(sim)
    a, b = runs
    assert b.one_pass and not a.one_pass
    sa, sb = a.state(), b.state()
    xa, xb = a.vertices(), b.vertices()
    size = np.ptp(xa, axis=0).max()
    assert np.abs(xb - xa).max() < 2e-4 * size  # measured 5e-5: the step one pass behind
    assert abs(sb.volume - sa.volume) < 2e-5 * sa.volume
    assert sb.volume_residual < 1e-5
    assert abs(mesh_volume(xb - sb.com, b.mesh.faces) - sb.volume) < 1e-5 * sb.volume



def test_block_loop_runs_the_same_one_pass():
    """The one-launch substep (block_loop.py, the CPU's default) runs the one-pass iteration too:
    against the multi-launch sequence, bitwise on one CPU thread (the same additions in the same
    order: each block of the multi-launch pass is one vertex there); within float32 rounding of the
    changing shape on a GPU block."""
    sims = []
    for block in (True, False):
        sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2},
                       solver={"method": "jacobi", "iterations": 5, "substeps": 2, "guards": False,
                               "jacobi_one_pass": True, "block_loop_max_vertices": 10**6, "cpu_threads": 1})
        sim.block_loop = block
        inflate_then_release(sim, 0.2, 15, 15)
        sims.append(sim)
    a, b = sims
    if TEST_DEVICE == "cpu":
        np.testing.assert_array_equal(a.vertices(), b.vertices())
        ba, bb = a.body.numpy()[0], b.body.numpy()[0]
        for field in ba.dtype.names:  # (the multi-launch passes keep the volume multiplier in an array)
            if field not in ("volume_lambda", "volume_dlambda"):
                np.testing.assert_array_equal(ba[field], bb[field], err_msg=field)
    else:
        size = np.ptp(b.vertices(), axis=0).max()
        assert np.abs(a.vertices() - b.vertices()).max() < 1e-5 * size
        assert abs(a.state().volume - b.state().volume) < 1e-6 * b.state().volume
