"""The block loop on several CPU threads (solver.cpu_threads; block_loop.Team) against one thread.

Reference: the one-thread block loop, itself bitwise the multi-launch sequence
(test_solver_block_loop.py). With T threads each phase's elements are split into T contiguous
chunks and the sums (V, sum w |grad V|^2, the geodesic weights, the 22 moment columns) are T
partial sums added in lane order: positions may differ from one thread's by the rounding of
those float64 sums carried into float32 (measured: 1e-14-2e-16 m), bounded here like the fibers'
test by 8 ulp of the coordinates. A missing barrier is a race: it shows as a larger difference,
as a thread count that does not give the same bits twice, or in the thrust. Three threads on this
2-core machine also test an uneven split and the barrier's yield when threads outnumber cores.
"""
import concurrent.futures

import numpy as np
import pytest

from solver import ConfigError, SimConfig, block_loop
from solver.sim import LostLaneError
from solver_scenes import TEST_DEVICE, inflate_then_release, make_sim

pytestmark = pytest.mark.skipif(TEST_DEVICE != "cpu", reason="the CPU's threads (run by the CPU suite)")


def run(threads: int, method: str, spin: bool = False, frames: int = 15):
    forces = {"reaction_distribution": "uniform"} if spin else {}
    sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2}, forces=forces,
                   solver={"method": method, "iterations": 5, "substeps": 2, "cpu_threads": threads})
    assert sim.block_loop and sim.cpu_threads == threads and sim.block_loop_width == threads
    if spin:  # the rigid step's spin, drag and friction in a side wind
        sim.set_motion(linear=(0.3, 0.0, 0.0), angular=(0.0, 2.0, 5.0))
        sim.set_wind((2.0, -1.0, 0.0))
    inflate_then_release(sim, 0.2, frames, frames)
    return sim


@pytest.mark.parametrize("method, threads, spin", [("gauss_seidel", 2, False), ("jacobi", 2, False),
                                                    ("gauss_seidel", 3, True), ("jacobi", 3, True)])
def test_threads_match_one_thread(method, threads, spin):
    ref, par = run(1, method, spin), run(threads, method, spin)
    x_ref, x = ref.vertices(), par.vertices()
    assert np.abs(x - x_ref).max() < 8 * np.finfo(np.float32).eps * np.abs(x_ref).max()
    a, b = ref.state(), par.state()
    assert b.volume == pytest.approx(a.volume, rel=1e-6)
    assert b.pressure == pytest.approx(a.pressure, rel=1e-9)
    assert b.moles == pytest.approx(a.moles, rel=1e-12)
    np.testing.assert_allclose(b.thrust, a.thrust, rtol=0, atol=1e-6 * np.linalg.norm(a.thrust) + 1e-12)
    np.testing.assert_allclose(b.angular_momentum, a.angular_momentum, rtol=1e-5, atol=1e-12)
    assert b.spring_residual == pytest.approx(a.spring_residual, rel=1e-4)


def test_two_threads_give_the_same_bits_twice():
    first, second = run(2, "gauss_seidel", spin=True), run(2, "gauss_seidel", spin=True)
    assert np.array_equal(first.vertices(), second.vertices())
    assert np.array_equal(first.v.numpy(), second.v.numpy())
    assert np.array_equal(first.body.numpy(), second.body.numpy())


class _LostLane:
    """A pool whose threads never run what they are given (or fail with `error` first): lane 0
    then waits at its first barrier for a lane that does not come."""

    def __init__(self, error: Exception | None = None):
        self.error = error

    def submit(self, fn):
        f = concurrent.futures.Future()
        if self.error is None:
            f.set_result(None)
        else:
            f.set_exception(self.error)
        return f


@pytest.mark.parametrize("error", [None, ValueError("a lane failed before its launch")])
def test_a_lost_lane_is_reported_instead_of_hanging(error, monkeypatch):
    # ~0.5 s of waiting at a barrier before giving up, not ~30 s (read when the frame is recorded)
    monkeypatch.setattr(block_loop, "YIELDS_BEFORE_ABORT", 100_000)
    sim = make_sim(solver={"cpu_threads": 2})  # guards on: a frame can be rolled back
    sim.inflate(0.2)
    sim.step()
    x0, v0, body0 = sim.vertices().copy(), sim.v.numpy().copy(), sim.body.numpy().copy()
    sim._team_pool = _LostLane(error)
    with pytest.raises(ValueError if error else LostLaneError, match="failed" if error else "lost each other"):
        sim.step()
    assert not sim._team_sync.numpy().any()  # the barrier is reset for the next substep
    if error is None:  # the state from before the frame, as for a diverged one
        assert np.array_equal(sim.vertices(), x0) and np.array_equal(sim.v.numpy(), v0)
        assert np.array_equal(sim.body.numpy(), body0)
        sim._team_pool = None  # real threads again: the next frame runs
        sim.step()
        assert sim.frames == 2 and np.isfinite(sim.vertices()).all()


def test_thread_count_is_validated_and_resolved():
    for bad in (-1, True, 2.5, 300, "2"):
        with pytest.raises(ConfigError, match="cpu_threads"):
            SimConfig.from_dict({"solver": {"cpu_threads": bad}})
    assert block_loop.cpu_threads(3, 100) == 3  # asked for: as asked, at any size
    assert block_loop.cpu_threads(0, block_loop.THREADS_FROM_VERTICES - 1) == 1  # automatic, small mesh
    assert block_loop.cpu_threads(0, 10**5) in (1, 2)  # automatic: one per usable core, at most 2
    assert make_sim().cpu_threads == 1  # icosphere:3 (642 vertices) is below the threshold
