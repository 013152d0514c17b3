"""Why is a Jacobi spring pass latency-bound? Times variants of the pass on one mesh, each as a
CUDA graph of back-to-back launches (so launch gaps are what a frame's graph sees):

  copy            p_out[i] = p_in[i]: the floor of one launch over N vertices
  real            constraints.project_springs_fused, no volume step pending, in the sim's own spring
                  layout (SELL-32 slices on a GPU above 50k vertices since session 28; plain and
                  the rest read CSR rows, as the figures below did) (what a frame runs
                  from 20k vertices on; below, the predicted form, solver.predicted_volume_max_vertices)
  real+volume     the same with a volume step pending (reads grad V of each neighbour)
  plain           the same arithmetic in a bare 1-D kernel (no Body / tile / multiplier prologue)
  plain_block64   plain in blocks of 64 threads (spread over more multiprocessors)
  per_spring+gather  one thread per spring writing each end's correction to its CSR slot, then
                  each vertex adding its contiguous slots (2 launches a pass, deterministic)
  packed          plain, with each CSR entry's (other, spring, rest, scale) in one 16-byte record
                  and each position with its inverse mass in one vec4 (2 dependent loads a spring)
  unroll4         packed, four springs at a time with every load issued before its first use
  packed+sums     packed, each block first folding 2 rows of per-block partials (a volume
                  step's sums formed without a separate condense launch)

Measured on an H100 (session 4, bench/results/gpu/h100_run4b; unroll4 not yet then): copy 1.4 us,
real 16.7 / 21.5 / 169 us at 2.6k / 100k / 1M, plain 14.6 / 19.9 / 160, packed 13.3 / 20.7 / 215,
condense 2.1 us: the pass is latency-bound below 100k. Four-at-a-time in the real kernel was
slower on an H200 (a frame at 100k: 0.63 against 0.50 ms) and was taken out.

    python -m bench.spring_variants --device cuda [--meshes icosphere:4,sphere:100000,sphere:1000000]
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import warp as wp

from solver.reduce import sum_partials

from .common import (bench_parser, csr_springs, init_cuda_only, log, make_sim, metadata, print_table, write_csv,
                     write_json)
from .scenes import timing_cfg


@wp.struct
class Entry:
    other: int
    spring: int
    rest: float
    scale: float


@wp.kernel
def copy_pass(p_in: wp.array(dtype=wp.vec3), p_out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    p_out[i] = p_in[i]


@wp.func
def plain_spring(p_i: wp.vec3, w_i: float, p_j: wp.vec3, w_j: float, rest: float, scale: float, lam: float,
                 alpha_t: float):
    """Vertex i's end of one spring in the plain pass: (dlambda, the correction of p_i)."""
    d = p_i - p_j
    length = wp.length(d)
    dlam = (-(length - rest) - alpha_t * lam) / (wp.min(w_i, w_j) + wp.max(w_i, w_j) + alpha_t) * scale
    return dlam, (w_i * dlam / length) * d


def spring_loop(term, step: int = 1):
    """The plain pass's loop over vertex i's CSR entries begin, begin + step, ... < end, with
    `term` (a wp.func with plain_spring's signature) for one spring's end: dp plus the
    corrections, added in entry order; stores the multipliers of the springs vertex i owns (the
    lower-numbered end). `step` > 1: one of a vertex's `step` lanes (bench.load_chain's split_K)."""

    @wp.func
    def loop(i: int, begin: int, end: int, p_i: wp.vec3, w_i: float, dp: wp.vec3, inv_mass: wp.array(dtype=float),
             other: wp.array(dtype=int), index: wp.array(dtype=int), rest_length: wp.array(dtype=float),
             scale: wp.array(dtype=float), alpha_t: float, p_in: wp.array(dtype=wp.vec3),
             lam_in: wp.array(dtype=float), lam_out: wp.array(dtype=float)):
        acc = dp
        for e in range(begin, end, wp.static(step)):
            j = other[e]
            s = index[e]
            lam = lam_in[s]
            dlam, g = term(p_i, w_i, p_in[j], inv_mass[j], rest_length[s], scale[s], lam, alpha_t)
            acc += g
            if i < j:
                lam_out[s] = lam + dlam
        return acc

    return loop


def vertex_pass(term):
    """One vertex's plain pass with `term` for each spring (p_out[i] = p_in[i] + its corrections)."""
    loop = spring_loop(term)

    @wp.func
    def vertex(inv_mass: wp.array(dtype=float), offsets: wp.array(dtype=int), other: wp.array(dtype=int),
               index: wp.array(dtype=int), rest_length: wp.array(dtype=float), scale: wp.array(dtype=float),
               alpha_t: float, p_in: wp.array(dtype=wp.vec3), lam_in: wp.array(dtype=float),
               p_out: wp.array(dtype=wp.vec3), lam_out: wp.array(dtype=float), i: int):
        p_i = p_in[i]
        p_out[i] = p_i + loop(i, offsets[i], offsets[i + 1], p_i, inv_mass[i], wp.vec3(0.0), inv_mass, other, index,
                              rest_length, scale, alpha_t, p_in, lam_in, lam_out)

    return vertex


def pass_kernel(term, module: str = "unique"):
    """The plain pass as a 1-D kernel with `term` for each spring."""
    vertex = vertex_pass(term)

    @wp.kernel(module=module)
    def spring_pass(inv_mass: wp.array(dtype=float), offsets: wp.array(dtype=int), other: wp.array(dtype=int),
                    index: wp.array(dtype=int), rest_length: wp.array(dtype=float), scale: wp.array(dtype=float),
                    alpha_t: float, p_in: wp.array(dtype=wp.vec3), lam_in: wp.array(dtype=float),
                    p_out: wp.array(dtype=wp.vec3), lam_out: wp.array(dtype=float)):
        vertex(inv_mass, offsets, other, index, rest_length, scale, alpha_t, p_in, lam_in, p_out, lam_out, wp.tid())

    return spring_pass


plain_springs = spring_loop(plain_spring)
plain_vertex = vertex_pass(plain_spring)
plain_pass = pass_kernel(plain_spring, module=__name__)


@wp.kernel
def per_spring_pass(inv_mass: wp.array(dtype=float), springs: wp.array(dtype=wp.vec2i),
                    rest_length: wp.array(dtype=float), scale: wp.array(dtype=float),
                    slot: wp.array(dtype=wp.vec2i),  # each end's CSR entry
                    alpha_t: float, p_in: wp.array(dtype=wp.vec3), lam_in: wp.array(dtype=float),
                    corr: wp.array(dtype=wp.vec3), lam_out: wp.array(dtype=float)):
    """Newton's structure without its atomics: one thread per spring writes each end's correction
    into that end's CSR slot (the same numbers as plain_pass: the operands are symmetric)."""
    s = wp.tid()
    ab = springs[s]
    w_a = inv_mass[ab[0]]
    w_b = inv_mass[ab[1]]
    d = p_in[ab[0]] - p_in[ab[1]]
    length = wp.length(d)
    lam = lam_in[s]
    dlam = (-(length - rest_length[s]) - alpha_t * lam) / (wp.min(w_a, w_b) + wp.max(w_a, w_b) + alpha_t) * scale[s]
    sl = slot[s]
    corr[sl[0]] = (w_a * dlam / length) * d
    corr[sl[1]] = (w_b * dlam / length) * (-d)
    lam_out[s] = lam + dlam


@wp.kernel
def gather_pass(offsets: wp.array(dtype=int), corr: wp.array(dtype=wp.vec3), p_in: wp.array(dtype=wp.vec3),
                p_out: wp.array(dtype=wp.vec3)):
    """Each vertex adds its contiguous CSR slots in order (deterministic)."""
    i = wp.tid()
    dp = wp.vec3(0.0)
    for e in range(offsets[i], offsets[i + 1]):
        dp += corr[e]
    p_out[i] = p_in[i] + dp


@wp.func
def packed_body(i: int, offsets: wp.array(dtype=int), entries: wp.array(dtype=Entry), alpha_t: float,
                p4: wp.array(dtype=wp.vec4), lam_in: wp.array(dtype=float), p_out: wp.array(dtype=wp.vec4),
                lam_out: wp.array(dtype=float), shift: float):
    q_i = p4[i]
    p_i = wp.vec3(q_i[0], q_i[1], q_i[2])
    w_i = q_i[3]
    dp = wp.vec3(0.0)
    for e in range(offsets[i], offsets[i + 1]):
        en = entries[e]
        q_j = p4[en.other]
        w_j = q_j[3]
        d = p_i - wp.vec3(q_j[0], q_j[1], q_j[2])
        length = wp.length(d)
        lam = lam_in[en.spring]
        dlam = (-(length - en.rest) - alpha_t * lam) / (wp.min(w_i, w_j) + wp.max(w_i, w_j) + alpha_t) * en.scale
        dp += (w_i * dlam / length) * d
        if i < en.other:
            lam_out[en.spring] = lam + dlam
    p_i = p_i + dp * (1.0 + shift)
    p_out[i] = wp.vec4(p_i[0], p_i[1], p_i[2], w_i)


@wp.func
def spring_term(p_i: wp.vec3, w_i: float, q_j: wp.vec4, en: Entry, lam: float, alpha_t: float):
    w_j = q_j[3]
    d = p_i - wp.vec3(q_j[0], q_j[1], q_j[2])
    length = wp.length(d)
    dlam = (-(length - en.rest) - alpha_t * lam) / (wp.min(w_i, w_j) + wp.max(w_i, w_j) + alpha_t) * en.scale
    return dlam, (w_i * dlam / length) * d


@wp.kernel
def unroll4_pass(offsets: wp.array(dtype=int), entries: wp.array(dtype=Entry), alpha_t: float,
                 p4: wp.array(dtype=wp.vec4), lam_in: wp.array(dtype=float),
                 p_out: wp.array(dtype=wp.vec4), lam_out: wp.array(dtype=float)):
    """packed, four springs at a time: their loads are all issued before any result is used."""
    i = wp.tid()
    q_i = p4[i]
    p_i = wp.vec3(q_i[0], q_i[1], q_i[2])
    w_i = q_i[3]
    dp = wp.vec3(0.0)
    e = offsets[i]
    end = offsets[i + 1]
    last = end - 1
    while e < end:
        ea = entries[e]
        eb = entries[wp.min(e + 1, last)]
        ec = entries[wp.min(e + 2, last)]
        ed = entries[wp.min(e + 3, last)]
        qa = p4[ea.other]
        qb = p4[eb.other]
        qc = p4[ec.other]
        qd = p4[ed.other]
        la = lam_in[ea.spring]
        lb = lam_in[eb.spring]
        lc = lam_in[ec.spring]
        ld = lam_in[ed.spring]
        da, ga = spring_term(p_i, w_i, qa, ea, la, alpha_t)
        db, gb = spring_term(p_i, w_i, qb, eb, lb, alpha_t)
        dc, gc = spring_term(p_i, w_i, qc, ec, lc, alpha_t)
        dd, gd = spring_term(p_i, w_i, qd, ed, ld, alpha_t)
        dp += ga
        if i < ea.other:
            lam_out[ea.spring] = la + da
        if e + 1 < end:
            dp += gb
            if i < eb.other:
                lam_out[eb.spring] = lb + db
        if e + 2 < end:
            dp += gc
            if i < ec.other:
                lam_out[ec.spring] = lc + dc
        if e + 3 < end:
            dp += gd
            if i < ed.other:
                lam_out[ed.spring] = ld + dd
        e += 4
    p_i = p_i + dp
    p_out[i] = wp.vec4(p_i[0], p_i[1], p_i[2], w_i)


@wp.kernel
def packed_pass(offsets: wp.array(dtype=int), entries: wp.array(dtype=Entry), alpha_t: float,
                p4: wp.array(dtype=wp.vec4), lam_in: wp.array(dtype=float),
                p_out: wp.array(dtype=wp.vec4), lam_out: wp.array(dtype=float)):
    packed_body(wp.tid(), offsets, entries, alpha_t, p4, lam_in, p_out, lam_out, 0.0)


@wp.kernel
def packed_sums_pass(offsets: wp.array(dtype=int), entries: wp.array(dtype=Entry), alpha_t: float,
                     p4: wp.array(dtype=wp.vec4), lam_in: wp.array(dtype=float), partials: wp.array2d(dtype=wp.float64),
                     count: int, width: int, p_out: wp.array(dtype=wp.vec4), lam_out: wp.array(dtype=float)):
    blk, lane = wp.tid()
    s0 = sum_partials(partials, 0, count, lane, width)
    s1 = sum_partials(partials, 1, count, lane, width)
    i = blk * width + lane
    if i < p4.shape[0]:
        packed_body(i, offsets, entries, alpha_t, p4, lam_in, p_out, lam_out, float(s0 * s1) * 0.0)


def graph_replayer(device, launch, reps: int):
    """A function running `reps` launches of `launch` once: the replay of a CUDA graph captured of
    them, or on the CPU (no graphs) a loop of them. `launch` runs once first, outside any capture
    (its module loads)."""
    launch()
    wp.synchronize_device(device)
    if wp.get_device(device).is_cpu:
        def run():
            for _ in range(reps):
                launch()
        return run
    with wp.ScopedCapture(device=device) as cap:
        for _ in range(reps):
            launch()
    graph = cap.graph

    def run():
        wp.capture_launch(graph)
    return run


def replay_timer(device, launch, reps: int):
    """A function giving ms a launch of `launch`, each call timing one run of `reps` launches (a
    CUDA graph's replay, or a loop on the CPU: graph_replayer), so variants can alternate round by
    round (alternating_medians)."""
    import time

    run = graph_replayer(device, launch, reps)
    run()
    wp.synchronize_device(device)

    def once() -> float:
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        run()
        wp.synchronize_device(device)
        return 1e3 * (time.perf_counter() - t0) / reps
    return once


def alternating_medians(launchers: dict, device, rounds: int, reps: int, best_of: int = 1) -> dict:
    """{variant: median ms a launch} of `launchers` ({variant: fn launching it once}), timed by
    replay_timer in `rounds` rounds that take every variant in turn (the best of `best_of` runs a
    round), so a drift of the host or the card falls on all of them."""
    import numpy as np

    timers = {k: replay_timer(device, f, reps) for k, f in launchers.items()}
    times = {k: [] for k in launchers}
    for _ in range(rounds):
        for k, t in timers.items():
            times[k].append(min(t() for _ in range(best_of)))
    return {k: float(np.median(v)) for k, v in times.items()}


def variant_bench_main(name: str, doc: str, meshes: str, measure, columns: list, title: str, argv=None) -> int:
    """The command line of a bench that times one pass's variants a mesh (bench.force_pass,
    bench.volume_pass): --device (cuda), --meshes, --rounds (8), --out; rows = measure(mesh,
    device, rounds), printed as `columns` under `title` and written to <name>_<device>.csv/.json."""
    ap = bench_parser(name, doc, device="cuda", meshes=meshes)
    ap.add_argument("--rounds", type=int, default=8)
    a = ap.parse_args(argv)
    wp.init()
    rows = [measure(m, a.device, a.rounds) for m in a.meshes.split(",")]
    print_table(rows, columns, title)
    tag = a.device.split(":")[0]
    meta = metadata(a.device, False)
    write_csv(Path(a.out), f"{name}_{tag}", meta, rows)
    write_json(Path(a.out), f"{name}_{tag}", meta, {"rows": rows})
    return 0


def graph_time(device, launch, reps: int = 50, replays: int = 20) -> float:
    """us per launch of `launch` inside a captured graph of `reps` launches, replayed `replays`
    times after one warm-up replay (on the CPU, for checking a script here: one loop of `reps`)."""
    run = graph_replayer(device, launch, reps)
    if wp.get_device(device).is_cpu:
        replays = 1
    else:
        run()
        wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(replays):
        run()
    wp.synchronize_device(device)
    return 1e6 * (time.perf_counter() - t0) / (reps * replays)


def measure(mesh: str, device: str) -> dict:
    from solver import reduce as red
    from solver.types import VOLUME_COLUMNS

    sim = make_sim(timing_cfg(mesh, "jacobi", "geodesic", device))
    sim.step()
    topo, n = sim.topology, sim.n_vertices
    csr_off, csr_other, csr_index = csr_springs(sim)  # (the sim's own may be sliced)
    rest = sim.d_rest_length.numpy()
    scale = sim.d_jacobi_scale.numpy()
    ent = np.zeros(len(topo.spring_other), dtype=Entry.numpy_dtype())
    ent["other"] = topo.spring_other
    ent["spring"] = topo.spring_index
    ent["rest"] = rest[topo.spring_index]
    ent["scale"] = scale[topo.spring_index]
    entries = wp.array(ent, dtype=Entry, device=device)
    x = sim.x.numpy()
    p4 = wp.array(np.concatenate([x, sim.d_inv_mass.numpy()[:, None]], axis=1), dtype=wp.vec4, device=device)
    p4_out = wp.zeros_like(p4)
    l_in, l_out = sim.lam
    p_in, p_out = sim.p
    wp.copy(p_in, sim.x)
    alpha_t = 1e-9
    w, blocks = sim.width, sim.blocks
    inv_h2 = 3600.0
    rows = {}
    rows["copy"] = graph_time(device, lambda: wp.launch(copy_pass, n, inputs=[p_in], outputs=[p_out], device=device))
    rows["real"] = graph_time(device, lambda: sim._jacobi_pass(inv_h2, p_in, p_out, l_in, l_out, False,
                                                                sim.volume_partials, 0, 0))
    sim._volume_partials(p_in)
    rows["real+volume"] = graph_time(device, lambda: sim._jacobi_pass(inv_h2, p_in, p_out, l_in, l_out, False,
                                                                       sim.volume_sums2, 1, 0))
    rows["plain"] = graph_time(device, lambda: wp.launch(
        plain_pass, n, inputs=[sim.d_inv_mass, csr_off, csr_other, csr_index,
                               sim.d_rest_length, sim.d_jacobi_scale, alpha_t, p_in, l_in],
        outputs=[p_out, l_out], device=device))
    # per spring, then a contiguous gather: two launches a pass, no dependent index loads
    e_of = np.empty((len(topo.springs), 2), dtype=np.int32)
    ends = topo.springs[topo.spring_index]  # (2S, 2) the spring of each CSR entry
    owner = np.repeat(np.arange(n), np.diff(topo.spring_offsets))
    is_a = ends[:, 0] == owner
    e_of[topo.spring_index[is_a], 0] = np.nonzero(is_a)[0]
    e_of[topo.spring_index[~is_a], 1] = np.nonzero(~is_a)[0]
    slot = wp.array(e_of, dtype=wp.vec2i, device=device)
    corr = wp.zeros(len(topo.spring_other), dtype=wp.vec3, device=device)

    def two_pass(out):
        wp.launch(per_spring_pass, len(topo.springs), inputs=[sim.d_inv_mass, sim.d_springs, sim.d_rest_length,
                                                            sim.d_jacobi_scale, slot, alpha_t, p_in, l_in],
                  outputs=[corr, l_out], device=device)
        wp.launch(gather_pass, n, inputs=[csr_off, corr, p_in], outputs=[out], device=device)

    rows["per_spring+gather"] = graph_time(device, lambda: two_pass(p_out))  # us per pass (both launches)
    ref3 = wp.zeros_like(p_out)
    wp.launch(plain_pass, n, inputs=[sim.d_inv_mass, csr_off, csr_other, csr_index,
                                     sim.d_rest_length, sim.d_jacobi_scale, alpha_t, p_in, l_in],
              outputs=[ref3, l_out], device=device)
    two_pass(p_out)
    rows["per_spring_max_abs_diff_vs_plain"] = float(np.abs(ref3.numpy() - p_out.numpy()).max())
    # the same kernel in blocks of 64 (2.6k vertices: 41 multiprocessors instead of 11, if the
    # pass is bound by each multiprocessor's uncoalesced gathers rather than by latency)
    rows["plain_block64"] = graph_time(device, lambda: wp.launch(
        plain_pass, n, inputs=[sim.d_inv_mass, csr_off, csr_other, csr_index,
                               sim.d_rest_length, sim.d_jacobi_scale, alpha_t, p_in, l_in],
        outputs=[p_out, l_out], device=device, block_dim=64))
    rows["packed"] = graph_time(device, lambda: wp.launch(
        packed_pass, n, inputs=[csr_off, entries, alpha_t, p4, l_in], outputs=[p4_out, l_out],
        device=device))
    rows["unroll4"] = graph_time(device, lambda: wp.launch(
        unroll4_pass, n, inputs=[csr_off, entries, alpha_t, p4, l_in], outputs=[p4_out, l_out],
        device=device))
    ref = wp.zeros_like(p4)
    wp.launch(packed_pass, n, inputs=[csr_off, entries, alpha_t, p4, l_in], outputs=[ref, l_out], device=device)
    wp.launch(unroll4_pass, n, inputs=[csr_off, entries, alpha_t, p4, l_in], outputs=[p4_out, l_out],
              device=device)
    rows["unroll4_max_abs_diff_vs_packed"] = float(np.abs(ref.numpy() - p4_out.numpy()).max())
    parts = wp.zeros((VOLUME_COLUMNS, blocks), dtype=wp.float64, device=device)
    rows["packed+sums"] = graph_time(device, lambda: wp.launch(
        packed_sums_pass, (blocks, w), block_dim=w,
        inputs=[csr_off, entries, alpha_t, p4, l_in, parts, blocks, w], outputs=[p4_out, l_out],
        device=device))
    red_out = wp.zeros((VOLUME_COLUMNS, 1), dtype=wp.float64, device=device)
    rows["condense"] = graph_time(device, lambda: wp.launch(
        red.condense, (VOLUME_COLUMNS, w), block_dim=w, inputs=[parts, blocks, w], outputs=[red_out], device=device))
    return {"mesh": mesh, "n_vertices": n, "us_per_launch": rows}


def main(argv=None) -> int:
    ap = bench_parser("spring_variants", __doc__, device="cuda", meshes="icosphere:4,sphere:100000,sphere:1000000")
    args = ap.parse_args(argv)
    if not init_cuda_only(args.device, "spring_variants", "graphs"):
        return 1
    results = []
    for mesh in args.meshes.split(","):
        r = measure(mesh, args.device)
        results.append(r)
        log(f"{mesh} N={r['n_vertices']}: " + ", ".join(f"{k} {v:.2f}" for k, v in r["us_per_launch"].items())
            + " us/launch")
    write_json(Path(args.out), f"spring_variants_{args.device.split(':')[0]}", metadata(args.device, False),
               {"results": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
