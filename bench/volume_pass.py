"""The volume gather, `constraints.volume_partials` (six launches a Jacobi frame, 66 µs each at
1M vertices on an H100 in session 25's kernel profile), against the versions it replaced in
session 27 and the gradient alone:

- `partials`: the solver's kernel: grad V gathered along the walk around each vertex's one-ring
  (mesh.fan_walks: each neighbour's position loaded once), the block's two sums (V and
  sum w |grad V|^2) as one tile sum of a wp.vec2d (reduce.block_partial_row);
- `pairs`: the same sums, grad V gathered over face_pair's rows (two positions a triangle);
- `rows_carry`: `pairs` keeping the last row's k for the next row's j, as the normal, drag and
  floor gathers do: one position a neighbour like the walk, but 8 B of row a triangle instead of
  4 B of walk a neighbour. It would let the solver drop `Topology.ring` (32 B a vertex);
- `sliced`: `partials` with the walk laid out in slices of a warp (mesh.spring_rows' SELL-32, as
  the Jacobi pass's springs above 50k vertices since session 28): a warp's threads, each at its
  k-th walk entry, load neighbouring words;
- `two_sums`: `pairs` with a tile sum each (reduce.block_partial twice): the solver until session 26;
- `gradient`: the solver's grad V alone, no sums (what the sums cost over it).

On the timed scene (bench/scenes.py) after a few frames, each variant is a CUDA graph of REPS
launches; the variants alternate round by round. The block sums of `partials` and `pairs` are
(and `rows_carry`'s) are compared with `two_sums`' (largest difference over the larger sum): the same bits, as face_pair's
rows are in walk order (so both gathers add a vertex's triangles in one order) and one tile sum of
a vec2d runs the reduction tree of two. CPU: blocks of one thread unless wp.config.enable_cpu_blocks (256 fibers, as the test runs).

    python -m bench.volume_pass [--device cuda] [--meshes icosphere:4,sphere:100000,sphere:1000000] [--rounds 8]
"""
from __future__ import annotations

import numpy as np
import warp as wp

from solver.constraints import volume_partials, volume_terms, volume_terms_span
from solver.mesh import RING_BREAK, SLICE_ROWS, spring_rows
from solver.reduce import block_partial, block_partial_row, block_width, n_blocks
from solver.types import Body

from .common import log
from .scaling import stepped_scene
from .spring_variants import alternating_medians, variant_bench_main

wp.set_module_options({"enable_backward": False})

REPS = 20  # launches a timed graph
MESHES = "icosphere:4,sphere:100000,sphere:1000000"


@wp.func
def pair_volume_terms(p: wp.array(dtype=wp.vec3), face_offsets: wp.array(dtype=int),
                      face_pair: wp.array(dtype=wp.vec2i), inv_mass_rest: wp.array(dtype=float),
                      mass_scale: wp.float64, i: int):
    """constraints.volume_terms until session 26: two positions loaded a triangle."""
    g = wp.vec3(0.0)
    for s in range(face_offsets[i], face_offsets[i + 1]):
        jk = face_pair[s]
        g += wp.cross(p[jk[0]], p[jk[1]])
    g = g / 6.0
    share = wp.float64(wp.dot(p[i], g)) / wp.float64(3.0)
    weight = wp.float64(inv_mass_rest[i] * wp.dot(g, g)) / mass_scale
    return g, share, weight


@wp.func
def rows_carry_volume_terms(p: wp.array(dtype=wp.vec3), face_offsets: wp.array(dtype=int),
                            face_pair: wp.array(dtype=wp.vec2i), inv_mass_rest: wp.array(dtype=float),
                            mass_scale: wp.float64, i: int):
    """pair_volume_terms with the carry of forces.vertex_normal: a row's j is the last row's k
    (rows in walk order), whose position is kept; the same products in the same order."""
    g = wp.vec3(0.0)
    k_last = int(-1)
    pk_last = wp.vec3(0.0)
    for s in range(face_offsets[i], face_offsets[i + 1]):
        jk = face_pair[s]
        pj = pk_last
        if jk[0] != k_last:
            pj = p[jk[0]]
        pk = p[jk[1]]
        g += wp.cross(pj, pk)
        k_last = jk[1]
        pk_last = pk
    g = g / 6.0
    share = wp.float64(wp.dot(p[i], g)) / wp.float64(3.0)
    weight = wp.float64(inv_mass_rest[i] * wp.dot(g, g)) / mass_scale
    return g, share, weight


@wp.kernel
def volume_partials_sliced(
    # Model:
    inv_mass_rest: wp.array(dtype=float),
    ring_rows: wp.array(dtype=wp.vec3i),
    ring: wp.array(dtype=int),
    width: int,
    # State in:
    body: wp.array(dtype=Body),
    p: wp.array(dtype=wp.vec3),
    # State out:
    grad: wp.array(dtype=wp.vec3),
    partials: wp.array2d(dtype=wp.float64),
):
    blk, lane = wp.tid()
    i = blk * width + lane
    share = wp.float64(0.0)
    weight = wp.float64(0.0)
    if i < p.shape[0]:
        row = ring_rows[i]
        g, share, weight = volume_terms_span(p, ring, row[0], row[1], row[2], inv_mass_rest, body[0].mass_scale, i)
        grad[i] = g
    block_partial_row(wp.vec2d(share, weight), blk, lane, partials)


def sliced_ring(sim):
    """The sim's walk (Topology.ring) in SELL-32 slices: (ring_rows, ring) on its device."""
    rows, pos, total = spring_rows(sim.topology.ring_offsets, SLICE_ROWS)
    ring = np.full(total, RING_BREAK, dtype=np.int32)  # (padding: never read)
    ring[pos] = sim.topology.ring
    return wp.array(rows, dtype=wp.vec3i, device=sim.device), wp.array(ring, dtype=int, device=sim.device)


def _pair_kernel(one_sum: bool, carry: bool = False):
    """volume_partials over face_pair's rows (each triangle's two positions, or the carry), its
    sums in one tile op or two (GPU blocks only: no width-1 branch)."""

    @wp.kernel(module="unique")
    def kernel(
        # Model:
        inv_mass_rest: wp.array(dtype=float),
        face_offsets: wp.array(dtype=int),
        face_pair: wp.array(dtype=wp.vec2i),
        width: int,
        # State in:
        body: wp.array(dtype=Body),
        p: wp.array(dtype=wp.vec3),
        # State out:
        grad: wp.array(dtype=wp.vec3),
        partials: wp.array2d(dtype=wp.float64),
    ):
        blk, lane = wp.tid()
        i = blk * width + lane
        share = wp.float64(0.0)
        weight = wp.float64(0.0)
        if i < p.shape[0]:
            if wp.static(carry):
                g, share, weight = rows_carry_volume_terms(p, face_offsets, face_pair, inv_mass_rest,
                                                           body[0].mass_scale, i)
            else:
                g, share, weight = pair_volume_terms(p, face_offsets, face_pair, inv_mass_rest, body[0].mass_scale, i)
            grad[i] = g
        if wp.static(one_sum):
            block_partial_row(wp.vec2d(share, weight), blk, lane, partials)
        else:
            block_partial(share, 0, blk, lane, partials)
            block_partial(weight, 1, blk, lane, partials)

    return kernel


volume_partials_pairs = _pair_kernel(one_sum=True)
volume_partials_two_sums = _pair_kernel(one_sum=False)
volume_partials_rows_carry = _pair_kernel(one_sum=True, carry=True)


@wp.kernel
def volume_gradient_only(
    inv_mass_rest: wp.array(dtype=float),
    ring_offsets: wp.array(dtype=int),
    ring: wp.array(dtype=int),
    body: wp.array(dtype=Body),
    p: wp.array(dtype=wp.vec3),
    grad: wp.array(dtype=wp.vec3),
):
    """grad V alone (the shares volume_terms returns are dropped)."""
    i = wp.tid()
    g, share, weight = volume_terms(p, ring_offsets, ring, inv_mass_rest, body[0].mass_scale, i)
    grad[i] = g


VARIANTS = ("partials", "sliced", "pairs", "rows_carry", "two_sums")


def launchers(sim):
    """{variant: fn launching it once} and {variant: its (2, blocks) block sums}."""
    n, dev = sim.n_vertices, sim.device
    w = block_width(dev)
    blocks = n_blocks(n, w)
    grad = wp.zeros_like(sim.x)
    part = {k: wp.zeros((2, blocks), dtype=wp.float64, device=dev) for k in VARIANTS}
    walk = [sim.d_inv_mass, sim.d_ring_offsets, sim.d_ring]
    rows = [sim.d_inv_mass, sim.d_face_offsets, sim.d_face_pair]
    sliced = [sim.d_inv_mass, *sliced_ring(sim)]

    def launch(kernel, model, key):
        return lambda: wp.launch(kernel, (blocks, w), block_dim=w, device=dev, inputs=model + [w, sim.body, sim.x],
                                 outputs=[grad, part[key]])
    return {"partials": launch(volume_partials, walk, "partials"),
            "sliced": launch(volume_partials_sliced, sliced, "sliced"),
            "pairs": launch(volume_partials_pairs, rows, "pairs"),
            "rows_carry": launch(volume_partials_rows_carry, rows, "rows_carry"),
            "two_sums": launch(volume_partials_two_sums, rows, "two_sums"),
            "gradient": lambda: wp.launch(volume_gradient_only, n, device=dev, inputs=walk + [sim.body, sim.x],
                                          outputs=[grad])}, part


def measure(mesh: str, device: str, rounds: int) -> dict:
    sim = stepped_scene(mesh, device, "jacobi")
    fns, part = launchers(sim)
    for f in fns.values():
        f()
    wp.synchronize_device(device)
    sums = {k: part[k].numpy() for k in VARIANTS}
    scale = np.abs(sums["two_sums"]).sum(axis=1).max()
    compared = ("partials", "sliced", "pairs", "rows_carry")
    agree = {k: float(np.abs(sums[k] - sums["two_sums"]).max() / scale) for k in compared}
    ms = alternating_medians(fns, device, rounds, REPS)
    row = {"mesh": mesh, "n_vertices": sim.n_vertices, "rounds": rounds} | {f"ms_{k}": v for k, v in ms.items()}
    row |= {f"{k}_over_two_sums": ms[k] / ms["two_sums"] for k in compared + ("gradient",)}
    row |= {f"{k}_sums_vs_two_sums": v for k, v in agree.items()}
    log(f"{mesh} ({sim.n_vertices} vertices): ms a pass " + ", ".join(f"{k} {v:.4f}" for k, v in ms.items())
        + "; block sums against two_sums' " + ", ".join(f"{k} {v:.1e}" for k, v in agree.items()))
    return row


def main(argv=None) -> int:
    return variant_bench_main("volume_pass", __doc__, MESHES, measure,
                              ["mesh", "n_vertices", "ms_two_sums", "ms_pairs", "ms_rows_carry", "ms_partials",
                               "ms_sliced", "ms_gradient", "pairs_over_two_sums", "rows_carry_over_two_sums",
                               "partials_over_two_sums", "sliced_over_two_sums", "gradient_over_two_sums"],
                              "the volume gather, ms (median of rounds)", argv)


if __name__ == "__main__":
    raise SystemExit(main())
