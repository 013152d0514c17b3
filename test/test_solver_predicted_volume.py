"""solver.predicted_volume_max_vertices: the Jacobi pass that forms the next volume step itself.

project_springs_predicted (and its four-lanes-a-vertex form) projects the springs exactly as
project_springs_fused does, and also writes grad V at the positions it projects from, q (p_in
after the pending volume correction), and block partials of

    V(q + dp) ~ V(q) + sum_i grad_i V(q) . dp_i,   V(q) = (1/3) sum_i q_i . grad_i V(q)   (Euler)
    sum_i w_i |grad_i V(q)|^2

so no volume_partials launch follows it. Checked here against a host float64 evaluation of the
same formulas from the mesh's triangles (not the kernel's face lists), against the pass it
extends (bitwise the same springs), and in the sim against a converged reference.
"""
import functools

import numpy as np
import pytest

import warp as wp

from solver import constraints
from solver.config import PREDICTED_VOLUME_ALWAYS
from solver.reduce import TILE, n_blocks
from solver_scenes import TEST_DEVICE, inflate_then_release, make_sim, mesh_volume


def host_volume_gradient(q: np.ndarray, faces: np.ndarray):
    """V and grad V of a closed triangle mesh in float64: V = (1/6) sum_f a . (b x c)."""
    a, b, c = (q[faces[:, k]] for k in range(3))
    grad = np.zeros_like(q)
    np.add.at(grad, faces[:, 0], np.cross(b, c) / 6.0)
    np.add.at(grad, faces[:, 1], np.cross(c, a) / 6.0)
    np.add.at(grad, faces[:, 2], np.cross(a, b) / 6.0)
    return np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0, grad


LAYOUTS = ["one thread a vertex", "blocks of 256", "four lanes a vertex"]


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("pending", ["none", "condensed", "block partials"])
def test_predicted_pass_forms_the_volume_sums_of_its_output(layout, pending, monkeypatch):
    if layout != "one thread a vertex" and TEST_DEVICE == "cpu":
        monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)  # the GPU's block code path
    if layout == "one thread a vertex" and TEST_DEVICE != "cpu":
        pytest.skip("a GPU runs blocks of 256")
    sim = make_sim(mesh={"path": "icosphere:4", "size": 0.2}, solver={"method": "jacobi", "guards": False})
    inflate_then_release(sim, 0.2, 5, 3)
    dev, n = sim.device, sim.n_vertices
    rng = np.random.default_rng(5)
    p_in = wp.array(sim.x.numpy() + rng.normal(0.0, 1e-4, (n, 3)).astype(np.float32), dtype=wp.vec3, device=dev)
    lam_in = wp.array(rng.normal(0.0, 1e-6, sim.lam[0].shape[0]).astype(np.float32), device=dev)
    # a pending volume step: grad V at p_in, its sums condensed or left as block partials (which
    # every thread adds itself), the shape scaled off its target by 1%
    partials, count = sim._volume_partials(p_in, fold=pending == "block partials")
    assert count == (sim.blocks if pending == "block partials" and sim.width > 1 else 1)
    if pending != "none":
        b = sim.body.numpy()
        b["rest_volume"] *= 1.01
        sim.body.assign(b)
    else:
        count = 0
    width = 1 if layout == "one thread a vertex" else TILE
    model = [sim.params, 3600.0, sim.d_inv_mass, sim.d_spring_rows, sim.d_spring_other, sim.d_spring_index,
             sim.d_rest_length, sim.d_jacobi_scale]
    faces_csr = [sim.d_face_offsets, sim.d_face_pair]

    def launch(kernel, blocks, scalars, extra_out):
        p_out, lam_out = wp.zeros_like(p_in), wp.zeros_like(lam_in)
        res, vol_lam = wp.zeros(1, dtype=float, device=dev), wp.zeros(4, dtype=wp.float64, device=dev)
        wp.launch(kernel, (blocks, width), block_dim=width, device=dev,
                  inputs=scalars + [1, sim.body, p_in, sim.grad, partials, count, vol_lam, 0, lam_in],
                  outputs=[p_out, lam_out, res] + extra_out)
        return p_out.numpy(), lam_out.numpy(), res.numpy(), vol_lam.numpy()

    split = layout == "four lanes a vertex"
    blocks = n_blocks(n, constraints.SPLIT_VERTICES if split else width)
    grad_out = wp.zeros_like(sim.grad)
    sums = wp.zeros((2, blocks), dtype=wp.float64, device=dev)
    if split:
        got = launch(constraints.project_springs_split_predicted, blocks, model + faces_csr, [grad_out, sums])
        ref = launch(constraints.project_springs_split, blocks, model, [])
    else:
        got = launch(constraints.project_springs_predicted, blocks, model + faces_csr + [width], [grad_out, sums])
        ref = launch(constraints.project_springs_fused, blocks, model + [width], [])
    for a, b in zip(got, ref):  # the springs and the volume step taken: the pass it extends, bit for bit
        np.testing.assert_array_equal(a, b)
    p_out = got[0]

    # q: p_in after the pending correction (apply_volume's expression), in float64 on the host
    q = wp.clone(p_in)
    wp.launch(constraints.apply_volume, (n_blocks(n, width), width), block_dim=width, device=dev,
              inputs=[sim.params, 3600.0, sim.d_inv_mass, width, sim.body, sim.grad, partials, count,
                      wp.zeros(4, dtype=wp.float64, device=dev), 0, q])
    q = q.numpy().astype(np.float64)
    assert (np.abs(q - p_in.numpy()).max() > 1e-6) == (pending != "none")
    faces = sim.mesh.faces
    v_q, g_q = host_volume_gradient(q, faces)
    v_out, _ = host_volume_gradient(p_out.astype(np.float64), faces)
    g = grad_out.numpy()
    assert np.abs(g - g_q).max() < 1e-5 * np.abs(g_q).max()  # float32 cross products
    predicted, weight = sums.numpy().sum(axis=1)
    w = sim.d_inv_mass.numpy() / float(sim.body.numpy()["mass_scale"][0])
    assert weight == pytest.approx(np.einsum("i,ij,ij->", w, g_q, g_q), rel=1e-5)
    first_order = v_q + np.einsum("ij,ij->", g_q, p_out - q)
    assert predicted == pytest.approx(first_order, rel=1e-6)
    # and it predicts: the pass moved V by far more than the prediction misses (second order)
    assert abs(v_out - v_q) > 1e-5 * v_q
    assert abs(predicted - v_out) < 0.02 * abs(v_out - v_q)


def run_jacobi(predicted: bool, iterations: int, unfused: bool = False, split: bool | None = None,
               fold: bool | None = None):
    sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2},
                   solver={"method": "jacobi", "iterations": iterations, "substeps": 2, "guards": False,
                           "volume_every": 1,  # (a step every pass: what the predicted step forms)
                           "predicted_volume_max_vertices": PREDICTED_VOLUME_ALWAYS if predicted else 0})
    sim.fused = not unfused  # (the CPU's default is the block loop: here the GPU's multi-launch path)
    sim.block_loop = False
    if split is not None:
        sim.jacobi_split = split
    if fold is not None:
        sim.fold_volume_sums = fold
    inflate_then_release(sim, 0.2, 20, 20)
    return sim


@functools.lru_cache(maxsize=1)
def converged_reference():
    """The scene at 60 iterations of the exact sequence (its positions and state), once a run:
    a physical reference, so it is run in whatever blocks the device has by default."""
    ref = run_jacobi(False, 60, unfused=True)
    return ref.vertices(), ref.state()


# CPU: one-thread blocks; and the GPU's block code paths (Warp's CPU blocks of 256): the
# four-lanes pass with its block partials added by the consumers (41 of them) or condensed
# first, and the one-thread-a-vertex pass in blocks
PATHS = [("one-thread blocks", None, None), ("four lanes, folded", True, True),
         ("four lanes, condensed", True, False), ("a thread a vertex, folded", False, True)]


@pytest.mark.parametrize("path, split, fold", PATHS)
def test_predicted_volume_is_as_accurate_as_the_exact_sequence(path, split, fold, monkeypatch):
    """Inflate then release at 6 Jacobi iterations, against the same scene converged (60
    iterations of the exact springs -> volume sequence): the predicted steps' positions are as
    close as the exact sequence's (measured on the CPU: 0.9974x its error on every path; a pass
    that read the gradient it writes measured 1.009x, one that read the partials it writes 9.4x),
    and the volume after every substep's closing step stays the mesh's and the reference's."""
    if split is None and TEST_DEVICE != "cpu":
        pytest.skip("a GPU runs blocks of 256")
    x_ref, r = converged_reference()
    if split is not None and TEST_DEVICE == "cpu":
        monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    exact, predicted = run_jacobi(False, 6, split=split), run_jacobi(True, 6, split=split, fold=fold)
    assert predicted.predicted_volume and not exact.predicted_volume
    size = np.ptp(x_ref, axis=0).max()
    err = {name: np.abs(sim.vertices() - x_ref).max() / size for name, sim in (("exact", exact), ("pred", predicted))}
    assert 1e-3 < err["exact"] and err["pred"] < 1.005 * err["exact"]
    s = predicted.state()
    assert abs(s.volume - r.volume) < 1e-5 * r.volume
    assert abs(s.pressure - r.pressure) < 1e-5 * r.pressure
    assert abs(mesh_volume(predicted.vertices() - s.com, predicted.mesh.faces) - s.volume) < 1e-5 * s.volume


def test_predicted_volume_limit_picks_jacobi_meshes_by_size():
    """solver.predicted_volume_max_vertices: on for Jacobi up to that many vertices (the default,
    20k, sits between the measured win at 10k and loss at 41k), never for Gauss-Seidel or at 0;
    a bad value is a config error."""
    from solver.config import ConfigError, SimConfig

    assert SimConfig().solver.predicted_volume_max_vertices == 20_000
    small = {"path": "icosphere:2", "size": 0.2}  # 162 vertices
    every_pass = {"volume_every": 1}  # (Jacobi's default cadence, 2, switches the predicted step off)
    jacobi = {**every_pass, "method": "jacobi"}
    assert make_sim(mesh=small, solver=jacobi).predicted_volume
    assert not make_sim(mesh=small, solver={**jacobi, "predicted_volume_max_vertices": 161}).predicted_volume
    assert make_sim(mesh=small, solver={**jacobi, "predicted_volume_max_vertices": 162}).predicted_volume
    assert not make_sim(mesh=small, solver={**jacobi, "predicted_volume_max_vertices": 0}).predicted_volume
    assert not make_sim(mesh=small, solver={**every_pass, "method": "gauss_seidel"}).predicted_volume
    # its buffers exist once a frame takes the step: the fused multi-launch path (a GPU's), not
    # the CPU's block loop
    sim = make_sim(mesh=small, solver={**jacobi, "guards": False})
    sim.step()
    assert (sim.grad_next is None) == (sim.block_loop or not sim.fused)
    sim.fused, sim.block_loop = True, False
    sim.step()
    assert sim.grad_next is not None and len(sim.predicted_partials) == 4
    for bad in (-1, True, 2.5, "auto"):
        with pytest.raises(ConfigError, match="predicted_volume_max_vertices"):
            SimConfig.from_dict({"solver": {"predicted_volume_max_vertices": bad}})
