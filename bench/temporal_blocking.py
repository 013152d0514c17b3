"""Temporal blocking probe: k Jacobi spring iterations a launch on a patch held in shared memory,
against one global Jacobi pass a launch, on the same springs (structural + bending).

Why (the README's targets table; docs/PERFORMANCE_HISTORY.md, "What the large-mesh targets would
take"): at 655k-1M vertices the Jacobi frame runs at the access-count memory limit, and the
1.5 ms (1M) and 0.15 ms (100k) targets sit at the compulsory-traffic limit, below one pass over
the data an iteration. A block that holds its patch (B vertices, consecutive in Morton order) and
the patch's halo (the other ends of its springs) in shared memory can take k iterations for one
read of the positions and one write.
The iteration changes: for the k inner iterations a halo vertex keeps its value from the
launch's start (block Jacobi), so the probe reports the residual after the same number of
iterations beside the time. k = 1 is the global pass (tested: bit for bit). Variant `tiled+csr`
also holds the patch's springs (patch-local other ends and rest lengths) in shared memory, where
they fit in 48 KB with the positions (patches up to 256 vertices), so the inner iterations read
no global memory at all; `tiled` reads them from global memory each inner iteration (what the
L1 cache holds of them after the first is for the GPU to show).

Patch 0 puts a whole small mesh in one block (up to 1024 threads, several vertices each; the
device's opt-in shared memory, 227 KB on an H100, holds ~9k vertices' two position tiles): no
halo, so k = 10 is plain Jacobi in one launch. This is the 0.05 ms target's question at 2.6k
vertices (README): how much of ten dependent spring launches does one launch with ten block
barriers save?

--grid: k global iterations (no patches, no halo) in one launch of one block a multiprocessor,
a grid-wide barrier between them, against one launch an iteration: the same bits, so only the
time differs; what a grid barrier costs against a launch boundary in a CUDA graph.

PBD (every compliance 0): no multipliers, so a spring seen by two patches shares no state; equal
masses; the solver's Jacobi over-relaxation (corrections averaged over a vertex's springs, x1.5).
Not the solver: no volume, forces or rotation (what `bench.spring_variants` is to the spring pass).

    python -m bench.temporal_blocking [--device cuda] [--meshes sphere:100000,sphere:1000000]
        [--k 1,2,5,10] [--iterations 10] [--patch 128,256,0] [--grid] [--out bench/results]
"""
from __future__ import annotations

import numpy as np
import warp as wp

from solver.mesh import shell_springs

from .common import bench_parser, log

B = 256  # vertices (= threads) a patch, unless a Problem is given another
MAX_THREADS = 1024  # a block's threads at most: a larger patch gives each thread several vertices
RELAXATION = 1.5
SHARED_KB = 48  # a block's static shared memory without an opt-in
HALO_ROUND, ENTRIES_ROUND = 128, 256  # tile sizes round up to these (fewer kernels to compile across meshes)


def sphere_mesh(spec: str) -> tuple[np.ndarray, np.ndarray]:
    from solver.mesh import fibonacci_sphere, icosphere

    kind, _, arg = spec.partition(":")
    v, f = icosphere(int(arg)) if kind == "icosphere" else fibonacci_sphere(int(arg))
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)


def morton_order(v: np.ndarray) -> np.ndarray:
    """Vertex order along a Z curve (10 bits an axis): consecutive vertices are near in space,
    so a run of B of them is a compact patch with a short halo."""
    q = ((v - v.min(0)) / max(np.ptp(v, axis=0).max(), 1e-30) * 1023).astype(np.uint64)

    def spread(x):
        x = (x | (x << np.uint64(16))) & np.uint64(0x030000FF)
        x = (x | (x << np.uint64(8))) & np.uint64(0x0300F00F)
        x = (x | (x << np.uint64(4))) & np.uint64(0x030C30C3)
        return (x | (x << np.uint64(2))) & np.uint64(0x09249249)

    return np.argsort(spread(q[:, 0]) | (spread(q[:, 1]) << np.uint64(1)) | (spread(q[:, 2]) << np.uint64(2)),
                      kind="stable")


def morton_renumbered(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh with its vertices in Morton order (faces renumbered to match)."""
    order = morton_order(v)
    new = np.empty_like(order)
    new[order] = np.arange(len(order))
    return v[order], new[f]


def outside_share(v: np.ndarray, f: np.ndarray, patch_size: int = B) -> float:
    """Share of the CSR entries (each spring twice) whose other end lies outside the entry's patch
    of `patch_size` consecutive vertices: the halo a blocked pass reads frozen, in this numbering."""
    s, _ = shell_springs(f)
    ends = np.concatenate([s, s[:, ::-1]])
    return float(np.mean(ends[:, 0] // patch_size != ends[:, 1] // patch_size))


def numbering_shares(spec: str, patch_size: int = B) -> dict:
    """outside_share in the solver's own numbering (solver.mesh: reverse Cuthill-McKee for large
    icospheres, the spiral for Fibonacci spheres) and in Morton order (what the probe uses)."""
    v, f = sphere_mesh(spec)
    return {"mesh": spec, "vertices": len(v), "patch": patch_size, "solver_numbering": outside_share(v, f, patch_size),
            "morton": outside_share(*morton_renumbered(v, f), patch_size)}


class Problem:
    """A sphere renumbered in Morton order, its springs' CSR (global and patch-local indices) and
    each patch's halo. Positions start perturbed from the rest shape (a strained state)."""

    def __init__(self, spec: str, seed: int = 1, patch_size: int = B):
        """patch_size 0: one patch, the whole mesh (no halo)."""
        v, f = sphere_mesh(spec)
        B = self.patch_size = patch_size or len(v)
        self.threads = min(B, MAX_THREADS)
        v, f = morton_renumbered(v, f)
        s, _ = shell_springs(f)  # the solver's structural + bending springs
        n = len(v)
        self.n, self.n_springs = n, len(s)
        ends = np.concatenate([s, s[:, ::-1]])
        ends = ends[np.lexsort((ends[:, 1], ends[:, 0]))]
        self.offsets = np.searchsorted(ends[:, 0], np.arange(n + 1)).astype(np.int32)
        self.other = ends[:, 1].astype(np.int32)
        self.rest = np.linalg.norm(v[ends[:, 0]] - v[ends[:, 1]], axis=1).astype(np.float32)
        # patches: vertices [b B, (b+1) B); the halo = the other ends outside the patch
        patch = ends[:, 0] // B
        outside = ends[:, 1] // B != patch
        halo_pairs = np.unique(np.stack([patch[outside], ends[outside, 1]], 1), axis=0)
        self.n_patches = (n + B - 1) // B
        counts = np.bincount(halo_pairs[:, 0], minlength=self.n_patches)
        self.halo_offsets = np.r_[0, np.cumsum(counts)].astype(np.int32)
        self.halo = halo_pairs[:, 1].astype(np.int32)
        # the tiles' sizes, rounded up so that meshes of similar patches share compiled kernels
        self.halo_max = -(-int(counts.max()) // HALO_ROUND) * HALO_ROUND
        first = np.minimum(np.arange(self.n_patches + 1) * B, n)
        self.entries_max = -(-int(np.diff(self.offsets[first]).max()) // ENTRIES_ROUND) * ENTRIES_ROUND
        # patch-local index of each CSR entry's other end: owned j -> j - b B, halo j -> B + its rank
        local = ends[:, 1] - patch * B
        rank = np.searchsorted(halo_pairs[:, 0] * n + halo_pairs[:, 1], patch[outside] * n + ends[outside, 1])
        local[outside] = B + rank - self.halo_offsets[patch[outside]]
        self.local = local.astype(np.int32)
        # start: each vertex moved by ~0.2 of the mean edge (a strain of the same size at any resolution)
        edge = float(np.mean(self.rest))  # (structural and bending lengths together)
        rng = np.random.default_rng(seed)
        self.start = (v + rng.normal(0.0, 0.2 * edge / np.sqrt(3.0), (n, 3))).astype(np.float32)

    def strain(self, p: np.ndarray) -> tuple[float, float]:
        """Max and RMS |L - L0| / L0 over the CSR entries (each spring twice)."""
        src = np.repeat(np.arange(self.n), np.diff(self.offsets))
        r = np.abs(np.linalg.norm(p[src] - p[self.other], axis=1) / self.rest - 1.0)
        return float(r.max()), float(np.sqrt(np.mean(r * r)))


@wp.func
def spring_step(pi: wp.vec3, pj: wp.vec3, rest: float):
    """Half of a PBD distance correction (equal masses) for the vertex at pi."""
    d = pi - pj
    length = wp.length(d)
    if length > 1.0e-12:
        return -0.5 * (length - rest) / length * d
    return wp.vec3(0.0)


@wp.func
def jacobi_vertex(offsets: wp.array(dtype=int), other: wp.array(dtype=int), rest: wp.array(dtype=float),
                  relaxation: float, p_in: wp.array(dtype=wp.vec3), i: int):
    """Vertex i after one Jacobi iteration (its springs' corrections averaged, over-relaxed)."""
    pi = p_in[i]
    acc = wp.vec3(0.0)
    for s in range(offsets[i], offsets[i + 1]):
        acc = acc + spring_step(pi, p_in[other[s]], rest[s])
    count = offsets[i + 1] - offsets[i]
    if count > 0:
        pi = pi + (relaxation / float(count)) * acc
    return pi


@wp.kernel
def jacobi_pass(offsets: wp.array(dtype=int), other: wp.array(dtype=int), rest: wp.array(dtype=float),
                relaxation: float, p_in: wp.array(dtype=wp.vec3), p_out: wp.array(dtype=wp.vec3)):
    """One global Jacobi iteration, one thread a vertex."""
    i = wp.tid()
    p_out[i] = jacobi_vertex(offsets, other, rest, relaxation, p_in, i)


# A grid-wide barrier, which Warp has not got (docs/PERFORMANCE_HISTORY.md, "What the large-mesh
# targets would take", on 2.6k):
# every block's thread 0 fences its block's writes, counts itself in at sync[0] and spins on
# the generation sync[1], which the last block to arrive bumps (CUDA cooperative groups' grid
# sync does the same). It is only safe while every block of the launch is resident at once
# (Runner.grid launches at most one block a multiprocessor). A block that waits ~2 s (2^32
# cycles) marks sync[2] and goes on, so a launch that cannot be co-resident returns (wrong,
# and reported) instead of hanging the device. On the CPU the blocks run one after another, so
# only one block is allowed there: its fibers' barrier.
@wp.func_native("""
#if defined(__CUDA_ARCH__)
__syncthreads();
if (threadIdx.x == 0) {
    volatile unsigned int* s = (volatile unsigned int*)sync.data;
    unsigned int gen = s[1];
    __threadfence();
    if (atomicAdd((unsigned int*)&s[0], 1u) == (unsigned int)(blocks - 1)) {
        atomicExch((unsigned int*)&s[0], 0u);
        __threadfence();
        atomicAdd((unsigned int*)&s[1], 1u);
    } else {
        long long t0 = clock64();
        while (s[1] == gen && s[2] == 0u) {
            if (clock64() - t0 > 4294967296LL) atomicExch((unsigned int*)&s[2], 1u);
        }
    }
    __threadfence();
}
__syncthreads();
#else
WP_TILE_SYNC();
#endif
""")
def grid_barrier(sync: wp.array(dtype=wp.int32), blocks: int):
    """All threads of all `blocks` blocks meet here; writes before it are seen by every block after it."""
    ...


@wp.kernel
def grid_jacobi(offsets: wp.array(dtype=int), other: wp.array(dtype=int), rest: wp.array(dtype=float),
                relaxation: float, n: int, k: int, threads: int, blocks: int, sync: wp.array(dtype=wp.int32),
                p_a: wp.array(dtype=wp.vec3), p_b: wp.array(dtype=wp.vec3)):
    """k global Jacobi iterations in one launch of `blocks` blocks of `threads`, a grid barrier
    between them: iteration it reads p_a and writes p_b when it is even, the other way when odd
    (so the result is in p_b for odd k, in p_a for even k)."""
    block, lane = wp.tid()
    for it in range(k):
        if it > 0:
            grid_barrier(sync, blocks)
        for i in range(block * threads + lane, n, blocks * threads):
            if it % 2 == 0:
                p_b[i] = jacobi_vertex(offsets, other, rest, relaxation, p_a, i)
            else:
                p_a[i] = jacobi_vertex(offsets, other, rest, relaxation, p_b, i)


_TILED = {}


def tiled_kernel(B: int, halo_max: int, entries_max: int, threads: int):
    """k Jacobi iterations on a patch of B vertices and its halo in shared memory (two tiles,
    read one, write the other); the halo's entries are loaded into both and never written.
    k is a launch argument, so the compiler does not unroll its loop: one kernel serves every k,
    and a block of 1024 threads keeps its registers (offline SASS for sm_90: 60-63 registers at
    patches of 128 and 256, 84 with the springs in shared memory, 56 for a whole 2.6k mesh at
    1024 threads; no spills; unrolled, that one spilled 92-272 B).
    entries_max > 0: the patch's springs (patch-local other ends, rest lengths; at most that many
    CSR entries) are loaded into shared memory too, so the inner iterations read nothing else.
    threads: the block's threads (B, or MAX_THREADS for a larger patch); a patch larger than a block (a whole small mesh
    in one block: no halo, so k iterations a launch are plain Jacobi) gives each thread
    per_lane = ceil(B / threads) of its vertices (a launch argument too, for the same reason)."""
    key = (B, halo_max, entries_max, threads)
    if key in _TILED:
        return _TILED[key]
    slots = B + halo_max
    row_slots = B + 1
    rounds = -(-halo_max // threads)
    csr_shared = entries_max > 0
    csr_slots = max(entries_max, 1)
    csr_rounds = -(-entries_max // threads)

    # its own module (a new variant compiles alone); launch bounds (threads, 1 block): a block of
    # 1024 threads must fit its registers (at most 64 a thread), which the compiler only ensures
    # when told, and with "1 block" it does not spill smaller blocks to raise their occupancy
    @wp.kernel(module="unique", launch_bounds=(threads, 1))
    def temporal_blocked(offsets: wp.array(dtype=int), local: wp.array(dtype=int), rest: wp.array(dtype=float),
                         halo_offsets: wp.array(dtype=int), halo: wp.array(dtype=int), relaxation: float,
                         n: int, k: int, per_lane: int, p_in: wp.array(dtype=wp.vec3),
                         p_out: wp.array(dtype=wp.vec3)):
        patch, lane = wp.tid()
        a = wp.tile_zeros(shape=slots, dtype=wp.vec3, storage="shared")
        b = wp.tile_zeros(shape=slots, dtype=wp.vec3, storage="shared")
        # the patch's CSR row starts (row[li + 1]: one past vertex li's last entry), read from
        # global memory once: the inner iterations read only shared memory in tiled+csr
        row = wp.tile_zeros(shape=row_slots, dtype=int, storage="shared")
        first = patch * B
        for v in range(per_lane + 1):
            li = v * threads + lane
            has = li <= B
            start = int(0)
            if has:
                start = offsets[wp.min(first + li, n)]
            wp.tile_scatter_masked(row, li, start, has)
        for v in range(per_lane):
            li = v * threads + lane
            owned = li < B and first + li < n
            mine = wp.vec3(0.0)
            if owned:
                mine = p_in[first + li]
            wp.tile_scatter_masked(a, li, mine, owned)
            wp.tile_scatter_masked(b, li, mine, owned)
        h0 = halo_offsets[patch]
        count = halo_offsets[patch + 1] - h0
        for r in range(rounds):
            h = r * threads + lane
            has = h < count
            value = wp.vec3(0.0)
            if has:
                value = p_in[halo[h0 + h]]
            wp.tile_scatter_masked(a, B + h, value, has)
            wp.tile_scatter_masked(b, B + h, value, has)
        # the patch's CSR entries are one run: [offsets[first vertex], offsets[one past the last])
        e0 = row[0]
        if wp.static(csr_shared):
            other_t = wp.tile_zeros(shape=csr_slots, dtype=int, storage="shared")
            rest_t = wp.tile_zeros(shape=csr_slots, dtype=float, storage="shared")
            entries = row[B] - e0
            for r in range(csr_rounds):
                e = r * threads + lane
                has = e < entries
                j = int(0)
                length = float(0.0)
                if has:
                    j = local[e0 + e]
                    length = rest[e0 + e]
                wp.tile_scatter_masked(other_t, e, j, has)
                wp.tile_scatter_masked(rest_t, e, length, has)
        for it in range(k):
            for v in range(per_lane):
                li = v * threads + lane
                owned = li < B and first + li < n
                s0 = int(0)
                s1 = int(0)
                pi = wp.vec3(0.0)
                if owned:
                    s0 = row[li]
                    s1 = row[li + 1]
                    if it % 2 == 0:
                        pi = a[li]
                    else:
                        pi = b[li]
                acc = wp.vec3(0.0)
                for s in range(s0, s1):
                    j = int(0)
                    length = float(0.0)
                    if wp.static(csr_shared):
                        j = other_t[s - e0]
                        length = rest_t[s - e0]
                    else:
                        j = local[s]
                        length = rest[s]
                    pj = wp.vec3(0.0)
                    if it % 2 == 0:
                        pj = a[j]
                    else:
                        pj = b[j]
                    acc = acc + spring_step(pi, pj, length)
                if s1 > s0:
                    pi = pi + (relaxation / float(s1 - s0)) * acc
                if it % 2 == 0:
                    wp.tile_scatter_masked(b, li, pi, owned)
                else:
                    wp.tile_scatter_masked(a, li, pi, owned)
        for v in range(per_lane):
            li = v * threads + lane
            if li < B and first + li < n:
                if k % 2 == 1:
                    p_out[first + li] = b[li]
                else:
                    p_out[first + li] = a[li]

    _TILED[key] = temporal_blocked
    return temporal_blocked


class Runner:
    """The problem's arrays on a device; `plain(iterations)` and `tiled(iterations, k)` run from
    the start positions and return the device buffer holding the result."""

    def __init__(self, prob: Problem, device: str):
        self.prob, self.device = prob, device
        arr = lambda a, dt=None: wp.array(a, dtype=dt or wp.from_numpy(a).dtype, device=device)  # noqa: E731
        self.offsets, self.other, self.local = arr(prob.offsets), arr(prob.other), arr(prob.local)
        self.rest = arr(prob.rest)
        self.halo_offsets, self.halo = arr(prob.halo_offsets), arr(prob.halo)
        self.p = [wp.array(prob.start, dtype=wp.vec3, device=device) for _ in range(2)]
        self.start = wp.array(prob.start, dtype=wp.vec3, device=device)
        self.sync = wp.zeros(3, dtype=wp.int32, device=device)  # grid barrier: arrivals, generation, aborted

    def _reset(self):
        wp.copy(self.p[0], self.start)

    def plain(self, iterations: int):
        self._reset()
        for it in range(iterations):
            wp.launch(jacobi_pass, self.prob.n, device=self.device,
                      inputs=[self.offsets, self.other, self.rest, RELAXATION, self.p[it % 2], self.p[1 - it % 2]])
        return self.p[iterations % 2]

    def tiled(self, iterations: int, k: int, csr_shared: bool = False):
        """iterations // k launches of k inner iterations (iterations a multiple of k); with
        csr_shared the patch's springs are in shared memory too."""
        assert iterations % k == 0, (iterations, k)
        self._reset()
        B = self.prob.patch_size
        threads = self.prob.threads
        kernel = tiled_kernel(B, self.prob.halo_max, self.prob.entries_max if csr_shared else 0, threads)
        launches = iterations // k
        for it in range(launches):
            wp.launch(kernel, (self.prob.n_patches, threads), block_dim=threads, device=self.device,
                      inputs=[self.offsets, self.local, self.rest, self.halo_offsets, self.halo, RELAXATION,
                              self.prob.n, k, -(-B // threads), self.p[it % 2], self.p[1 - it % 2]])
        return self.p[launches % 2]

    def grid_blocks(self, threads: int = B) -> int:
        """Blocks for Runner.grid: one a multiprocessor at most (all resident at once, which the
        grid barrier needs), fewer for a mesh that fills fewer; one on the CPU."""
        d = wp.get_device(self.device)
        if d.is_cpu:
            return 1
        return max(1, min(d.sm_count, -(-self.prob.n // threads)))

    def grid(self, iterations: int, k: int, threads: int = B, blocks: int | None = None):
        """iterations // k launches of grid_jacobi (k global iterations each, grid barriers
        between them); the same arithmetic as `plain`, so the same bits when the barrier holds."""
        assert iterations % k == 0, (iterations, k)
        blocks = blocks or self.grid_blocks(threads)
        if wp.get_device(self.device).is_cpu and blocks != 1:
            raise ValueError("the CPU runs a launch's blocks one after another: a grid barrier needs one block there")
        self._reset()
        cur, nxt = self.p
        for _ in range(iterations // k):
            wp.launch(grid_jacobi, (blocks, threads), block_dim=threads, device=self.device,
                      inputs=[self.offsets, self.other, self.rest, RELAXATION, self.prob.n, k, threads, blocks,
                              self.sync, cur, nxt])
            if k % 2:
                cur, nxt = nxt, cur
        return cur

    def grid_aborted(self) -> bool:
        """Whether a grid barrier gave up waiting (its blocks were not all resident)."""
        return bool(self.sync.numpy()[2])


def time_us(fn, device: str, repeats: int) -> float:
    """Mean device time of fn() in microseconds: bench.spring_variants' timing (on a GPU `repeats`
    calls captured in one CUDA graph, replayed 5 times)."""
    from .spring_variants import graph_time

    return graph_time(device, fn, reps=repeats, replays=5)


def shared_limit_kb(device: str, whole: bool) -> float:
    """Shared memory a block may take: 48 KB for the patch variants (no opt-in, several blocks a
    multiprocessor); a whole-mesh block may take the device's opt-in maximum (227 KB on an
    H100; Warp's CPU blocks share a 256 KiB arena)."""
    d = wp.get_device(device)
    if not whole:
        return SHARED_KB
    return d.max_shared_memory_per_block / 1024 if d.is_cuda else 256.0


def probe(spec: str, patch_size: int, args) -> list[dict]:
    """One mesh and patch size (0: the whole mesh in one block): the global pass, then each k;
    times and residuals."""
    whole = patch_size == 0
    prob = Problem(spec, patch_size=patch_size)
    limit = shared_limit_kb(args.device, whole)
    positions_kb = (2 * (prob.patch_size + prob.halo_max) * 12 + (prob.patch_size + 1) * 4) / 1024  # + row starts
    if positions_kb > limit:
        log(f"{spec}: one block would need {positions_kb:.0f} KB of shared memory for its positions "
            f"(over {limit:.0f} KB): not run")
        return []
    run = Runner(prob, args.device)
    ref = run.plain(args.iterations).numpy().copy()  # (a CPU array's numpy() is a view)
    t_plain = time_us(lambda: run.plain(args.iterations), args.device, args.repeats)
    m0, r0 = prob.strain(prob.start)
    m, r = prob.strain(ref)
    name = "the whole mesh in one block" if whole else f"patches of {patch_size}"
    log(f"{spec} N={prob.n} springs={prob.n_springs}, {name} ({prob.threads} threads): halo tile {prob.halo_max} "
        f"(mean halo {np.diff(prob.halo_offsets).mean():.0f}); start strain max {m0:.3g} rms {r0:.3g}")
    log(f"  global Jacobi, {args.iterations} launches: {t_plain:.1f} us, strain max {m:.3g} rms {r:.3g}")
    base = dict(mesh=spec, n=prob.n, patch=prob.patch_size, threads=prob.threads, halo_max=prob.halo_max,
                entries_max=prob.entries_max)
    rows = [dict(base, variant="global", k=1, us=t_plain, strain_max=m, strain_rms=r)]
    csr_kb = prob.entries_max * 8 / 1024
    variants = [("tiled", False)] + ([("tiled+csr", True)] if positions_kb + csr_kb <= limit else [])
    log(f"  shared memory a block: {positions_kb:.1f} KB of positions and row starts, {csr_kb:.1f} KB more with the springs"
        + ("" if len(variants) > 1 else f" (over {limit:.0f} KB: no tiled+csr)"))
    ks = sorted({int(x) for x in args.k.split(",")} | ({args.iterations} if whole else set()))
    for name, csr in variants:
        for k in ks:
            if args.iterations % k:
                continue
            out = run.tiled(args.iterations, k, csr).numpy().copy()
            t = time_us(lambda: run.tiled(args.iterations, k, csr), args.device, args.repeats)
            mk, rk = prob.strain(out)
            same = " (bit for bit the global pass)" if np.array_equal(out, ref) else ""
            log(f"  {name:<9} k={k:>2}, {args.iterations // k:>2} launches: {t:.1f} us ({t / t_plain:.3f}x), "
                f"strain max {mk:.3g} rms {rk:.3g} ({rk / r:.3f}x the global pass's rms){same}")
            rows.append(dict(base, variant=name, k=k, us=t, strain_max=mk, strain_rms=rk, time_ratio=t / t_plain,
                             rms_ratio=rk / r))
    return rows


def probe_grid(spec: str, args) -> list[dict]:
    """One mesh: k global Jacobi iterations a launch of grid_jacobi (grid barriers between them),
    k = 1 (ten launches, no barrier) up to the whole count in one launch, against the global
    pass: each must give its bits (the same arithmetic; a barrier that let a block read stale
    positions would not). What one grid barrier costs against one launch boundary of a CUDA graph."""
    prob = Problem(spec, patch_size=0)  # one patch, so no halo is built: the grid pass reads the global CSR
    run = Runner(prob, args.device)
    ref = run.plain(args.iterations).numpy().copy()
    t_plain = time_us(lambda: run.plain(args.iterations), args.device, args.repeats)
    blocks = run.grid_blocks()
    log(f"{spec} N={prob.n}: grid_jacobi on {blocks} blocks of {B} threads; global Jacobi, "
        f"{args.iterations} launches: {t_plain:.1f} us")
    base = dict(mesh=spec, n=prob.n, patch=0, threads=B, blocks=blocks, halo_max=0, entries_max=0)
    rows = [dict(base, variant="global", k=1, us=t_plain)]
    for k in sorted({int(x) for x in args.k.split(",")} | {args.iterations}):
        if args.iterations % k:
            continue
        out = run.grid(args.iterations, k).numpy().copy()
        aborted = run.grid_aborted()
        same = np.array_equal(out, ref)
        t = time_us(lambda: run.grid(args.iterations, k), args.device, args.repeats)
        aborted = aborted or run.grid_aborted()
        launches = args.iterations // k
        barriers = args.iterations - launches  # (k - 1 a launch: each stands where a launch boundary stood)
        per = (t - t_plain) / barriers if barriers else float("nan")
        log(f"  grid      k={k:>2}, {launches:>2} launches, {barriers:>2} grid barriers: {t:.1f} us "
            f"({t / t_plain:.3f}x); {'bit for bit the global pass' if same else 'NOT the global pass'}"
            + (f"; a barrier costs {per:+.2f} us against a launch boundary" if barriers else "")
            + ("; A BARRIER TIMED OUT" if aborted else ""))
        rows.append(dict(base, variant="grid", k=k, us=t, time_ratio=t / t_plain, bitwise=bool(same),
                         aborted=bool(aborted), us_per_barrier_vs_launch=per))
    return rows


def main(argv=None) -> int:
    ap = bench_parser("temporal_blocking", __doc__, device="cpu", meshes="sphere:100000,sphere:1000000", out=False)
    ap.add_argument("--k", default="1,2,5")
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--patch", default="128,256",
                    help="vertices a patch, e.g. 128,256,512 (one thread each); 0: the whole mesh in one block")
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--grid", action="store_true",
                    help="also k global iterations a launch of several blocks with grid barriers between them")
    ap.add_argument("--numbering", action="store_true",
                    help="only print, for each mesh and patch size, the share of spring ends outside their patch "
                         "in the solver's numbering and in Morton order (no kernels)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if args.numbering:
        for spec in args.meshes.split(","):
            for patch_size in [int(x) for x in args.patch.split(",") if int(x) > 0]:
                r = numbering_shares(spec, patch_size)
                log(f"{spec} ({r['vertices']} vertices), patches of {patch_size}: spring ends outside their patch "
                    f"{r['solver_numbering']:.0%} in the solver's numbering, {r['morton']:.0%} in Morton order")
        return 0
    wp.config.quiet = True
    wp.init()
    if wp.get_device(args.device).is_cpu:
        wp.config.enable_cpu_blocks = True  # real blocks of B fibers: the tile code's block semantics
    from .common import metadata, write_json

    meta = metadata(args.device, False)
    log(f"temporal blocking on {meta['device_name']}: {args.iterations} iterations, patches of {args.patch} vertices")
    rows = []
    for spec in args.meshes.split(","):
        for patch_size in [int(x) for x in args.patch.split(",")]:
            rows += probe(spec, patch_size, args)
        if args.grid:
            rows += probe_grid(spec, args)
    if args.out:
        from pathlib import Path

        write_json(Path(args.out), "temporal_blocking", meta, {"iterations": args.iterations, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
