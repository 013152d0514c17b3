"""Deterministic column sums (no atomics: the same input gives the same bits every run).

Stage 1: thread (k, c) sums rows c, c+S, c+2S, ... of column k (coalesced: columns are rows of
a (K, N) array). Stage 2: one thread per column adds the S partials in order.
"""
import warp as wp


@wp.kernel
def _partial_sums(
    # In:
    values: wp.array2d(dtype=wp.float64),  # (K, N)
    n: int,
    stride: int,
    # Out:
    partial: wp.array2d(dtype=wp.float64),  # (K, S)
):
    k, c = wp.tid()
    acc = wp.float64(0.0)
    i = c
    while i < n:
        acc += values[k, i]
        i += stride
    partial[k, c] = acc


@wp.kernel
def _final_sums(partial: wp.array2d(dtype=wp.float64), stride: int, out: wp.array(dtype=wp.float64)):
    k = wp.tid()
    acc = wp.float64(0.0)
    for c in range(stride):
        acc += partial[k, c]
    out[k] = acc


class ColumnSum:
    """Sums the K columns of a (K, N) float64 array into out[K], in a fixed order."""

    def __init__(self, columns: int, n: int, device):
        # One serial pass on the CPU (Warp runs CPU threads one after another anyway).
        self.stride = 1 if wp.get_device(device).is_cpu else min(256, max(1, n))
        self.n = n
        self.partial = wp.zeros((columns, self.stride), dtype=wp.float64, device=device)

    def __call__(self, values: wp.array2d, out: wp.array):
        k = values.shape[0]
        wp.launch(_partial_sums, dim=(k, self.stride), inputs=[values, self.n, self.stride],
                  outputs=[self.partial], device=values.device)
        wp.launch(_final_sums, dim=k, inputs=[self.partial, self.stride], outputs=[out],
                  device=values.device)
