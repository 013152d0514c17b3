"""Deterministic sums without atomics (the same input gives the same bits every run).

A sum is two stages of block reductions: each block of `width` threads loads TILE consecutive
values of a row with one tile load and sums them (`block_sums`), and the consumer of the sum
adds the row's block partials itself in TILE-sized chunks (`sum_partials`, called by every block
that needs the total, so no extra launch and no host round trip). Where there are many partials,
`condense` first folds them into one value per row.

On the GPU a block is `width` = 256 threads. On the CPU Warp runs one logical thread per block
(tile semantics of warp 1.19), so `width` = 1 and each tile op is a plain loop in that thread:
the same kernels, the same order of additions for a given device.
"""
import warp as wp

TILE = 256  # values per tile load / per block partial
CONDENSE_ABOVE = 1024  # more partials than this: fold them in one launch first


@wp.func
def sum_partials(partials: wp.array2d(dtype=wp.float64), row: int, count: int):
    """Sum of partials[row, :count]. Every thread of the block must call it (tile ops)."""
    if count == 1:  # uniform across the block, so no thread skips a tile op another runs
        return partials[row, 0]
    acc = wp.float64(0.0)
    for c in range((count + TILE - 1) // TILE):
        acc += wp.tile_sum(wp.tile_load(partials[row], shape=TILE, offset=c * TILE))[0]
    return acc


@wp.kernel
def block_sums(
    # In:
    values: wp.array2d(dtype=wp.float64),  # (K, N)
    # Out:
    partials: wp.array2d(dtype=wp.float64),  # (K, ceil(N / TILE))
):
    k, b, lane = wp.tid()
    s = wp.tile_sum(wp.tile_load(values[k], shape=TILE, offset=b * TILE))
    if lane == 0:
        partials[k, b] = s[0]


@wp.kernel
def condense(partials: wp.array2d(dtype=wp.float64), count: int, out: wp.array2d(dtype=wp.float64)):
    """out[k, 0] = sum of partials[k, :count]."""
    k, lane = wp.tid()
    s = sum_partials(partials, k, count)
    if lane == 0:
        out[k, 0] = s


def block_width(device) -> int:
    return 1 if wp.get_device(device).is_cpu else TILE


def n_blocks(n: int) -> int:
    return (n + TILE - 1) // TILE


class ColumnSum:
    """Sums the K rows of a (K, N) float64 array into out[K, 0], in a fixed order."""

    def __init__(self, columns: int, n: int, device):
        self.width = block_width(device)
        self.blocks = n_blocks(n)
        self.partial = wp.zeros((columns, self.blocks), dtype=wp.float64, device=device)

    def __call__(self, values: wp.array2d, out: wp.array2d):
        k = values.shape[0]
        wp.launch(block_sums, dim=(k, self.blocks, self.width), block_dim=self.width,
                  inputs=[values], outputs=[self.partial], device=values.device)
        wp.launch(condense, dim=(k, self.width), block_dim=self.width,
                  inputs=[self.partial, self.blocks], outputs=[out], device=values.device)
