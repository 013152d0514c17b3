"""Sums that end in their producer's last block (BalloonSim.last_block_sums, reduce.last_block_condense):
the weights -> gas step, the moments -> rigid step and the closing volume -> gas finish each in one
launch instead of three. The last block adds the block partials in the order reduce.condense does,
so the substeps must agree bitwise with the three-launch sequence. On the CPU: Warp's cooperative
CPU blocks of 256 threads (the GPU's block code path, several blocks, a partial last one); on a GPU
the blocks finish in any order, which the ticket and the fence are for.
"""
import numpy as np
import pytest

import warp as wp

from solver_scenes import TEST_DEVICE, inflate_then_release, make_sim


def run(last_block: bool, method: str, one_pass: bool):
    sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2},
                   forces={"reaction_distribution": "geodesic"},
                   solver={"method": method, "iterations": 4, "substeps": 2, "guards": False,
                           "jacobi_one_pass": one_pass})
    sim.block_loop = False
    sim.fused = True
    assert sim.width > 1
    sim.last_block_sums = last_block
    sim.set_wind((1.0, 0.5, 0.0))
    inflate_then_release(sim, 0.2, 8, 8)
    return sim


@pytest.mark.parametrize("method, one_pass", [("jacobi", False), ("jacobi", True), ("gauss_seidel", False)])
def test_last_block_sums_are_the_three_launch_sums(method, one_pass, monkeypatch):
    if TEST_DEVICE == "cpu":
        monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    ref, new = run(False, method, one_pass), run(True, method, one_pass)
    moved = np.abs(ref.vertices() - ref.mesh.vertices).max()
    assert moved > 1e-3
    if TEST_DEVICE == "cpu":  # blocks in launch order: the same additions in the same order
        np.testing.assert_array_equal(new.vertices(), ref.vertices())
        np.testing.assert_array_equal(new.velocities(), ref.velocities())
        np.testing.assert_array_equal(new.body.numpy(), ref.body.numpy())
    else:  # a GPU: the same order of additions too, but float32 positions meet 16 frames of chaos
        size = np.ptp(ref.vertices(), axis=0).max()
        assert np.abs(new.vertices() - ref.vertices()).max() < 1e-5 * size
        a, b = ref.state(), new.state()
        assert abs(a.volume - b.volume) < 1e-6 * a.volume and abs(a.pressure - b.pressure) < 1e-6 * a.pressure
        np.testing.assert_allclose(b.angular_velocity, a.angular_velocity, atol=1e-6)
