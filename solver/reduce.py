"""Deterministic sums without atomics (the same input gives the same bits every run).

A sum is two stages of block reductions: each block of `width` threads sums `width` consecutive
values of a row with one tile sum (`block_sums`, or the producer kernel itself, e.g.
constraints.volume_partials), then one block per row folds the block partials (`condense`).
Consumers read the folded total with a plain load. Each kernel issues one tile op per value it
reduces (or one per row of values: block_partial_row), and never reads a shared tile that a later
tile op could overwrite.

On the GPU a block is `width` = 256 threads. On the CPU Warp runs one logical thread per block
(tile semantics of warp 1.19), so `width` = 1 and each tile op is a plain loop in that thread:
the same kernels, the same order of additions for a given device.
"""
from typing import Any

import warp as wp

# forward only: nothing differentiates through the solver (halves the kernels' compile time)
wp.set_module_options({"enable_backward": False})

TILE = 256  # threads per block on the GPU


@wp.func
def lane_share(partials: wp.array2d(dtype=wp.float64), row: int, count: int, lane: int, width: int):
    """This lane's strided share of partials[row, :count], added serially."""
    acc = wp.float64(0.0)
    c = lane
    while c < count:
        acc += partials[row, c]
        c += width
    return acc


@wp.func
def sum_partials(partials: wp.array2d(dtype=wp.float64), row: int, count: int, lane: int, width: int):
    """Sum of partials[row, :count] by one block: each thread adds a strided share serially,
    then one tile sum (one tile op per call: no shared tile is reused while another thread may
    still read it). The total is meant for lane 0. Every thread of the block must call it."""
    return wp.tile_sum(wp.tile(lane_share(partials, row, count, lane, width)))[0]


@wp.func
def block_partial(value: wp.float64, row: int, blk: int, lane: int, partials: wp.array2d(dtype=wp.float64)):
    """partials[row, blk] = the sum of `value` over the block (one tile op; every thread of the
    block must call it). A producer that calls it instead of writing a (K, N) table gives
    block_sums' partials of that table, bit for bit."""
    total = wp.tile_sum(wp.tile(value))[0]
    if lane == 0:
        partials[row, blk] = total


@wp.func
def block_partial_row(row: Any, blk: int, lane: int, partials: wp.array2d(dtype=wp.float64)):
    """partials[:, blk] = the sums of a float64 vector `row` (one entry a row of partials) over the
    block, in one tile op (every thread of the block must call it): the bits of one block_partial a
    row (the same reduction tree, a component at a time), at a fraction of the time (22 rows on an
    H100: 0.63x the force pass at 100k vertices, bench.force_pass)."""
    total = wp.tile_sum(wp.tile(row, preserve_type=True))[0]
    if lane == 0:
        for k in range(partials.shape[0]):
            partials[k, blk] = total[k]


@wp.kernel
def block_sums(
    # In:
    values: wp.array2d(dtype=wp.float64),  # (K, N)
    width: int,
    # Out:
    partials: wp.array2d(dtype=wp.float64),  # (K, ceil(N / width))
):
    k, b, lane = wp.tid()
    i = b * width + lane
    v = wp.float64(0.0)
    if i < values.shape[1]:
        v = values[k, i]
    block_partial(v, k, b, lane, partials)


@wp.kernel
def condense(partials: wp.array2d(dtype=wp.float64), count: int, width: int, out: wp.array2d(dtype=wp.float64)):
    """out[k, 0] = sum of partials[k, :count], one block per row."""
    k, lane = wp.tid()
    s = sum_partials(partials, k, count, lane, width)
    if lane == 0:
        out[k, 0] = s


def block_width(device) -> int:
    """Threads per block: TILE on GPUs; 1 on the CPU unless wp.config.enable_cpu_blocks (Warp runs
    CPU blocks as cooperative fibers then: slow, but the GPU's block code path, used by tests)."""
    if wp.get_device(device).is_cpu and not wp.config.enable_cpu_blocks:
        return 1
    return TILE


def n_blocks(n: int, width: int) -> int:
    return (n + width - 1) // width


class ColumnSum:
    """Sums the K rows of a (K, N) float64 array into out[K, 0], in a fixed order."""

    def __init__(self, columns: int, n: int, device):
        self.width = block_width(device)
        self.blocks = n_blocks(n, self.width)
        # block partials only where blocks are wider than one thread (CPU: rows summed directly)
        self.partial = wp.zeros((columns, self.blocks), dtype=wp.float64, device=device) if self.width > 1 else None

    def __call__(self, values: wp.array2d, out: wp.array2d, launch=wp.launch):
        """`launch`: wp.launch or a caller's wrapper with its signature (e.g. a recorder)."""
        k = values.shape[0]
        if self.width == 1:  # one thread per block: the block partials would be the values themselves
            launch(condense, (k, 1), block_dim=1, inputs=[values, values.shape[1], 1], outputs=[out],
                   device=values.device)
            return
        launch(block_sums, (k, self.blocks, self.width), block_dim=self.width,
               inputs=[values, self.width], outputs=[self.partial], device=values.device)
        self.condense_partials(out, launch)

    def condense_partials(self, out: wp.array2d, launch=wp.launch):
        """out[K, 0] from the block partials in self.partial (written by block_sums, or by a
        producer that adds its own: reduce.block_partial)."""
        launch(condense, (self.partial.shape[0], self.width), block_dim=self.width,
               inputs=[self.partial, self.blocks, self.width], outputs=[out], device=self.partial.device)
