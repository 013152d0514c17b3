"""The fused constraint iteration (GPU default) against the unfused reference sequence.

The fused kernels apply the volume correction on the fly inside the next spring pass and add the
volume sums inside every block (constraints.py); mathematically the sequence is the same, so the
two must agree to float32 rounding (sums in another order on the GPU). Each case runs both paths
on TEST_DEVICE from the same start: inflate (volume target rising), then release. On the CPU the
cases also run with Warp's cooperative CPU blocks of 256 threads (the GPU's block code path:
per-block tile sums, a partial last block); that checks the block logic, not GPU concurrency.
"""
import numpy as np
import pytest

import warp as wp

from solver.reduce import TILE
from solver_scenes import TEST_DEVICE, inflate_then_release, make_sim, mesh_volume


def run(fused: bool, method: str, mesh: str, fold: bool | None = None, split: bool | None = None):
    sim = make_sim(mesh={"path": mesh, "size": 0.2},
                   # the exact fused sequence (the predicted volume step, on by default for small
                   # Jacobi meshes, is a first-order one: test_solver_predicted_volume.py)
                   solver={"method": method, "iterations": 6, "substeps": 2, "guards": False,
                           "predicted_volume_max_vertices": 0})
    sim.fused = fused
    if fold is not None:  # the block partials added by the volume step's consumers, or condensed first
        from solver.sim import FOLD_MAX_BLOCKS

        assert sim.fold_volume_sums == (sim.blocks <= FOLD_MAX_BLOCKS)  # on by default for small meshes
        sim.fold_volume_sums = fold
    if split is not None:  # Jacobi: the pass with four threads a vertex (small meshes), or one
        assert sim.jacobi_split == (sim.width == TILE)  # on by default for small meshes in blocks of TILE
        sim.jacobi_split = split
    sim.block_loop = False  # the multi-launch paths (a small mesh takes the one-launch loop by default)
    inflate_then_release(sim, 0.2, 20, 20)
    return sim


def use_cpu_blocks(monkeypatch):
    """On the CPU, Warp's cooperative CPU blocks run the GPU's block code path (tile sums over
    256 threads); on a GPU the blocks are 256 wide already."""
    if TEST_DEVICE == "cpu":
        monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)


CASES = [(method, mesh, False, None) for method in ("jacobi", "gauss_seidel") for mesh in ("icosphere:3", "icosphere:4")]
# icosphere:4: 11 blocks of 256, the last one partial (CPU fibers are slow: this mesh only), its
# volume sums folded into the consumers (the default up to 32 blocks) and condensed first
CASES += [(method, "icosphere:4", True, fold) for method in ("jacobi", "gauss_seidel") for fold in (True, False)]
CASES = [case + (None,) for case in CASES]
# Jacobi in blocks of 256 with one thread a vertex (what meshes above JACOBI_SPLIT_MAX_VERTICES run)
CASES += [("jacobi", "icosphere:4", True, True, False)]


@pytest.mark.parametrize("method, mesh, blocks_of_256, fold, split", CASES)
def test_fused_matches_unfused(method, mesh, blocks_of_256, fold, split, monkeypatch):
    if blocks_of_256:
        use_cpu_blocks(monkeypatch)
    ref, fused = run(False, method, mesh), run(True, method, mesh, fold, split)
    a, b = ref.state(), fused.state()
    x_ref, x = ref.vertices(), fused.vertices()
    size = np.ptp(x_ref, axis=0).max()
    # float32 positions: agreement to ~1e-5 of the size after 80 substeps of a changing shape
    assert np.abs(x - x_ref).max() < 1e-5 * size
    assert abs(b.volume - a.volume) < 1e-5 * a.volume
    assert abs(b.pressure - a.pressure) < 1e-6 * a.pressure
    np.testing.assert_allclose(b.com, a.com, atol=1e-5 * size)
    # and the fused path's volume is the mesh's (host float64 divergence theorem)
    assert abs(mesh_volume(x - b.com, fused.mesh.faces) - b.volume) < 1e-4 * b.volume


def test_colour_launches_sweep_what_the_serial_sweep_does():
    """The GPU's one-launch-per-colour Gauss-Seidel sweep (project_springs_colour: a colour is a
    structural run plus a bending run) against the CPU's serial sweep, both run here on the same
    state: springs within a colour share no vertex, so the two must agree bitwise."""
    from solver import constraints

    sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2}, solver={"guards": False})
    inflate_then_release(sim, 0.2, 5, 3)
    dev, co = sim.device, sim.colour_offsets
    outs = []
    for serial in (True, False):
        p, lam = wp.clone(sim.x), wp.zeros_like(sim.lam[0])
        res = wp.zeros(1, dtype=float, device=dev)
        common = [sim.params, 3600.0, sim.d_inv_mass, sim.d_springs, sim.d_rest_length]
        if serial:
            wp.launch(constraints.project_springs_serial, 1, device=dev,
                      inputs=common + [sim.d_colour_offsets, 1, sim.body, p, lam, res])
        else:
            for c in range(len(co) - 1):
                n_s, n_b = co[c + 1][0] - co[c][0], co[c + 1][1] - co[c][1]
                wp.launch(constraints.project_springs_colour, n_s + n_b, device=dev,
                          inputs=common + [co[c][0], n_s, co[c][1], 1, sim.body, p, lam, res])
        outs.append((p.numpy(), lam.numpy(), res.numpy()))
    (p0, l0, r0), (p1, l1, r1) = outs
    assert np.count_nonzero(l0) > 0.9 * len(l0) and r0[0] > 0
    np.testing.assert_array_equal(p0, p1)
    np.testing.assert_array_equal(l0, l1)
    np.testing.assert_array_equal(r0, r1)


@pytest.mark.parametrize("pending", ["none", "condensed", "block partials"])
def test_split_pass_matches_fused(pending, monkeypatch):
    """The small-mesh Jacobi pass with constraints.SPLIT_LANES threads a vertex
    (project_springs_split) against the one-thread-a-vertex pass on the same state, with and
    without a pending volume step (its sums condensed, or the block partials that every thread
    adds itself): each spring's multiplier step has the same operands in the
    same order, so the multipliers and the residual agree bitwise; only the order in which a
    vertex's corrections are added differs, which moves a position by the rounding of p + dp:
    within 2 ulp of the largest coordinate (measured: 1). On the CPU: Warp's fibers (the tile sums need real blocks)."""
    from solver import constraints
    from solver.reduce import n_blocks

    use_cpu_blocks(monkeypatch)
    sim = make_sim(mesh={"path": "icosphere:4", "size": 0.2}, solver={"method": "jacobi", "guards": False})
    inflate_then_release(sim, 0.2, 5, 3)
    assert sim.jacobi_split  # small mesh, blocks of TILE: the sim's default pass
    dev, n = sim.device, sim.n_vertices
    rng = np.random.default_rng(3)
    p_in = wp.array(sim.x.numpy() + rng.normal(0.0, 1e-4, (n, 3)).astype(np.float32), dtype=wp.vec3, device=dev)
    lam_in = wp.array(rng.normal(0.0, 1e-6, sim.lam[0].shape[0]).astype(np.float32), device=dev)
    # grad V at p_in and its sums: a volume step to take
    partials, count = sim._volume_partials(p_in, fold=pending == "block partials")
    assert count == (sim.blocks if pending == "block partials" else 1)
    if pending == "none":
        count = 0
    model = [sim.params, 3600.0, sim.d_inv_mass, sim.d_spring_rows, sim.d_spring_other, sim.d_spring_index,
             sim.d_rest_length, sim.d_jacobi_scale]
    outs = []
    for split in (False, True):
        p_out, lam_out = wp.zeros_like(p_in), wp.zeros_like(lam_in)
        res, vol_lam = wp.zeros(1, dtype=float, device=dev), wp.zeros(4, dtype=wp.float64, device=dev)
        state = [sim.body, p_in, sim.grad, partials, count, vol_lam, 0, lam_in]
        if split:
            wp.launch(constraints.project_springs_split, (n_blocks(n, constraints.SPLIT_VERTICES), TILE),
                      block_dim=TILE, device=dev, inputs=model + [1] + state, outputs=[p_out, lam_out, res])
        else:
            wp.launch(constraints.project_springs_fused, (n_blocks(n, TILE), TILE), block_dim=TILE, device=dev,
                      inputs=model + [TILE, 1] + state, outputs=[p_out, lam_out, res])
        outs.append((p_out.numpy(), lam_out.numpy(), res.numpy(), vol_lam.numpy()))
    (p0, l0, r0, v0), (p1, l1, r1, v1) = outs
    moved = np.abs(p0 - p_in.numpy()).max()
    assert np.count_nonzero(l0) > 0.9 * len(l0) and r0[0] > 0 and moved > 1e-6
    assert (v0[1] != 0) == (count > 0)  # the volume step was taken (and recorded) only when pending
    np.testing.assert_array_equal(l1, l0)
    np.testing.assert_array_equal(r1, r0)
    np.testing.assert_array_equal(v1, v0)
    assert np.abs(p1 - p0).max() <= 2 * np.finfo(np.float32).eps * np.abs(p0).max()  # (measured: 1 ulp)


@pytest.mark.parametrize("method", ["jacobi", "gauss_seidel"])
def test_moment_partials_match_the_moment_table(method, monkeypatch):
    """apply_forces_partials and surface_pass_partials (blocks wider than a thread: the GPU's
    path) sum each block's rows of the moment table and its reaction weights as they form them,
    with the tile sums reduce.block_sums takes of the written columns: the rigid body, the gas and
    the shell must come out bit for bit the same. A spinning,
    drifting, inflating then venting balloon, so every column (mass, first and second moments,
    momentum, angular momentum, torque, force) is non-zero."""
    use_cpu_blocks(monkeypatch)
    runs = []
    for partials in (False, True):
        sim = make_sim(mesh={"path": "icosphere:4", "size": 0.2},
                       solver={"method": method, "iterations": 3, "substeps": 1, "guards": False})
        assert not sim.moment_partials  # (a small mesh keeps the table: solver.sim.MOMENT_PARTIALS_FROM)
        sim.moment_partials = partials
        sim.block_loop = False
        sim.set_motion(linear=(0.3, 0.0, 0.1), angular=(0.0, 2.0, 1.0))
        inflate_then_release(sim, 0.2, 6, 6)
        runs.append((sim.vertices(), sim.velocities(), sim.body.numpy(), np.r_[sim.moment_sums.numpy(), sim.weight_sum.numpy()]))
    (x0, v0, b0, m0), (x1, v1, b1, m1) = runs
    assert np.count_nonzero(m0) == len(m0)
    np.testing.assert_array_equal(m1, m0)
    np.testing.assert_array_equal(x1, x0)
    np.testing.assert_array_equal(v1, v0)
    assert b1.tobytes() == b0.tobytes()


def test_a_sim_that_sums_moments_over_blocks_gets_the_table_when_a_path_needs_it(monkeypatch):
    """From solver.sim.MOMENT_PARTIALS_FROM vertices (here: patched to every size) a sim in blocks
    keeps only a one-column stand-in for the moment table; switching it to a path that writes the
    table (the per-vertex apply_forces, the block loop) afterwards must give it the whole table,
    not writes past the stand-in, and the same bits as a sim that had the table from the start."""
    import solver.sim as sim_module

    use_cpu_blocks(monkeypatch)
    monkeypatch.setattr(sim_module, "MOMENT_PARTIALS_FROM", 0)
    runs = []
    for switch in ("none", "table", "block loop"):
        sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2},  # (the exact volume sequence, as the block loop)
                       solver={"method": "jacobi", "iterations": 3, "substeps": 1, "guards": False,
                               "predicted_volume_max_vertices": 0})
        sim.block_loop = False
        assert sim.moment_partials
        # what a GPU sim of this size is built with (the CPU's is built for its block loop)
        sim.moment_cols = wp.zeros((22, 1), dtype=wp.float64, device=sim.device)
        if switch == "none":  # the reference: the table path from the first step
            sim.moment_partials = False
        inflate_then_release(sim, 0.2, 3, 0)  # (a few frames on the construction-time path)
        if switch == "table":
            sim.moment_partials = False
        elif switch == "block loop":
            sim.block_loop = True
        inflate_then_release(sim, 0.0, 0, 4)
        assert sim.moment_cols.shape == (22, sim.n_vertices)  # (each started with the stand-in)
        runs.append((sim.vertices(), sim.body.numpy()))
    (x0, b0), (x1, b1), (x2, b2) = runs
    assert np.isfinite(x1).all() and np.isfinite(x2).all()
    np.testing.assert_array_equal(x1, x0)  # partials then table: the same bits as the table throughout
    assert b1.tobytes() == b0.tobytes()
    size = np.ptp(x0, axis=0).max()
    assert np.abs(x2 - x0).max() < 1e-5 * size  # the block loop: the same sequence, sums in its own order
