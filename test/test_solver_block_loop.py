"""The one-launch constraint loop (solver/block_loop.py) against the multi-launch sequence.

Reference: the multi-launch sequence (one kernel per Jacobi pass or spring colour, then the
volume gradient, its column sum, the multiplier and the projection), which the GPU runs above
solver.block_loop_max_vertices. The block loop runs the same wp.funcs per element in the same
order, so on the CPU (one thread) the two are bitwise equal; with 256 threads a block (the
GPU's code path: strided loops, block barriers, tile sums; on the CPU as Warp's cooperative
fibers) and on a GPU only the order of the volume sums differs, so positions agree to float32
rounding accumulated over the run. Scene: inflate (the volume target rising) then release.
"""
import numpy as np
import pytest

import warp as wp

from solver import ConfigError, SimConfig
from solver_scenes import TEST_DEVICE, inflate_then_release, make_sim, mesh_volume


def run(block_loop: bool, method: str, iterations: int, mesh: str = "icosphere:3", spin: bool = False):
    forces = {"reaction_distribution": "uniform"} if spin else {}
    sim = make_sim(mesh={"path": mesh, "size": 0.2}, forces=forces,
                   solver={"method": method, "iterations": iterations, "substeps": 2, "guards": False,
                           "block_loop_max_vertices": 100_000})
    assert sim.block_loop  # small mesh under the limit: the block loop on every device
    sim.block_loop = block_loop
    if spin:  # the rigid step's spin, drag and friction in a side wind, the uniform reaction
        sim.set_motion(linear=(0.3, 0.0, 0.0), angular=(0.0, 2.0, 5.0))
        sim.set_wind((2.0, -1.0, 0.0))
    inflate_then_release(sim, 0.2, 20, 20)
    return sim


# odd and even iteration counts: Jacobi ends in the other buffer after an odd count; with and
# without spin, wind and the uniform reaction
CASES = [(m, it, False) for m in ("jacobi", "gauss_seidel") for it in (5, 6)]
CASES += [("gauss_seidel", 5, True), ("jacobi", 6, True)]


@pytest.mark.parametrize("method, iterations, spin", CASES)
def test_block_loop_matches_the_multi_launch_sequence(method, iterations, spin):
    ref, blk = run(False, method, iterations, spin=spin), run(True, method, iterations, spin=spin)
    a, b = ref.state(), blk.state()
    x_ref, x = ref.vertices(), blk.vertices()
    if TEST_DEVICE == "cpu":  # one thread, the same operations in the same order
        assert np.array_equal(x, x_ref)
        assert (b.volume, b.pressure, b.spring_residual) == (a.volume, a.pressure, a.spring_residual)
        assert np.array_equal(b.angular_momentum, a.angular_momentum) and np.array_equal(b.thrust, a.thrust)
        return
    size = np.ptp(x_ref, axis=0).max()
    assert np.abs(x - x_ref).max() < 1e-5 * size
    assert abs(b.volume - a.volume) < 1e-5 * a.volume
    assert b.spring_residual == pytest.approx(a.spring_residual, rel=1e-3, abs=1e-6)
    np.testing.assert_allclose(b.angular_momentum, a.angular_momentum, rtol=1e-4, atol=1e-9)


@pytest.mark.skipif(TEST_DEVICE != "cpu", reason="the CPU's cooperative blocks; a GPU runs 1024 wide")
@pytest.mark.parametrize("method", ["jacobi", "gauss_seidel"])
def test_block_loop_in_blocks_of_256_threads(method, monkeypatch):
    """The block code path (barriers between phases, block sums) on Warp's CPU fibers; a
    missing barrier shows as a race, i.e. as a difference far above rounding."""
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    ref = run(False, method, 5, "icosphere:3")
    blk = make_sim(mesh={"path": "icosphere:3", "size": 0.2},
                   solver={"method": method, "iterations": 5, "substeps": 2, "guards": False})
    assert blk.block_loop_width == 256
    inflate_then_release(blk, 0.2, 20, 20)
    x_ref, x = ref.vertices(), blk.vertices()
    size = np.ptp(x_ref, axis=0).max()
    assert np.abs(x - x_ref).max() < 1e-5 * size
    st = blk.state()
    assert abs(mesh_volume(x - st.com, blk.mesh.faces) - st.volume) < 1e-4 * st.volume


def test_block_loop_limit_is_validated():
    with pytest.raises(ConfigError, match="block_loop_max_vertices"):
        SimConfig.from_dict({"solver": {"block_loop_max_vertices": -1}})
    sim = make_sim(solver={"block_loop_max_vertices": 0})
    assert sim.block_loop == (TEST_DEVICE == "cpu")  # 0 turns it off on a GPU only
