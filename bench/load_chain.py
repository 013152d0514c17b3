"""Is the Jacobi spring pass bound by a chain of dependent loads, and does the store of each
spring's multiplier inside the loop make that chain as long as the vertex's springs?

The pass at 2.6k vertices takes ~15 us on an H100 (bench.spring_variants) where a copy takes 1.4:
far more than its arithmetic. Each spring reads its entry (other end, spring index), then that
end's position and the spring's data: two dependent loads. If every spring waits for the one
before it, 12 springs are 24 load latencies in a row. A store inside the loop (the multiplier of
a spring the vertex owns) may alias any later load, so the compiler cannot issue the next
spring's loads before it. Variants, each timed as a CUDA graph of back-to-back launches:

  chase_K    K dependent loads per thread (j = next[j]): the latency of one load level
  plain      the pass as bench.spring_variants has it (store inside the loop)
  nostore    plain without the store inside the loop (diagnostic only: each vertex writes the
             sum of its multiplier steps, once, after the loop)
  deferred   the first UNROLL springs unrolled at compile time, the multipliers kept in registers
             and stored after the loop; the same numbers as plain (checked: max |diff|)
  fast_math  plain compiled with fast math (approximate division and square root): is the pass
             bound by its IEEE division / sqrt sequences?
  approx     plain with the GPU's approximate division (wp.div_approx) and square root
             (sqrt.approx), exact on the CPU: fast math for this one term only
  cheap      plain's loads and stores with trivial arithmetic (no sqrt, no division): what is
             left without the arithmetic
  tid2d      plain launched as (blocks, 256) like the solver's fused kernels, whose thread
             index is decomposed with 64-bit integer divisions
  split_K    K threads a vertex (K = 2, 4), each taking every K-th of its springs, their
             corrections added by a tile sum over each vertex's K lanes: a K times shorter
             chain a thread, in another order of additions (max |diff| against plain reported;
             GPU and the CPU's fibers only)
  approx_split_K  split_K with approx's arithmetic (K = 4, 8, 16)

Measured on an H100 (session 7, bench/results/gpu/h100_run7), us a launch at 2.6k / 100k / 1M:
chase_1 1.45 / 1.77 / 4.2, chase_24 5.0 / 16.4 / 174, plain 13.9 / 20.2 / 162, nostore 13.3 /
19.3 / 153, deferred 14.5 / 20.9 / 192. One load level costs ~0.15 us at 2.6k, so the pass's
24 levels are ~3.6 us of its 14, and taking the store out gains 4%: the chain is not what
bounds it. The deferred pass, in the sim, made Jacobi frames slower (0.70 against 0.45 ms at
100k) and was not kept.

Session 8 (H100 and H200 within 3% of each other, bench/results/gpu/h100_run8, h200_run8), us a
launch at 2.6k / 100k (H200): plain 10.2 / 15.2, approx 6.7 / 11.2, fast_math 6.5 / 11.0, cheap
7.2 / 12.1: the IEEE slow paths were the cost, and with approx the pass is bound by its loads
(now solver.approx). H200 only: approx_split_4 4.2 at 2.6k, 4.8 at 10k, 8.7 at 41k (approx 8.9), 15.3 at 100k: the sim's
split pass up to 50k vertices (constraints.project_springs_split).

    python -m bench.load_chain [--device cuda] [--meshes icosphere:4,sphere:100000] [--out DIR]
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import warp as wp

from solver.approx import sqrt_approx

from .common import bench_parser, csr_springs, log, make_sim, metadata, write_json
from .scenes import timing_cfg
from .spring_variants import (graph_time, pass_kernel, plain_pass, plain_spring, plain_springs, plain_vertex,
                              spring_loop)

UNROLL = 12  # springs unrolled (an icosphere vertex has 12: 6 structural, 6 bending)


@wp.kernel(enable_backward=False)
def chase(nxt: wp.array(dtype=int), depth: int, out: wp.array(dtype=int)):
    i = wp.tid()
    j = i
    for _ in range(depth):
        j = nxt[j]
    out[i] = j


@wp.kernel(enable_backward=False)
def nostore_pass(inv_mass: wp.array(dtype=float), offsets: wp.array(dtype=int), other: wp.array(dtype=int),
                 index: wp.array(dtype=int), rest_length: wp.array(dtype=float), scale: wp.array(dtype=float),
                 alpha_t: float, p_in: wp.array(dtype=wp.vec3), lam_in: wp.array(dtype=float),
                 p_out: wp.array(dtype=wp.vec3), lam_out: wp.array(dtype=float)):
    i = wp.tid()
    w_i = inv_mass[i]
    p_i = p_in[i]
    dp = wp.vec3(0.0)
    total = float(0.0)
    for e in range(offsets[i], offsets[i + 1]):
        j = other[e]
        s = index[e]
        lam = lam_in[s]
        dlam, g = plain_spring(p_i, w_i, p_in[j], inv_mass[j], rest_length[s], scale[s], lam, alpha_t)
        dp += g
        total += dlam
    lam_out[i] = total
    p_out[i] = p_i + dp


SpringIds = wp.types.vector(length=UNROLL, dtype=int)
SpringValues = wp.types.vector(length=UNROLL, dtype=float)


@wp.kernel(enable_backward=False)
def deferred_pass(inv_mass: wp.array(dtype=float), offsets: wp.array(dtype=int), other: wp.array(dtype=int),
                  index: wp.array(dtype=int), rest_length: wp.array(dtype=float), scale: wp.array(dtype=float),
                  alpha_t: float, p_in: wp.array(dtype=wp.vec3), lam_in: wp.array(dtype=float),
                  p_out: wp.array(dtype=wp.vec3), lam_out: wp.array(dtype=float)):
    i = wp.tid()
    w_i = inv_mass[i]
    p_i = p_in[i]
    start = offsets[i]
    end = offsets[i + 1]
    dp = wp.vec3(0.0)
    owned = SpringIds()
    value = SpringValues()
    for k in range(wp.static(UNROLL)):  # unrolled: no store between these loads
        e = start + k
        owned[k] = -1
        if e < end:
            j = other[e]
            s = index[e]
            lam = lam_in[s]
            dlam, g = plain_spring(p_i, w_i, p_in[j], inv_mass[j], rest_length[s], scale[s], lam, alpha_t)
            dp += g
            if i < j:
                owned[k] = s
                value[k] = lam + dlam
    # a vertex of more springs: the rest as plain
    dp = plain_springs(i, start + wp.static(UNROLL), end, p_i, w_i, dp, inv_mass, other, index, rest_length, scale,
                       alpha_t, p_in, lam_in, lam_out)
    for k in range(wp.static(UNROLL)):
        if owned[k] >= 0:
            lam_out[owned[k]] = value[k]
    p_out[i] = p_i + dp


@wp.func
def approx_spring(p_i: wp.vec3, w_i: float, p_j: wp.vec3, w_j: float, rest: float, scale: float, lam: float,
                  alpha_t: float):
    """plain_spring with the GPU's approximate square root and divisions (exact on the CPU)."""
    d = p_i - p_j
    length = sqrt_approx(wp.dot(d, d))
    dlam = wp.div_approx(-(length - rest) - alpha_t * lam, wp.min(w_i, w_j) + wp.max(w_i, w_j) + alpha_t) * scale
    return dlam, wp.div_approx(w_i * dlam, length) * d


@wp.func
def cheap_spring(p_i: wp.vec3, w_i: float, p_j: wp.vec3, w_j: float, rest: float, scale: float, lam: float,
                 alpha_t: float):
    """plain_spring's operands with trivial arithmetic (no square root, no division)."""
    dlam = (rest - alpha_t * lam) * scale * w_j
    return dlam, (w_i * dlam) * (p_i - p_j)


approx_pass = pass_kernel(approx_spring)
cheap_pass = pass_kernel(cheap_spring)
# plain, compiled in a module of its own with fast math (a named one: a "unique" module is named by
# its content, so another pass_kernel(plain_spring) would share it, options included)
plain_fast_math = pass_kernel(plain_spring, module=f"{__name__}.fast_math")
plain_fast_math.module.options["fast_math"] = True


@wp.kernel(enable_backward=False)
def plain_2d(inv_mass: wp.array(dtype=float), offsets: wp.array(dtype=int), other: wp.array(dtype=int),
             index: wp.array(dtype=int), rest_length: wp.array(dtype=float), scale: wp.array(dtype=float),
             alpha_t: float, width: int, p_in: wp.array(dtype=wp.vec3), lam_in: wp.array(dtype=float),
             p_out: wp.array(dtype=wp.vec3), lam_out: wp.array(dtype=float)):
    blk, lane = wp.tid()
    i = blk * width + lane
    if i < p_in.shape[0]:
        plain_vertex(inv_mass, offsets, other, index, rest_length, scale, alpha_t, p_in, lam_in, p_out, lam_out, i)


SPLIT_WIDTH = 256  # threads a block of the split passes


def split_pass_kernel(split: int, term=plain_spring):
    """The pass with `split` threads a vertex (see split_K above), each spring by `term`."""
    vertices = SPLIT_WIDTH // split  # a block's vertices
    loop = spring_loop(term, split)

    @wp.kernel(enable_backward=False, module="unique")
    def split_pass(inv_mass: wp.array(dtype=float), offsets: wp.array(dtype=int), other: wp.array(dtype=int),
                   index: wp.array(dtype=int), rest_length: wp.array(dtype=float), scale: wp.array(dtype=float),
                   alpha_t: float, p_in: wp.array(dtype=wp.vec3), lam_in: wp.array(dtype=float),
                   p_out: wp.array(dtype=wp.vec3), lam_out: wp.array(dtype=float)):
        blk, t = wp.tid()
        i = blk * wp.static(vertices) + t // wp.static(split)
        dp = wp.vec3(0.0)
        p_i = wp.vec3(0.0)
        if i < p_in.shape[0]:
            p_i = p_in[i]
            dp = loop(i, offsets[i] + t % wp.static(split), offsets[i + 1], p_i, inv_mass[i], dp, inv_mass, other,
                      index, rest_length, scale, alpha_t, p_in, lam_in, lam_out)
        lanes = wp.tile_zeros(shape=(wp.static(SPLIT_WIDTH),), dtype=wp.vec3, storage="shared")
        lanes[t] = dp
        total = wp.tile_extract(wp.tile_sum(wp.tile_reshape(lanes, shape=(wp.static(vertices), wp.static(split))),
                                            axis=1), t // wp.static(split))
        if i < p_in.shape[0] and t % wp.static(split) == 0:
            p_out[i] = p_i + total

    return split_pass


SPLIT_PASSES = {f"split_{k}": (k, split_pass_kernel(k)) for k in (2, 4)}
SPLIT_PASSES.update({f"approx_split_{k}": (k, split_pass_kernel(k, approx_spring)) for k in (4, 8, 16)})


def measure(mesh: str, device: str) -> dict:
    sim = make_sim(timing_cfg(mesh, "jacobi", "geodesic", device))
    sim.step()
    n = sim.n_vertices
    csr_off, csr_other, csr_index = csr_springs(sim)  # (the sim's own may be sliced)
    l_in, l_out = sim.lam
    p_in, p_out = sim.p
    # the rest shape moved by 0.1 mm noise, so every spring has a correction to make (the checks
    # below compare real numbers, not p + 0)
    rng = np.random.default_rng(0)
    p_in.assign(sim.x.numpy() + rng.normal(0.0, 1e-4, (n, 3)).astype(np.float32))
    alpha_t = 1e-9
    model = [sim.d_inv_mass, csr_off, csr_other, csr_index, sim.d_rest_length,
             sim.d_jacobi_scale, alpha_t]
    rows = {}
    nxt = wp.array(rng.permutation(n).astype(np.int32), dtype=int, device=device)
    hops = wp.zeros(n, dtype=int, device=device)
    for depth in (1, 8, 24):
        rows[f"chase_{depth}"] = graph_time(device, lambda: wp.launch(chase, n, inputs=[nxt, depth], outputs=[hops],
                                                                      device=device))
    outs = {}

    def timed(name, launch):
        """us a launch of `launch`, then one launch into zeroed outputs, kept for the checks."""
        rows[name] = graph_time(device, launch)
        l_out.zero_()
        p_out.zero_()
        launch()
        outs[name] = (p_out.numpy().copy(), l_out.numpy().copy())

    for name, kernel in (("plain", plain_pass), ("nostore", nostore_pass), ("deferred", deferred_pass),
                         ("fast_math", plain_fast_math), ("approx", approx_pass), ("cheap", cheap_pass)):
        timed(name, lambda: wp.launch(kernel, n, inputs=model + [p_in, l_in], outputs=[p_out, l_out], device=device))
    w = 256
    timed("tid2d", lambda: wp.launch(plain_2d, ((n + w - 1) // w, w), block_dim=w, inputs=model + [w, p_in, l_in],
                                     outputs=[p_out, l_out], device=device))
    if not wp.get_device(device).is_cpu or wp.config.enable_cpu_blocks:  # (tile sums over real blocks)
        for name, (k, kernel) in SPLIT_PASSES.items():
            blocks = (n * k + SPLIT_WIDTH - 1) // SPLIT_WIDTH
            timed(name, lambda: wp.launch(kernel, (blocks, SPLIT_WIDTH), block_dim=SPLIT_WIDTH,
                                          inputs=model + [p_in, l_in], outputs=[p_out, l_out], device=device))
    # positions and multipliers against plain's (nostore and cheap compute other things)
    diffs = {name: float(max(np.abs(p - outs["plain"][0]).max(), np.abs(lam - outs["plain"][1]).max()))
             for name, (p, lam) in outs.items() if name not in ("plain", "nostore", "cheap")}
    degree = np.diff(sim.topology.spring_offsets)
    return {"mesh": mesh, "n_vertices": n, "max_springs_per_vertex": int(degree.max()),
            "mean_springs_per_vertex": float(degree.mean()), "us_per_launch": rows, "max_abs_diff_vs_plain": diffs}


def main(argv=None) -> int:
    ap = bench_parser("load_chain", __doc__, device="cuda", meshes="icosphere:4,icosphere:5,sphere:100000,sphere:1000000")
    args = ap.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    results = []
    for mesh in args.meshes.split(","):
        r = measure(mesh, args.device)
        results.append(r)
        log(f"{mesh} N={r['n_vertices']} (springs a vertex: max {r['max_springs_per_vertex']}, mean "
            f"{r['mean_springs_per_vertex']:.1f}): " + ", ".join(f"{k} {v:.4g}" for k, v in r["us_per_launch"].items())
            + " us/launch; max |diff| from plain: " + ", ".join(f"{k} {v:.2g}" for k, v in r["max_abs_diff_vs_plain"].items()))
    write_json(Path(args.out), f"load_chain_{args.device.split(':')[0]}", metadata(args.device, False),
               {"results": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
