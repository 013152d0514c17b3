"""Frames are captured once and replayed (sim._launch_frame): recorded launches on the CPU, a
CUDA graph on the GPU. The replay must be the very same computation as launching every kernel
afresh: identical bits after inflating, a release whose violent frames the guards redo with
more substeps (new recordings), and a reset."""
import numpy as np

from solver_scenes import inflate_then_release, make_sim


def run(captured: bool):
    sim = make_sim(gas={"initial_excess_pressure": 3e4, "excess_pressure": 3e4}, outlet={"area": 1e-3})
    sim.replay = captured  # CPU: record and replay
    sim.cfg.solver.cuda_graph = captured  # CUDA: capture a graph (read by step() each frame)
    inflate_then_release(sim, 0.2, 10, 20)
    mid = sim.vertices()
    sim.reset()
    sim.inflate(0.1)
    for _ in range(5):
        sim.step(1 / 120)  # another dt: another recording
    return sim, mid


def test_replayed_frames_are_bitwise_the_launched_ones():
    a, mid_a = run(False)
    b, mid_b = run(True)
    assert b.rejections == a.rejections > 0  # the guards did redo frames
    assert np.array_equal(mid_a, mid_b)
    assert np.array_equal(a.vertices(), b.vertices())
    assert a.state().moles == b.state().moles
    captures = lambda sim: len(sim._recorded) + len(sim._graphs)  # noqa: E731
    assert captures(b) >= 3 and captures(a) == 0
