"""A whole substep in one launch of one block (METHOD.md §1-6; BalloonSim._substep's sequence).

A small mesh's substep is ~60 tiny launches (surface pass, sums, gas step, forces, rigid step,
predict, then per iteration a Jacobi pass or one launch per spring colour, the volume gradient,
its sum and the correction, then the area floor, finish and the closing volume), each costing a
launch's fixed time and doing microseconds of work. Here one block of `width` threads runs them
all: each phase is a strided loop over the vertices (or one colour's springs) calling the same
per-element wp.func as the kernel, block barriers stand where the kernel boundaries were, the
sums are block sums, and lane 0 updates the body, which every thread reads back after a barrier.
On the CPU (one thread, width 1) the result is bitwise the multi-launch sequence's
(test_solver_block_loop.py); on a GPU only the summation order differs.

One block lives on one multiprocessor, so this pays only while the mesh is tiny: on an H200 1.81x
(Gauss-Seidel) / 1.07x (Jacobi) faster at 642 vertices, 1.4-14x slower from 2.6k to 20k
(bench/block_crossover.py). The sim uses it up to solver.block_loop_max_vertices on CUDA and
always on the CPU (6-11% less frame time there: ~60 launch replays fewer a substep).
"""
import warp as wp

from .constraints import area_floor_vertex, jacobi_vertex, project_spring, volume_dlambda, volume_terms
from .forces import force_vertex, surface_vertex
from .gas import finish_gas, gas_update
from .reduce import sum_partials
from .rotation import finish_vertex, predict_vertex, rigid_update
from .types import REACTION_GEODESIC, Body, Control, Params

WIDTH = 1024  # threads of the block on a GPU

# no adjoint: nothing differentiates through a substep, and the kernel is large to compile
wp.set_module_options({"enable_backward": False})


@wp.func_native("WP_TILE_SYNC();")
def block_barrier(unused: int):
    """__syncthreads on a GPU (global writes before it are seen by the block after it); on the
    CPU the fibers' barrier of a cooperative block, nothing for a one-thread block."""
    ...


@wp.func
def jacobi_phase(params: Params, inv_dt2: float, inv_mass_rest: wp.array(dtype=float),
                 spring_offsets: wp.array(dtype=int), spring_other: wp.array(dtype=int),
                 spring_index: wp.array(dtype=int), rest_length: wp.array(dtype=float),
                 jacobi_scale: wp.array(dtype=float), mass_scale: float, rest_scale: float,
                 p_in: wp.array(dtype=wp.vec3), grad: wp.array(dtype=wp.vec3), lambda_in: wp.array(dtype=float),
                 p_out: wp.array(dtype=wp.vec3), lambda_out: wp.array(dtype=float), report: int, lane: int,
                 width: int):
    worst = float(0.0)
    i = lane
    while i < p_in.shape[0]:
        p_new, w = jacobi_vertex(params, inv_dt2, inv_mass_rest, spring_offsets, spring_other, spring_index,
                                 rest_length, jacobi_scale, mass_scale, rest_scale, p_in, grad, 0.0, 0,
                                 lambda_in, lambda_out, report, i)
        p_out[i] = p_new
        worst = wp.max(worst, w)
        i += width
    return worst


@wp.func
def volume_sums(inv_mass_rest: wp.array(dtype=float), face_offsets: wp.array(dtype=int),
                face_pair: wp.array(dtype=wp.vec2i), mass_scale: wp.float64, p: wp.array(dtype=wp.vec3),
                grad: wp.array(dtype=wp.vec3), sums: wp.array(dtype=wp.float64), lane: int, width: int):
    """grad V at p, and V and sum w |grad V|^2 into sums (read them after a block_barrier)."""
    share = wp.float64(0.0)
    weight = wp.float64(0.0)
    i = lane
    while i < p.shape[0]:
        g, sh, wt = volume_terms(p, face_offsets, face_pair, inv_mass_rest, mass_scale, i)
        grad[i] = g
        share += sh
        weight += wt
        i += width
    # one tile op per value, its total written out by lane 0 and read back after the barrier
    # by every thread (reduce.py: no shared result is read after a later tile op)
    total = wp.tile_sum(wp.tile(share))[0]
    if lane == 0:
        sums[0] = total
    total_w = wp.tile_sum(wp.tile(weight))[0]
    if lane == 0:
        sums[1] = total_w


@wp.func
def volume_phase(params: Params, inv_dt2_64: wp.float64, inv_mass_rest: wp.array(dtype=float),
                 face_offsets: wp.array(dtype=int), face_pair: wp.array(dtype=wp.vec2i), body: Body,
                 lam_v: wp.float64, p: wp.array(dtype=wp.vec3), grad: wp.array(dtype=wp.vec3),
                 sums: wp.array(dtype=wp.float64), lane: int, width: int):
    """The XPBD volume step, applied to p in place; returns it (constraints.volume_gradient /
    volume_multiplier / project_volume in one)."""
    volume_sums(inv_mass_rest, face_offsets, face_pair, body.mass_scale, p, grad, sums, lane, width)
    block_barrier(0)
    dlam = volume_dlambda(params, inv_dt2_64, sums[0], sums[1], body.rest_volume, lam_v)
    shift = float(dlam / body.mass_scale)
    i = lane
    while i < p.shape[0]:
        p[i] = p[i] + shift * inv_mass_rest[i] * grad[i]
        i += width
    block_barrier(0)
    return dlam


@wp.func
def finish_all(h: float, b: Body, p: wp.array(dtype=wp.vec3), p_pred: wp.array(dtype=wp.vec3),
               x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), lane: int, width: int):
    i = lane
    while i < p.shape[0]:
        finish_vertex(h, b, p, p_pred, x, v, i)
        i += width


@wp.func
def finish_phase(inv_mass_rest: wp.array(dtype=float), face_offsets: wp.array(dtype=int),
                 face_pair: wp.array(dtype=wp.vec2i), area_rest: wp.array(dtype=float), min_fraction: float,
                 h: float, b: Body, p: wp.array(dtype=wp.vec3), p_other: wp.array(dtype=wp.vec3),
                 p_pred: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                 lane: int, width: int):
    """The triangle-area floor (p -> p_other, when min_fraction > 0), then v and x from the
    result (rotation.finish)."""
    if min_fraction > 0.0:
        i = lane
        while i < p.shape[0]:
            area_floor_vertex(inv_mass_rest, face_offsets, face_pair, area_rest, min_fraction,
                              float(b.rest_scale), p, p_other, i)
            i += width
        block_barrier(0)
        finish_all(h, b, p_other, p_pred, x, v, lane, width)
    else:
        finish_all(h, b, p, p_pred, x, v, lane, width)


@wp.kernel(launch_bounds=WIDTH)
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
    spring_offsets: wp.array(dtype=int),
    spring_other: wp.array(dtype=int),
    spring_index: wp.array(dtype=int),
    rest_length: wp.array(dtype=float),
    jacobi_scale: wp.array(dtype=float),
    springs: wp.array(dtype=wp.vec2i),  # sorted by colour (Gauss-Seidel)
    colour_offsets: wp.array(dtype=wp.vec2i),  # (C+1,) each colour's structural and bending runs
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    area_rest: wp.array(dtype=float),
    min_area_fraction: float,  # 0: no area floor
    iterations: int,
    jacobi: int,  # 1: Jacobi passes p_a -> p_b -> p_a ...; 0: coloured Gauss-Seidel in p_a
    width: int,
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
):
    """A whole substep, in the multi-launch sequence's order (BalloonSim._substep): the surface
    pass, the gas step, the forces and the rigid step, rotation.predict, `iterations` passes of
    springs then volume, the area floor, rotation.finish, the new volume and pressure.
    Launched as one block: dim (1, width), block_dim width. The body is updated by lane 0 and
    read back by every thread after a barrier."""
    blk, lane = wp.tid()
    n = x.shape[0]
    ctl = control[0]
    i = lane
    while i < n:
        surface_vertex(face_offsets, face_pair, geodesic_factor, ctl.outlet_vertex, x, normal, weight_columns,
                       outlet_frame, i)
        i += width
    block_barrier(0)
    if params.reaction_mode == REACTION_GEODESIC:
        total = sum_partials(weight_columns, 0, weight_columns.shape[1], lane, width)
        if lane == 0:
            weight_sum[0] = total
    if lane == 0:
        body[0] = gas_update(params, h_64, ctl, outlet_frame, body[0], weight_sum[0])
    block_barrier(0)
    b = body[0]
    i = lane
    while i < n:
        force_vertex(params, h, mass_rest, face_offsets, face_pair, ctl, b, x, weight_columns, grad, corner_dm_inv,
                     corner_area0, v, v_forced, moment_columns, i)
        i += width
    block_barrier(0)
    for k in range(moment_columns.shape[0]):
        total = sum_partials(moment_columns, k, moment_columns.shape[1], lane, width)
        if lane == 0:
            moment_sums[k] = total
    block_barrier(0)
    if lane == 0:
        body[0] = rigid_update(h_64, moment_sums, b)
    block_barrier(0)
    b = body[0]
    mass_scale = float(b.mass_scale)
    rest_scale = float(b.rest_scale)
    lam_v = b.volume_lambda
    dlam = wp.float64(0.0)
    if lane == 0:
        residual[0] = 0.0
    s = lane
    while s < lambda_a.shape[0]:  # the multipliers restart every substep
        lambda_a[s] = 0.0
        s += width
    i = lane
    while i < n:
        predict_vertex(params, h, damping, rest_offset, b, x, v_forced, v, p_a, p_pred, i)
        i += width
    block_barrier(0)
    for it in range(iterations):
        worst = float(0.0)
        odd = it % 2
        last = int(it == iterations - 1)  # only the last iteration's strain is reported
        if jacobi != 0:
            if odd == 0:
                worst = jacobi_phase(params, inv_dt2, inv_mass_rest, spring_offsets, spring_other, spring_index,
                                     rest_length, jacobi_scale, mass_scale, rest_scale, p_a, grad, lambda_a,
                                     p_b, lambda_b, last, lane, width)
            else:
                worst = jacobi_phase(params, inv_dt2, inv_mass_rest, spring_offsets, spring_other, spring_index,
                                     rest_length, jacobi_scale, mass_scale, rest_scale, p_b, grad, lambda_b,
                                     p_a, lambda_a, last, lane, width)
            block_barrier(0)
        else:
            for c in range(colour_offsets.shape[0] - 1):
                for kind in range(2):  # the colour's structural run, then its bending run (no barrier
                    s = colour_offsets[c][kind] + lane  # between them: one colour shares no vertex)
                    while s < colour_offsets[c + 1][kind]:
                        strain = project_spring(params, inv_dt2, inv_mass_rest, springs, rest_length, s,
                                                mass_scale, rest_scale, p_a, lambda_a)
                        worst = wp.max(worst, strain)
                        s += width
                block_barrier(0)
        if jacobi != 0 and odd == 0:
            dlam = volume_phase(params, inv_dt2_64, inv_mass_rest, face_offsets, face_pair, b, lam_v, p_b, grad,
                                sums, lane, width)
        else:
            dlam = volume_phase(params, inv_dt2_64, inv_mass_rest, face_offsets, face_pair, b, lam_v, p_a, grad,
                                sums, lane, width)
        lam_v = lam_v + dlam
        if last != 0:
            wp.atomic_max(residual, 0, worst)
    if jacobi != 0 and iterations % 2 == 1:  # the result is in p_b
        finish_phase(inv_mass_rest, face_offsets, face_pair, area_rest, min_area_fraction, h, b, p_b, p_a, p_pred,
                     x, v, lane, width)
    else:
        finish_phase(inv_mass_rest, face_offsets, face_pair, area_rest, min_area_fraction, h, b, p_a, p_b, p_pred,
                     x, v, lane, width)
    block_barrier(0)
    volume_sums(inv_mass_rest, face_offsets, face_pair, b.mass_scale, x, grad, sums, lane, width)
    block_barrier(0)
    if lane == 0:  # the body as the multi-launch sequence leaves it
        b.volume_dlambda = dlam
        b.volume_lambda = lam_v
        body[0] = finish_gas(params, h_64, sums[0], b)
