"""A whole substep in one launch of one block (METHOD.md §1-6; BalloonSim._substep's sequence).

A small mesh's substep is ~60 tiny launches (surface pass, sums, gas step, forces, rigid step,
predict, then per iteration a Jacobi pass or one launch per spring colour, the volume gradient,
its sum and the correction, then the area floor, finish and the closing volume), each costing a
launch's fixed time and doing microseconds of work. Here one block of `width` threads runs them
all: each phase is a strided loop over the vertices (or one colour's springs) calling the same
per-element wp.func as the kernel, block barriers stand where the kernel boundaries were, the
sums are block sums, and lane 0 updates the body, which every thread reads back after a barrier.
On the CPU with one thread (width 1) the result is bitwise the multi-launch sequence's
(test_solver_block_loop.py); on a GPU only the summation order differs.

On the CPU the lanes may also be OS threads (solver.cpu_threads; Team): the kernel is launched
once per thread (Warp runs a CPU launch on the calling thread and releases the GIL), each thread
takes a contiguous chunk of every phase, barriers are a spinning acquire/release barrier and the
sums are the threads' partial sums added in lane order (test_solver_cpu_threads.py).

One block lives on one multiprocessor, so on a GPU this pays only while the mesh is tiny: on an
H200 1.81x (Gauss-Seidel) / 1.07x (Jacobi) faster at 642 vertices, 1.4-14x slower from 2.6k to
20k (bench/block_crossover.py). Since the split spring pass, Jacobi's multi-launch frame wins at
642 too (H100: 0.181 against 0.229 ms), so on CUDA the sim uses it for Gauss-Seidel up to
solver.block_loop_max_vertices (H100 at 642: 0.317 against 0.495 ms), and always on the CPU
(6-11% less frame time there with one thread: ~60 launch replays fewer a substep; two threads on
2 cores: 1.3-1.9x less from 2.6k vertices, bench/cpu_threads.py).
"""
import warp as wp

from .constraints import area_floor_vertex, jacobi_vertex, project_spring, volume_dlambda, volume_terms
from .forces import force_vertex, surface_vertex, vertex_normal
from .gas import finish_gas, gas_update
from .reduce import lane_share
from .rotation import finish_vertex, predict_vertex, rigid_update
from .types import REACTION_GEODESIC, Body, Control, Params

WIDTH = 1024  # threads of the block on a GPU

# no adjoint: nothing differentiates through a substep, and the kernel is large to compile
wp.set_module_options({"enable_backward": False})

# A CPU thread spins this many pauses at a barrier before it yields its core, and gives up after
# this many yields (a lane that never arrived: see Team.sync). Yield early: when threads outnumber
# cores (two 2-thread sims on 2 cores) a spinning thread holds the core its partner needs; after
# 4000 pauses a 2.6k-vertex frame took 18.7 ms that way against 3.0 ms for two 1-thread sims,
# after 64 pauses 3.6 ms (10k: 12.4 against 12.0), and alone 2.2 ms either way (1 thread: 3.0).
SPINS_BEFORE_YIELD = 64
YIELDS_BEFORE_ABORT = 20_000_000


@wp.struct
class Team:
    """The lanes that run one substep together. On a GPU: one block of `width` threads
    (threads = 1). On the CPU: Warp's cooperative fibers (width = block_dim, threads = 1, tests),
    one thread (width 1), or `threads` OS threads that each launch the kernel once (width =
    threads; Warp releases the GIL during a CPU launch), which need their own barrier and sums."""
    lane_base: int  # this launch's first lane (CPU threads: the thread's index)
    width: int  # lanes in all
    threads: int  # CPU threads sharing the substep (1: a block, the fibers or one thread)
    sync: wp.array(dtype=wp.int32)  # (3,) CPU threads' barrier: arrivals, generation, aborted
    scratch: wp.array(dtype=wp.float64)  # (rows x threads,) each thread's shares of the sums posted
    yield_fn: wp.uint64  # address of sched_yield (CPU threads), or 0
    patience: int  # rounds of spins (each ending in a yield) a CPU thread waits at a barrier before it
    #               gives up (YIELDS_BEFORE_ABORT)


@wp.func_native("""
#if defined(__CUDA_ARCH__)
WP_TILE_SYNC();
#else
if (threads > 1) {
    uint32_t* s = (uint32_t*)sync.data;  // unsigned: the generation wraps (defined) after 2^32 barriers
    if (__atomic_load_n(&s[2], __ATOMIC_ACQUIRE) == 0) {
        uint32_t gen = __atomic_load_n(&s[1], __ATOMIC_ACQUIRE);
        if (__atomic_add_fetch(&s[0], 1u, __ATOMIC_ACQ_REL) == (uint32_t)threads) {
            __atomic_store_n(&s[0], 0u, __ATOMIC_RELAXED);
            __atomic_store_n(&s[1], gen + 1u, __ATOMIC_RELEASE);
        } else {
            int64_t spins = 0, rounds = 0;
            while (__atomic_load_n(&s[1], __ATOMIC_ACQUIRE) == gen && __atomic_load_n(&s[2], __ATOMIC_ACQUIRE) == 0) {
#if defined(__x86_64__) || defined(__i386__)
                __builtin_ia32_pause();
#endif
                if (++spins > spins_before_yield) {  // a round: yield the core (if we can), count it
                    if (yield_fn) ((int32_t (*)(void))yield_fn)();
                    spins = 0;
                    if (++rounds > yields_before_abort) __atomic_store_n(&s[2], 1u, __ATOMIC_RELEASE);
                }
            }
        }
    }
} else {
    WP_TILE_SYNC();
}
#endif
""")
def native_barrier(sync: wp.array(dtype=wp.int32), threads: int, yield_fn: wp.uint64, spins_before_yield: int,
                   yields_before_abort: int):
    """__syncthreads on a GPU (global writes before it are seen by the block after it); on the
    CPU the fibers' barrier of a cooperative block, nothing for one thread, and for CPU threads a
    spinning barrier (acquire/release: each thread's writes before it are seen by all after it).
    A thread that waits ~forever marks sync[2] (aborted); every later barrier then passes at once,
    so the launches return and the sim reports the lost lane instead of hanging."""
    ...


@wp.func
def block_barrier(team: Team):
    native_barrier(team.sync, team.threads, team.yield_fn, SPINS_BEFORE_YIELD, team.patience)


@wp.func
def lane_span(begin: int, end: int, lane: int, team: Team):
    """This lane's share of [begin, end) as (first, stop, step): strided over a GPU block (the
    lanes of a warp touch neighbouring elements), one contiguous chunk per CPU thread (threads
    never write to the same cache line)."""
    if team.threads > 1:
        chunk = (end - begin + team.threads - 1) // team.threads
        first = begin + lane * chunk
        return wp.vec3i(first, wp.min(end, first + chunk), 1)
    return wp.vec3i(begin + lane, end, team.width)


@wp.func
def threads_max(value: float, lane: int, team: Team):
    """The largest of the CPU threads' values, for every lane (scratch's first `threads` slots)."""
    top = wp.float64(value)
    if team.threads > 1:
        team.scratch[lane] = top
        block_barrier(team)
        for k in range(team.threads):
            top = wp.max(top, team.scratch[k])
        block_barrier(team)
    return float(top)


@wp.func
def jacobi_phase(params: Params, inv_dt2: float, inv_mass_rest: wp.array(dtype=float),
                 spring_rows: wp.array(dtype=wp.vec3i), spring_other: wp.array(dtype=int),
                 spring_index: wp.array(dtype=int), rest_length: wp.array(dtype=float),
                 jacobi_scale: wp.array(dtype=float), mass_scale: float, rest_scale: float,
                 p_in: wp.array(dtype=wp.vec3), grad: wp.array(dtype=wp.vec3), lambda_in: wp.array(dtype=float),
                 p_out: wp.array(dtype=wp.vec3), lambda_out: wp.array(dtype=float), report: int, lane: int,
                 team: Team):
    worst = float(0.0)
    r = lane_span(0, p_in.shape[0], lane, team)
    i = r[0]
    while i < r[1]:
        p_i, dp, w = jacobi_vertex(params, inv_dt2, inv_mass_rest, spring_rows, spring_other, spring_index,
                                   rest_length, jacobi_scale, mass_scale, rest_scale, p_in, grad, 0.0, 0,
                                   lambda_in, lambda_out, report, i, 0, 1)
        p_out[i] = p_i + dp
        worst = wp.max(worst, w)
        i += r[2]
    return worst


@wp.func
def finish_all(h: float, b: Body, p: wp.array(dtype=wp.vec3), p_pred: wp.array(dtype=wp.vec3),
               x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), lane: int, team: Team):
    r = lane_span(0, p.shape[0], lane, team)
    i = r[0]
    while i < r[1]:
        finish_vertex(h, b, p, p_pred, x, v, i)
        i += r[2]


@wp.func
def finish_phase(inv_mass_rest: wp.array(dtype=float), face_offsets: wp.array(dtype=int),
                 face_pair: wp.array(dtype=wp.vec2i), area_rest: wp.array(dtype=float), min_fraction: float,
                 passes: int, h: float, b: Body, p: wp.array(dtype=wp.vec3), p_other: wp.array(dtype=wp.vec3),
                 p_pred: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                 floor_stamp: wp.array(dtype=wp.int64), lane: int, team: Team):
    """The triangle-area floor (p -> p_other, when min_fraction > 0), then v and x from the
    result (rotation.finish); with passes 2 and a first pass that acted, its second pass
    p_other -> x and v (rotation.area_floor_again). Every lane reads the stamp after the
    barrier that follows its last write, so all take the same branch."""
    if min_fraction > 0.0:
        r = lane_span(0, p.shape[0], lane, team)
        i = r[0]
        acted = int(0)
        while i < r[1]:
            acted = acted | area_floor_vertex(inv_mass_rest, face_offsets, face_pair, area_rest, min_fraction,
                                              float(b.rest_scale), p, p, 0.0, 0, p_other, i)
            i += r[2]
        if acted != 0:  # (one store a lane; lanes that store write the same value)
            floor_stamp[0] = b.substeps
        block_barrier(team)
        finish_all(h, b, p_other, p_pred, x, v, lane, team)
        if passes > 1 and floor_stamp[0] == b.substeps:
            block_barrier(team)
            i = r[0]
            while i < r[1]:
                area_floor_vertex(inv_mass_rest, face_offsets, face_pair, area_rest, min_fraction,
                                  float(b.rest_scale), p_other, p_other, 0.0, 0, x, i)
                v[i] = v[i] + (x[i] - p_other[i]) / h
                i += r[2]
    else:
        finish_all(h, b, p, p_pred, x, v, lane, team)


def _substep_kernel(block_sums: bool):
    """solve_substep with its sums as tile sums over a block (block_sums: a GPU block, the CPU's
    fibers), or for CPU threads with no tile op at all: Warp allocates every tile of a function
    when it is entered, from CPU tile storage that is one per process (a static pointer), which
    two threads would corrupt. The two kernels are otherwise the same code."""

    @wp.func
    def post(value: wp.float64, row: int, lane: int, team: Team):
        """This lane's share of sum number `row`. A block: its tile sum (the total, for lane 0; one
        tile op per value). CPU threads: kept in scratch[row, lane] for collect(), which lane 0
        calls after one block_barrier for all the rows posted; one thread: the value itself.
        Every lane must call it."""
        out = value
        if wp.static(block_sums):
            out = wp.tile_sum(wp.tile(value))[0]
        elif team.threads > 1:
            team.scratch[row * team.threads + lane] = value
        return out

    @wp.func
    def collect(posted: wp.float64, row: int, team: Team):
        """Sum number `row`, for lane 0: the posted value, or the CPU threads' shares added in lane
        order. No lane posts again before a later barrier, which lane 0 reaches after collecting."""
        total = posted
        if wp.static(not block_sums):
            if team.threads > 1:
                total = wp.float64(0.0)
                for j in range(team.threads):
                    total += team.scratch[row * team.threads + j]
        return total

    @wp.func
    def posted_barrier(team: Team):
        """The barrier between post() and collect() (CPU threads only)."""
        if team.threads > 1:
            block_barrier(team)

    @wp.func
    def volume_sums(inv_mass_rest: wp.array(dtype=float), ring_offsets: wp.array(dtype=int),
                    ring: wp.array(dtype=int), mass_scale: wp.float64, p: wp.array(dtype=wp.vec3),
                    grad: wp.array(dtype=wp.vec3), sums: wp.array(dtype=wp.float64), lane: int, team: Team):
        """grad V at p, and V and sum w |grad V|^2 into sums (read them after a block_barrier)."""
        share = wp.float64(0.0)
        weight = wp.float64(0.0)
        r = lane_span(0, p.shape[0], lane, team)
        i = r[0]
        while i < r[1]:
            g, sh, wt = volume_terms(p, ring_offsets, ring, inv_mass_rest, mass_scale, i)
            grad[i] = g
            share += sh
            weight += wt
            i += r[2]
        # one tile op per value, its total written out by lane 0 and read back after the barrier
        # by every thread (reduce.py: no shared result is read after a later tile op)
        v = post(share, 0, lane, team)
        w = post(weight, 1, lane, team)
        posted_barrier(team)
        if lane == 0:
            sums[0] = collect(v, 0, team)
            sums[1] = collect(w, 1, team)


    @wp.func
    def volume_phase(params: Params, inv_dt2_64: wp.float64, inv_mass_rest: wp.array(dtype=float),
                     ring_offsets: wp.array(dtype=int), ring: wp.array(dtype=int), body: Body,
                     lam_v: wp.float64, p: wp.array(dtype=wp.vec3), grad: wp.array(dtype=wp.vec3),
                     sums: wp.array(dtype=wp.float64), lane: int, team: Team):
        """The XPBD volume step, applied to p in place; returns it (constraints.volume_gradient /
        volume_multiplier / project_volume in one)."""
        volume_sums(inv_mass_rest, ring_offsets, ring, body.mass_scale, p, grad, sums, lane, team)
        block_barrier(team)
        dlam = volume_dlambda(params, inv_dt2_64, sums[0], sums[1], body.rest_volume, lam_v)
        shift = float(dlam / body.mass_scale)
        r = lane_span(0, p.shape[0], lane, team)
        i = r[0]
        while i < r[1]:
            p[i] = p[i] + shift * inv_mass_rest[i] * grad[i]
            i += r[2]
        block_barrier(team)
        return dlam


    @wp.kernel(launch_bounds=WIDTH, module="unique", enable_backward=False)
    def solve_substep(
        # Model:
        params: Params,
        h: float,  # s, the substep
        h_64: wp.float64,
        inv_dt2: float,
        inv_dt2_64: wp.float64,
        damping: float,
        rest_offset: wp.array(dtype=wp.vec3),
        inv_mass_rest: wp.array(dtype=float),
        spring_rows: wp.array(dtype=wp.vec3i),
        spring_other: wp.array(dtype=int),
        spring_index: wp.array(dtype=int),
        rest_length: wp.array(dtype=float),
        jacobi_scale: wp.array(dtype=float),
        springs: wp.array(dtype=wp.vec2i),  # sorted by colour (Gauss-Seidel)
        colour_offsets: wp.array(dtype=wp.vec2i),  # (C+1,) each colour's structural and bending runs
        face_offsets: wp.array(dtype=int),
        face_pair: wp.array(dtype=wp.vec2i),
        ring_offsets: wp.array(dtype=int),
        ring: wp.array(dtype=int),  # mesh.fan_walks (the volume gradient)
        area_rest: wp.array(dtype=float),
        min_area_fraction: float,  # 0: no area floor
        min_area_passes: int,  # 1 or 2 (shell.min_area_passes)
        iterations: int,
        jacobi: int,  # 1: Jacobi passes p_a -> p_b -> p_a ...; 0: coloured Gauss-Seidel in p_a
        volume_every: int,  # a volume step after every this many spring passes, and after the last
        team: Team,
        mass_rest: wp.array(dtype=float),
        geodesic_factor: wp.array(dtype=float),
        corner_dm_inv: wp.array(dtype=wp.mat22),
        corner_area0: wp.array(dtype=float),
        # Control:
        control: wp.array(dtype=Control),
        # State in / out:
        body: wp.array(dtype=Body),
        x: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        # Scratch (the multi-launch sequence's arrays, left as it leaves them; its per-vertex volume
        # columns are not written: the block sums V directly):
        normal: wp.array(dtype=wp.vec3),
        weight_columns: wp.array2d(dtype=wp.float64),  # (1, N)
        weight_sum: wp.array(dtype=wp.float64),  # (1,)
        outlet_frame: wp.array(dtype=wp.vec3d),
        moment_columns: wp.array2d(dtype=wp.float64),  # (MOMENT_COLUMNS, N)
        moment_sums: wp.array(dtype=wp.float64),  # (MOMENT_COLUMNS,)
        v_forced: wp.array(dtype=wp.vec3),
        p_a: wp.array(dtype=wp.vec3),
        p_b: wp.array(dtype=wp.vec3),
        p_pred: wp.array(dtype=wp.vec3),
        lambda_a: wp.array(dtype=float),
        lambda_b: wp.array(dtype=float),
        grad: wp.array(dtype=wp.vec3),  # out: grad V at the new x
        sums: wp.array(dtype=wp.float64),  # (2,) V and sum w |grad V|^2, the sim's volume_sums
        residual: wp.array(dtype=float),
        floor_stamp: wp.array(dtype=wp.int64),  # (1,) body.substeps where the floor's first pass acted
    ):
        """A whole substep, in the multi-launch sequence's order (BalloonSim._substep): the surface
        pass, the gas step, the forces and the rigid step, rotation.predict, `iterations` passes of
        springs then volume, the area floor, rotation.finish, the new volume and pressure.
        Launched as one block: dim (1, width), block_dim width. The body is updated by lane 0 and
        read back by every thread after a barrier."""
        blk, lane_in_launch = wp.tid()
        lane = team.lane_base + lane_in_launch
        n = x.shape[0]
        ctl = control[0]
        o = ctl.outlet_vertex
        n_exit = vertex_normal(o, x, face_offsets, face_pair)  # once a lane (10k on one CPU thread: 0.8 -> 0.46 ms)
        r = lane_span(0, n, lane, team)
        i = r[0]
        while i < r[1]:
            surface_vertex(face_offsets, face_pair, geodesic_factor, o, n_exit, x, normal, weight_columns,
                           outlet_frame, i)
            i += r[2]
        block_barrier(team)
        if params.reaction_mode == REACTION_GEODESIC:
            total = post(lane_share(weight_columns, 0, weight_columns.shape[1], lane, team.width), 0, lane, team)
            posted_barrier(team)
            if lane == 0:
                weight_sum[0] = collect(total, 0, team)
        if lane == 0:
            body[0] = gas_update(params, h_64, ctl, outlet_frame, body[0], weight_sum[0])
        block_barrier(team)
        b = body[0]
        r = lane_span(0, n, lane, team)
        i = r[0]
        while i < r[1]:
            force_vertex(params, h, mass_rest, face_offsets, face_pair, ctl, b, x, weight_columns, grad, corner_dm_inv,
                         corner_area0, v, v_forced, moment_columns, i)
            i += r[2]
        block_barrier(team)
        for k in range(moment_columns.shape[0]):  # all 22 posted, then one barrier (CPU threads)
            total = post(lane_share(moment_columns, k, moment_columns.shape[1], lane, team.width), k, lane, team)
            if lane == 0:
                moment_sums[k] = total  # (a block: the total; CPU threads: collected below)
        posted_barrier(team)
        if lane == 0:
            for k in range(moment_columns.shape[0]):
                moment_sums[k] = collect(moment_sums[k], k, team)
        block_barrier(team)
        if lane == 0:
            body[0] = rigid_update(h_64, moment_sums, b)
        block_barrier(team)
        b = body[0]
        mass_scale = float(b.mass_scale)
        rest_scale = float(b.rest_scale)
        lam_v = b.volume_lambda
        dlam = wp.float64(0.0)
        if lane == 0:
            residual[0] = 0.0
        r = lane_span(0, lambda_a.shape[0], lane, team)
        s = r[0]
        while s < r[1]:  # the multipliers restart every substep
            lambda_a[s] = 0.0
            s += r[2]
        r = lane_span(0, n, lane, team)
        i = r[0]
        while i < r[1]:
            predict_vertex(params, h, damping, rest_offset, b, x, v_forced, v, p_a, p_pred, i)
            i += r[2]
        block_barrier(team)
        for it in range(iterations):
            worst = float(0.0)
            odd = it % 2
            last = int(it == iterations - 1)  # only the last iteration's strain is reported
            if jacobi != 0:
                if odd == 0:
                    worst = jacobi_phase(params, inv_dt2, inv_mass_rest, spring_rows, spring_other, spring_index,
                                         rest_length, jacobi_scale, mass_scale, rest_scale, p_a, grad, lambda_a,
                                         p_b, lambda_b, last, lane, team)
                else:
                    worst = jacobi_phase(params, inv_dt2, inv_mass_rest, spring_rows, spring_other, spring_index,
                                         rest_length, jacobi_scale, mass_scale, rest_scale, p_b, grad, lambda_b,
                                         p_a, lambda_a, last, lane, team)
                block_barrier(team)
            else:
                for c in range(colour_offsets.shape[0] - 1):
                    for kind in range(2):  # the colour's structural run, then its bending run (no barrier
                        r = lane_span(colour_offsets[c][kind], colour_offsets[c + 1][kind], lane, team)
                        s = r[0]  # between them: one colour shares no vertex)
                        while s < r[1]:
                            strain = project_spring(params, inv_dt2, inv_mass_rest, springs, rest_length, s,
                                                    mass_scale, rest_scale, p_a, lambda_a)
                            worst = wp.max(worst, strain)
                            s += r[2]
                    block_barrier(team)
            if last == 0 and (it + 1) % volume_every != 0:  # config.volume_step_after's test, inline
                continue  # (solver.volume_every: no volume step after this pass)
            if jacobi != 0 and odd == 0:
                dlam = volume_phase(params, inv_dt2_64, inv_mass_rest, ring_offsets, ring, b, lam_v, p_b, grad,
                                    sums, lane, team)
            else:
                dlam = volume_phase(params, inv_dt2_64, inv_mass_rest, ring_offsets, ring, b, lam_v, p_a, grad,
                                    sums, lane, team)
            lam_v = lam_v + dlam
            if last != 0:
                if team.threads > 1:  # (CPU atomics are plain read-modify-writes)
                    top = threads_max(worst, lane, team)
                    if lane == 0:
                        residual[0] = wp.max(residual[0], top)
                else:
                    wp.atomic_max(residual, 0, worst)
        if jacobi != 0 and iterations % 2 == 1:  # the result is in p_b
            finish_phase(inv_mass_rest, face_offsets, face_pair, area_rest, min_area_fraction, min_area_passes, h, b,
                         p_b, p_a, p_pred, x, v, floor_stamp, lane, team)
        else:
            finish_phase(inv_mass_rest, face_offsets, face_pair, area_rest, min_area_fraction, min_area_passes, h, b,
                         p_a, p_b, p_pred, x, v, floor_stamp, lane, team)
        block_barrier(team)
        volume_sums(inv_mass_rest, ring_offsets, ring, b.mass_scale, x, grad, sums, lane, team)
        block_barrier(team)
        if lane == 0:  # the body as the multi-launch sequence leaves it
            b.volume_dlambda = dlam
            b.volume_lambda = lam_v
            body[0] = finish_gas(params, h_64, sums[0], b)

    return solve_substep


solve_substep = _substep_kernel(block_sums=True)  # a GPU block, or the CPU's fibers
solve_substep_threads = _substep_kernel(block_sums=False)  # one or more CPU threads (no tile op)


THREADS_FROM_VERTICES = 2000  # automatic: below this, one thread (2 cores, Gauss-Seidel: 0.84x the
#                               one-thread frame at 642 vertices, 1.26x at 2.6k, 1.8-2.0x at 20k-41k)


def cpu_threads(requested: int, n_vertices: int) -> int:
    """solver.cpu_threads resolved: 0 = one per usable core, at most 2, from THREADS_FROM_VERTICES."""
    import os

    if requested > 0:
        return requested
    if n_vertices < THREADS_FROM_VERTICES:
        return 1
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return max(1, min(2, cores))


def _sched_yield_address() -> int:
    """Where the C library's sched_yield is (a spinning CPU thread hands its core over), or 0."""
    import ctypes

    try:
        return ctypes.cast(ctypes.CDLL(None).sched_yield, ctypes.c_void_p).value or 0
    except Exception:  # no such symbol, or no C library by that name (Windows): the barrier only spins
        return 0


_YIELD = None


def make_team(lane_base: int, width: int, threads: int, sync, scratch) -> Team:
    global _YIELD
    if _YIELD is None and threads > 1:
        _YIELD = _sched_yield_address()
    t = Team()
    t.lane_base, t.width, t.threads = lane_base, width, threads
    t.sync, t.scratch = sync, scratch
    t.yield_fn = wp.uint64(_YIELD if threads > 1 else 0)
    t.patience = YIELDS_BEFORE_ABORT
    return t
