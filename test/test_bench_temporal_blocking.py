"""bench.temporal_blocking, the probe of k Jacobi iterations a launch on patches in shared
memory (the patch's springs there too, or read from global memory): its patch-local indices and
halos against the global mesh, its k = 1 launch against the global Jacobi pass (the same spring corrections in the same order: bit for bit), and k > 1
against the block-Jacobi iteration computed on the host in float64 (a halo vertex keeps its
value from the launch's start)."""
import numpy as np
import pytest

import warp as wp

from bench import temporal_blocking as tb
from solver_scenes import TEST_DEVICE


@pytest.fixture(scope="module")
def prob():
    return tb.Problem("icosphere:3")  # 642 vertices: 3 patches, the last one partial


def test_patch_local_indices_name_the_global_neighbours(prob):
    src = np.repeat(np.arange(prob.n), np.diff(prob.offsets))
    patch = src // tb.B
    owned = prob.local < tb.B
    np.testing.assert_array_equal(prob.local[owned] + patch[owned] * tb.B, prob.other[owned])
    h = prob.halo_offsets[patch[~owned]] + prob.local[~owned] - tb.B
    assert (h < prob.halo_offsets[patch[~owned] + 1]).all()
    np.testing.assert_array_equal(prob.halo[h], prob.other[~owned])
    assert (prob.halo // tb.B != np.repeat(np.arange(prob.n_patches), np.diff(prob.halo_offsets))).all()


def host_block_jacobi(prob, iterations: int, k: int) -> np.ndarray:
    """The tiled launches' iteration in float64: within a launch, k Jacobi steps of every owned
    vertex with the halo frozen at the launch's input."""
    src = np.repeat(np.arange(prob.n), np.diff(prob.offsets))
    count = np.diff(prob.offsets).astype(np.float64)
    p = prob.start.astype(np.float64)
    for _ in range(iterations // k):
        frozen = p.copy()
        for _ in range(k):
            same = (prob.other // tb.B) == (src // tb.B)
            pj = np.where(same[:, None], p[prob.other], frozen[prob.other])
            d = p[src] - pj
            length = np.linalg.norm(d, axis=1, keepdims=True)
            step = -0.5 * (length - prob.rest[:, None]) / length * d
            acc = np.zeros_like(p)
            np.add.at(acc, src, step)
            p = p + tb.RELAXATION / count[:, None] * acc
    return p


@pytest.fixture
def runner(prob, monkeypatch):
    if TEST_DEVICE == "cpu":  # real blocks of B fibers for the tile code
        monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    return tb.Runner(prob, TEST_DEVICE)


@pytest.mark.parametrize("csr_shared", [False, True])
def test_one_iteration_a_launch_is_the_global_pass(prob, runner, csr_shared):
    plain = runner.plain(6).numpy().copy()
    tiled = runner.tiled(6, 1, csr_shared).numpy()
    np.testing.assert_array_equal(tiled, plain)
    assert prob.strain(plain)[1] < 0.5 * prob.strain(prob.start)[1]  # (and it converges)


@pytest.mark.parametrize("k, csr_shared", [(2, False), (5, False), (5, True)])
def test_k_iterations_a_launch_are_block_jacobi(prob, runner, k, csr_shared):
    got = runner.tiled(10, k, csr_shared).numpy().copy()
    want = host_block_jacobi(prob, 10, k)
    size = np.ptp(want, axis=0).max()
    assert np.abs(got - want).max() < 1e-5 * size  # float32 against float64 over 10 iterations
    # and it is not the global pass: the frozen halo changes the result
    assert np.abs(runner.plain(10).numpy() - want).max() > 1e-4 * size


def test_a_whole_mesh_block_is_the_global_pass(monkeypatch):
    """Patch 0: the whole mesh in one block of up to 1024 threads (several vertices a thread);
    with no halo, ten iterations in one launch are the ten global passes bit for bit."""
    if TEST_DEVICE == "cpu":
        monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    whole = tb.Problem("icosphere:4", patch_size=0)  # 2562 vertices: 3 a thread, the last thread's partly
    assert (whole.n_patches, whole.threads, whole.halo_max, len(whole.halo)) == (1, 1024, 0, 0)
    run = tb.Runner(whole, TEST_DEVICE)
    plain = run.plain(10).numpy().copy()
    for k in (10, 5):
        np.testing.assert_array_equal(run.tiled(10, k).numpy(), plain)
    assert whole.strain(plain)[1] < 0.5 * whole.strain(whole.start)[1]


def test_grid_launches_are_the_global_pass(monkeypatch):
    """grid_jacobi: k global iterations a launch, a grid barrier between them (one block on the
    CPU, one a multiprocessor on a GPU): the global pass's arithmetic, so its bits for every k;
    a barrier that let a block read another's stale positions would change them."""
    if TEST_DEVICE == "cpu":
        monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    prob = tb.Problem("icosphere:4")
    run = tb.Runner(prob, TEST_DEVICE)
    plain = run.plain(10).numpy().copy()
    for k in (1, 2, 5, 10):
        np.testing.assert_array_equal(run.grid(10, k).numpy(), plain)
        assert not run.grid_aborted()
    assert run.grid_blocks() == (1 if TEST_DEVICE == "cpu" else min(wp.get_device(TEST_DEVICE).sm_count, 11))
    if TEST_DEVICE == "cpu":
        with pytest.raises(ValueError, match="one block"):
            run.grid(10, 5, blocks=2)


def test_morton_patches_keep_most_springs_inside():
    """The README's reason the solver's numbering makes poor patches: at 41k vertices (reverse
    Cuthill-McKee) most spring ends leave a 256-vertex range, in Morton order under a quarter do.
    The share is counted here independently of outside_share, spring by spring."""
    from bench.temporal_blocking import numbering_shares, sphere_mesh
    from solver.mesh import shell_springs

    r = numbering_shares("icosphere:6", 256)
    _, f = sphere_mesh("icosphere:6")
    s, _ = shell_springs(f)
    assert r["solver_numbering"] == pytest.approx(np.mean(s[:, 0] // 256 != s[:, 1] // 256))
    assert r["morton"] < 0.25 < 0.5 < r["solver_numbering"]
