"""solver.volume_every: a volume step after every k-th spring pass (and after the last).

What a temporally blocked spring pass would do (docs/PERFORMANCE_HISTORY.md, "What the
large-mesh targets would take"): a launch of k inner spring iterations can take the global
volume step once. The block loop and the multi-launch sequence skip the same steps (bit for bit
on the CPU:
test_solver_block_loop.py's volume_every cases). Here: the default, the checks on the value, and
the accuracy of k = 2 against the scene converged (60 iterations, a step after each), which on
the CPU measured the same as k = 1 (session 17: RMS vertex error 0.0030 for both at 10
iterations, CoM 2.50e-3 against 2.43e-3).
"""
import functools

import numpy as np
import pytest

from solver import ConfigError, SimConfig
from solver_scenes import inflate_then_release, make_sim, mesh_volume


def run(iterations: int, every: int = 1, method: str = "jacobi"):
    sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2},
                   solver={"method": method, "iterations": iterations, "substeps": 2, "guards": False,
                           "volume_every": every})
    inflate_then_release(sim, 0.2, 20, 20)
    return sim


def test_the_default_cadence_is_the_methods_and_bad_values_are_refused():
    """0 (the default): every 2nd pass for Jacobi, every pass for Gauss-Seidel (README: the
    stability suite kept all of Jacobi's verdicts at 2 and lost one of Gauss-Seidel's); an
    explicit value wins for both."""
    from solver.config import volume_cadence

    assert SimConfig().solver.volume_every == 0
    cadence = lambda **solver: volume_cadence(SimConfig.from_dict({"solver": solver}).solver)  # noqa: E731
    assert cadence(method="jacobi") == 2 and cadence(method="gauss_seidel") == 1
    assert cadence(method="jacobi", volume_every=1) == 1 and cadence(method="gauss_seidel", volume_every=3) == 3
    small = {"path": "icosphere:2", "size": 0.2}
    assert make_sim(mesh=small, solver={"method": "jacobi"}).volume_every == 2
    assert make_sim(mesh=small).volume_every == 1  # (Gauss-Seidel, the default method)
    for bad in (-1, -2, 1.5, True, "2", 1001):
        with pytest.raises(ConfigError, match="volume_every"):
            SimConfig.from_dict({"solver": {"volume_every": bad}})
    # the GPU's predicted volume step forms a step in every pass: only at a cadence of 1
    assert make_sim(mesh=small, solver={"method": "jacobi", "volume_every": 1}).predicted_volume
    assert not make_sim(mesh=small, solver={"method": "jacobi"}).predicted_volume


@functools.lru_cache(maxsize=1)
def converged():
    ref = run(60)
    return ref.vertices(), ref.state()


def rms(sim, x_ref):
    return np.sqrt(np.mean(np.sum((sim.vertices() - x_ref) ** 2, axis=1)))


@pytest.mark.parametrize("iterations", [6, 10])
def test_a_step_every_second_pass_is_as_accurate(iterations):
    """Inflate then release at 6 and 10 Jacobi iterations: k = 2 as close to the converged scene
    as k = 1 (within 3% in RMS vertex error; measured 0.97-1.01x); the closing volume is still the
    mesh's and stays within 1e-4 of the reference's (measured 6e-6). k = 5 is measurably worse at 10
    iterations (measured 1.17x): the test's bound could see a worse k = 2."""
    x_ref, r = converged()
    every_pass, every_second = run(iterations), run(iterations, 2)
    e1, e2 = rms(every_pass, x_ref), rms(every_second, x_ref)
    assert 1e-4 < e1 and e2 < 1.03 * e1
    assert not np.array_equal(every_second.vertices(), every_pass.vertices())  # (the option acts)
    s = every_second.state()
    assert abs(mesh_volume(every_second.vertices() - s.com, every_second.mesh.faces) - s.volume) < 1e-5 * s.volume
    assert abs(s.volume - r.volume) < 1e-4 * r.volume
    if iterations == 10:
        assert rms(run(iterations, 5), x_ref) > 1.1 * e1


@pytest.mark.parametrize("method", ["jacobi", "gauss_seidel"])
def test_the_fused_gpu_sequence_skips_the_same_steps(method):
    """The GPU's fused multi-launch sequence (block partials; Jacobi: the step applied inside the
    next pass, or by close_substep after the last) against the device's default path (on the CPU
    the block loop), k = 2, 5 iterations:
    the same to float32 rounding (the sums' order differs), and unlike k = 1."""
    sims = []
    for every, fused in ((2, False), (2, True), (1, True)):
        sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2},
                       solver={"method": method, "iterations": 5, "substeps": 2, "guards": False,
                               "volume_every": every, "predicted_volume_max_vertices": 0})
        if fused:
            sim.fused, sim.block_loop = True, False
        inflate_then_release(sim, 0.2, 20, 20)
        sims.append(sim)
    loop, fused, fused_every_pass = (s.vertices() for s in sims)
    size = np.ptp(loop, axis=0).max()
    assert np.abs(fused - loop).max() < 1e-5 * size
    assert np.abs(fused_every_pass - loop).max() > 1e-4 * size
    assert sims[1].state().volume == pytest.approx(sims[0].state().volume, rel=1e-5)
