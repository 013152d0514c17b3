"""The Jacobi pass's spring entries in slices of a warp (mesh.spring_rows, sim.sliced_springs: a
GPU's layout above JACOBI_SPLIT_MAX_VERTICES) against CSR rows. A vertex adds its springs in its
CSR order in either layout, so every Jacobi path gives the CSR layout's state bit for bit: the
multi-launch pass a thread a vertex (what the sliced layout is for), the split pass of four
threads a vertex, the block loop, and the predicted volume step's two passes."""
import numpy as np
import pytest

import warp as wp

import solver.sim
from bench.spring_layout import sliced_layout
from solver.mesh import SLICE_ROWS, build_topology, icosphere, spring_rows
from solver_scenes import TEST_DEVICE, inflate_then_release, make_sim


def random_csr(n: int, seed: int = 0) -> np.ndarray:
    degree = np.random.default_rng(seed).integers(0, 20, n)
    degree[[3, n - 1]] = 0  # rows of no entries, one of them last
    return np.concatenate([[0], np.cumsum(degree)]).astype(np.int32)


@pytest.mark.parametrize("offsets", [build_topology(icosphere(3)[1], 642).spring_offsets, random_csr(77)],
                         ids=["icosphere:3", "random"])
def test_spring_rows_lay_each_row_out_in_order(offsets):
    n, entries = len(offsets) - 1, int(offsets[-1])
    rows, pos, total = spring_rows(offsets, 1)  # width 1: the CSR layout itself
    assert np.array_equal(rows[:, 0], offsets[:-1]) and np.array_equal(rows[:, 1], offsets[1:])
    assert (rows[:, 2] == 1).all() and np.array_equal(pos, np.arange(entries)) and total == entries
    rows, pos, total = spring_rows(offsets, SLICE_ROWS)
    assert len(np.unique(pos)) == entries and pos.max() < total
    assert np.array_equal(pos, sliced_layout(offsets, SLICE_ROWS)[2])  # the bench's own construction
    slots = np.full(total, -1)
    slots[pos] = np.arange(entries)  # which CSR entry each slot holds
    for i in range(n):  # a row's walk (first, end, stride) meets its CSR entries in order
        assert list(slots[rows[i, 0]:rows[i, 1]:rows[i, 2]]) == list(range(offsets[i], offsets[i + 1]))
    lane = np.arange(n) % SLICE_ROWS
    assert ((rows[:, 0] - lane) % SLICE_ROWS == 0).all()  # a slice's rows start side by side
    assert total - entries < SLICE_ROWS * 20 * (n // SLICE_ROWS + 1)  # padding: at most a slice's longest row


PATHS = {  # path: (block loop, split pass, predicted volume step)
    "thread_a_vertex": (False, False, False),  # what the sliced layout is for
    "split": (False, True, False),
    "block_loop": (True, False, False),
    "predicted": (False, False, True),  # (solver.predicted_volume_max_vertices: a step every pass)
    "predicted_split": (False, True, True),
}


def jacobi_run(sliced: bool, path: str, monkeypatch):
    from solver.config import PREDICTED_VOLUME_ALWAYS

    loop, split, predicted = PATHS[path]
    monkeypatch.setattr(solver.sim, "sliced_springs", lambda is_cpu, n: sliced)
    if split and TEST_DEVICE == "cpu":
        monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)  # the split pass's tile sums: 256-wide blocks
    extra = {"volume_every": 1, "predicted_volume_max_vertices": PREDICTED_VOLUME_ALWAYS} if predicted else {}
    sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2},
                   solver={"method": "jacobi", "iterations": 6, "substeps": 2, "guards": False, **extra})
    rows = sim.d_spring_rows.numpy()
    assert sim.sliced_springs == sliced and (rows[:, 2] == (SLICE_ROWS if sliced else 1)).all()
    entries = 2 * len(sim.topology.springs)
    assert (sim.d_spring_other.shape[0] > entries) == sliced  # the slices' padding (642 = 20 slices + 2)
    sim.block_loop, sim.fused, sim.jacobi_split = loop, True, split  # (a GPU runs Jacobi's block loop if told)
    assert sim.predicted_volume == predicted
    inflate_then_release(sim, 0.2, 10, 10)
    return sim


@pytest.mark.parametrize("path", list(PATHS))
def test_sliced_springs_give_the_csr_layouts_bits(path, monkeypatch):
    csr, sliced = jacobi_run(False, path, monkeypatch), jacobi_run(True, path, monkeypatch)
    assert np.array_equal(csr.x.numpy(), sliced.x.numpy())
    assert np.array_equal(csr.v.numpy(), sliced.v.numpy())
    assert np.array_equal(csr.lam[0].numpy(), sliced.lam[0].numpy())
    assert csr.state().pressure == sliced.state().pressure
    # the springs had work to do: their multipliers are live and the shell has left its rest shape
    assert np.count_nonzero(csr.lam[0].numpy()) > 0.9 * len(csr.topology.springs)
    rest = csr.mesh.vertices - csr.mesh.vertices.mean(axis=0)
    moved = csr.vertices() - csr.state().com
    assert np.abs(np.linalg.norm(moved, axis=1) - np.linalg.norm(rest, axis=1)).max() > 0.01


def test_the_layout_follows_the_pass():
    """Sliced only on a GPU above JACOBI_SPLIT_MAX_VERTICES (where the pass runs a thread a vertex:
    the split pass, whose four lanes read neighbouring CSR entries, runs up to that size); CSR on the CPU."""
    limit = solver.sim.JACOBI_SPLIT_MAX_VERTICES
    assert solver.sim.sliced_springs(False, limit + 1) and not solver.sim.sliced_springs(False, limit)
    assert not solver.sim.sliced_springs(True, 10 * limit)
