"""The one-launch constraint loop (solver/block_loop.py) against the multi-launch sequence.

Reference: the multi-launch sequence (one kernel per Jacobi pass or spring colour, then the
volume gradient, its column sum, the multiplier and the projection), which the GPU runs above
solver.block_loop_max_vertices. The block loop runs the same wp.funcs per element in the same
order, so on the CPU (one thread) the two are bitwise equal; with 256 threads a block (the
GPU's code path: strided loops, block barriers, tile sums; on the CPU as Warp's cooperative
fibers) and on a GPU the order of the volume sums differs, and up to 50k vertices the
multi-launch Jacobi pass adds a vertex's spring corrections in another order (four lanes a vertex,
constraints.project_springs_split), so positions agree to float32 rounding accumulated over the run. Scene: inflate (the volume target rising) then release.
"""
import numpy as np
import pytest

import warp as wp

from solver import ConfigError, SimConfig
from solver_scenes import TEST_DEVICE, inflate_then_release, make_sim, mesh_volume


def run(block_loop: bool, method: str, iterations: int, mesh: str = "icosphere:3", spin: bool = False,
        scene: str = "", **sections):
    forces = {"reaction_distribution": "uniform"} if spin else {}
    forces.update(sections.pop("forces", {}))
    # (the GPU's multi-launch Jacobi would take the first-order predicted volume step on this
    # mesh by default; the block loop runs the exact sequence: compare like with like)
    solver = {"method": method, "iterations": iterations, "substeps": 2, "guards": False,
              "block_loop_max_vertices": 100_000, "predicted_volume_max_vertices": 0}
    solver.update(sections.pop("solver", {}))
    sim = make_sim(mesh={"path": mesh, "size": 0.2}, forces=forces, solver=solver, **sections)
    # small mesh under the limit: the block loop on the CPU, and on a GPU for Gauss-Seidel
    assert sim.block_loop == (TEST_DEVICE == "cpu" or method == "gauss_seidel")
    sim.block_loop = block_loop
    if spin:  # the rigid step's spin, drag and friction in a side wind, the uniform reaction
        sim.set_motion(linear=(0.3, 0.0, 0.0), angular=(0.0, 2.0, 5.0))
        sim.set_wind((2.0, -1.0, 0.0))
    if scene == "hold":  # the regulator, then a tilted jet from a moved outlet
        sim.hold_pressure(2000.0)
        for _ in range(15):
            sim.step()
        sim.hold_pressure(None)
        sim.set_outlet_vertex(5)
        sim.set_jet_direction((0.3, 0.0, -1.0))
    inflate_then_release(sim, 0.2, 20, 20)
    return sim


# odd and even iteration counts: Jacobi ends in the other buffer after an odd count; with and
# without spin, wind and the uniform reaction; and the options each phase branches on
CASES = [(m, it, False, "", {}) for m in ("jacobi", "gauss_seidel") for it in (5, 6)]
CASES += [("gauss_seidel", 5, True, "", {}), ("jacobi", 6, True, "", {})]
CASES += [(m, 3, False, "hold", {}) for m in ("jacobi", "gauss_seidel")]
CASES += [("gauss_seidel", 3, False, "", {"shell": {"min_area_fraction": 0.0}, "solver": {"substeps": 1}}),
          ("jacobi", 4, False, "", {"solver": {"damping": 3.0, "substeps": 3}}),
          ("gauss_seidel", 4, False, "", {"outlet": {"flow_model": "bernoulli"}, "shell": {"shape_frequency": 0.0}}),
          ("gauss_seidel", 2, False, "", {"solver": {"guards": True, "substeps": 1, "max_substeps": 8}})]
# solver.volume_every: volume steps after passes 2, 4 and the last (odd count), after the last only
CASES += [("jacobi", 5, False, "", {"solver": {"volume_every": 2}}),
          ("gauss_seidel", 5, False, "", {"solver": {"volume_every": 2}}),
          ("jacobi", 4, True, "", {"solver": {"volume_every": 9}})]


@pytest.mark.parametrize("method, iterations, spin, scene, sections", CASES)
def test_block_loop_matches_the_multi_launch_sequence(method, iterations, spin, scene, sections):
    import copy

    ref = run(False, method, iterations, spin=spin, scene=scene, **copy.deepcopy(sections))
    blk = run(True, method, iterations, spin=spin, scene=scene, **copy.deepcopy(sections))
    a, b = ref.state(), blk.state()
    x_ref, x = ref.vertices(), blk.vertices()
    assert blk.rejections == ref.rejections
    if TEST_DEVICE == "cpu":  # one thread, the same operations in the same order
        assert np.array_equal(x, x_ref) and np.array_equal(blk.v.numpy(), ref.v.numpy())
        assert np.array_equal(blk.body.numpy(), ref.body.numpy())  # every field of the body, bit for bit
        assert b.spring_residual == a.spring_residual
        return
    size = np.ptp(x_ref, axis=0).max()
    assert np.abs(x - x_ref).max() < 1e-5 * size
    assert abs(b.volume - a.volume) < 1e-5 * a.volume
    assert b.spring_residual == pytest.approx(a.spring_residual, rel=1e-3, abs=1e-6)
    np.testing.assert_allclose(b.angular_momentum, a.angular_momentum, rtol=1e-4, atol=1e-9)


@pytest.mark.skipif(TEST_DEVICE != "cpu", reason="bitwise on one CPU thread; a GPU's block loop and coloured "
                    "sweep differ in order, which this collapsing release amplifies (test_area_floor* run "
                    "the GPU's area_floor_again)")
@pytest.mark.parametrize("substeps, iterations", [(1, 5), (2, 4)])
def test_block_loop_matches_with_the_area_floor_acting(substeps, iterations):
    """The area floor's second pass (rotation.area_floor_again in the sequence, finish_phase in the
    block loop) where it acts: the dog at few iterations, Gauss-Seidel, one CPU thread (two would
    sum in another order). The icosphere cases above never touch the floor (1 and 2 passes give
    the same bits there); here the second pass moves the result (by ~0.1 m over the run)."""
    import copy

    kw = dict(mesh="meshes/dog_2k5.obj", shell={"shape_frequency": 0.0},
              solver={"substeps": substeps, "cpu_threads": 1})
    one = copy.deepcopy(kw)
    one["shell"]["min_area_passes"] = 1
    once = run(False, "gauss_seidel", iterations, **one)
    ref = run(False, "gauss_seidel", iterations, **copy.deepcopy(kw))
    blk = run(True, "gauss_seidel", iterations, **copy.deepcopy(kw))
    x_ref, x = ref.vertices(), blk.vertices()
    assert np.all(np.isfinite(x_ref))
    assert np.abs(once.vertices() - x_ref).max() > 1e-3  # the second pass acted
    assert np.array_equal(x, x_ref) and np.array_equal(blk.v.numpy(), ref.v.numpy())
    assert np.array_equal(blk.body.numpy(), ref.body.numpy())


@pytest.mark.skipif(TEST_DEVICE != "cpu", reason="the CPU's cooperative blocks; a GPU runs 1024 wide")
@pytest.mark.parametrize("method, spin, min_area", [("jacobi", False, 0.05), ("gauss_seidel", False, 0.05),
                                                     ("gauss_seidel", True, 0.0)])
def test_block_loop_in_blocks_of_256_threads(method, spin, min_area, monkeypatch):
    """The block code path (barriers between phases, block sums) on Warp's CPU fibers against the
    one-thread sequence: only the sums' order differs, which moves the float32 positions by an
    ulp or so of their coordinates (the balloon rises ~1.3 m: 1.6e-7 m measured), so positions
    may differ by 8 ulp; a missing barrier, i.e. a race, shows above that (each barrier removed in
    turn failed) or in the thrust (the spin case runs the uniform reaction, whose gas step reads
    the outlet frame: a race there moved the thrust 100x)."""
    ref = run(False, method, 5, "icosphere:3", spin=spin, shell={"min_area_fraction": min_area})
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    blk = run(True, method, 5, "icosphere:3", spin=spin, shell={"min_area_fraction": min_area})
    assert blk.block_loop_width == 256
    x_ref, x = ref.vertices(), blk.vertices()
    assert np.abs(x - x_ref).max() < 8 * np.finfo(np.float32).eps * np.abs(x_ref).max()
    a, st = ref.state(), blk.state()
    # uniform reaction: nothing rounds in float32 on the way (measured 3e-15 N); geodesic: the
    # weight sum's order moves the float32 reaction shares by an ulp (8e-8 N of 0.12 N measured)
    tol = 1e-12 if spin else 1e-6 * np.linalg.norm(a.thrust)
    np.testing.assert_allclose(st.thrust, a.thrust, rtol=0, atol=tol)
    assert abs(mesh_volume(x - st.com, blk.mesh.faces) - st.volume) < 1e-4 * st.volume


def test_block_loop_limit_is_validated():
    for bad in (-1, True, 2.5):
        with pytest.raises(ConfigError, match="block_loop_max_vertices"):
            SimConfig.from_dict({"solver": {"block_loop_max_vertices": bad}})
    sim = make_sim(solver={"block_loop_max_vertices": 0})
    assert sim.block_loop == (TEST_DEVICE == "cpu")  # 0 turns it off on a GPU only
