"""bench.perf.traffic counts the volume steps a substep takes the way the solver takes them
(sim._iterate: after every solver.volume_every-th spring pass and after the last). Checked
against the solver itself: the volume steps counted while a multi-launch CPU frame iterates."""
import pytest

from bench.common import make_sim
from bench.perf import traffic, volume_steps
from bench.scenes import timing_cfg


def test_volume_steps_is_the_ceiling_of_passes_over_cadence():
    assert [volume_steps(10, k) for k in (1, 2, 3, 4, 5, 10, 20)] == [10, 5, 4, 3, 2, 1, 1]
    assert volume_steps(7, 2) == 4  # after passes 2, 4, 6 and the last, 7


def _steps_taken(sim) -> int:
    """Volume steps taken inside one substep's iterations of a multi-launch frame: their sums
    formed by a volume-partials launch, by the unfused sequence or by a spring pass that
    predicts them (fused Jacobi at volume_every 1). The closing gradient after them is not a step."""
    taken, inside = [0], [False]
    partials, project, iterate = sim._volume_partials, sim._project_volume, sim._iterate
    predicted = sim._predicted_pass

    def count_predicted(*a, **k):
        taken[0] += 1
        return predicted(*a, **k)

    def count_partials(*a, **k):
        taken[0] += inside[0]
        return partials(*a, **k)

    def count_project(*a, **k):
        taken[0] += 1
        return project(*a, **k)

    def in_iterate(*a, **k):
        inside[0] = True
        try:
            return iterate(*a, **k)
        finally:
            inside[0] = False

    sim._volume_partials, sim._project_volume, sim._iterate = count_partials, count_project, in_iterate
    sim._predicted_pass = count_predicted
    sim.step()
    return taken[0]


@pytest.mark.parametrize("method,every,iterations", [("jacobi", 0, 10), ("jacobi", 1, 10), ("jacobi", 3, 10),
                                                     ("gauss_seidel", 0, 10), ("gauss_seidel", 2, 7)])
@pytest.mark.parametrize("fused", [False, True])  # (the GPU's volume sequence: fused_iterations)
def test_traffic_counts_the_volume_steps_the_solver_takes(method, every, iterations, fused):
    cfg = timing_cfg("icosphere:2", method, "uniform", "cpu", graph=False)
    cfg["solver"].update(volume_every=every, iterations=iterations, substeps=1)
    sim = make_sim(cfg)
    sim.block_loop = False  # (the CPU's default is one launch a substep: no steps to count)
    sim.fused = fused
    t = traffic(sim)
    assert t["volume_steps_per_substep"] == _steps_taken(sim)
    # and the frame's bytes grow by one volume step's per step taken
    cfg["solver"]["volume_every"] = 1
    t1 = traffic(make_sim(cfg))
    per_step = t1["bytes_iter_volume_access"]
    extra = (t1["volume_steps_per_substep"] - t["volume_steps_per_substep"]) * per_step
    assert t1["bytes_frame_access"] - t["bytes_frame_access"] == extra
