"""Constraint projection (METHOD.md §1-2): distance springs and the global volume, XPBD.

Springs: Jacobi over vertices (`project_springs_fused`; with no volume step pending it is the plain
Jacobi pass; `project_springs_split` the same with four threads a vertex, for small meshes in
blocks of TILE threads). Each vertex gathers its springs (CSR) and evaluates every one of
them exactly as its other end does (same operands, same order), so both ends agree on the
multiplier without atomics. A spring's multiplier step is scaled by relaxation / max(degree of
its ends); both ends move by equal and opposite mass-weighted amounts, so the corrections conserve
linear and angular momentum, and the multiplier records what was applied (XPBD stays consistent).

Volume: V = (1/3) sum_i p_i . grad_i V (Euler's theorem, V is cubic in p), so one gather over each
vertex's triangles gives both the gradient and its share of V; a column sum gives V and
sum w |grad V|^2, and the multiplier step follows. The gather walks around the vertex's one-ring
(mesh.fan_walks), loading each neighbour once.

Fused iteration (the GPU path, 3 launches per Jacobi iteration): `volume_partials` writes
grad V and per-block partial sums, reduce.condense folds them; the next `project_springs_fused`
forms the multiplier step from the two totals and applies the volume correction on the fly to
each position it reads (its own and its neighbours') before projecting the springs. The result
is the unfused sequence springs -> volume -> springs ..., without the multiplier/apply launches
in between. `apply_volume` applies the last pending correction.
"""
import warp as wp

from .approx import length_approx
from .reduce import TILE, block_partial_row
from .types import Body, Params

# forward only: nothing differentiates through the solver (halves the kernels' compile time)
wp.set_module_options({"enable_backward": False})


@wp.func
def volume_terms_span(p: wp.array(dtype=wp.vec3), ring: wp.array(dtype=int), first: int, end: int, stride: int,
                      inv_mass_rest: wp.array(dtype=float), mass_scale: wp.float64, i: int):
    """volume_terms over vertex i's walk entries first, first + stride, ... < end: its CSR span
    (stride 1), or its row in a sliced layout (bench.volume_pass)."""
    g = wp.vec3(0.0)
    j_prev = int(-1)  # (RING_BREAK: the next entry starts a chain; a vertex of no faces has no entry)
    prev = wp.vec3(0.0)
    for s in range(first, end, stride):
        j = ring[s]
        if j >= 0:
            cur = p[j]
            if j_prev >= 0:
                g += wp.cross(prev, cur)
            prev = cur
        j_prev = j
    g = g / 6.0
    share = wp.float64(wp.dot(p[i], g)) / wp.float64(3.0)
    weight = wp.float64(inv_mass_rest[i] * wp.dot(g, g)) / mass_scale
    return g, share, weight


@wp.func
def volume_terms(p: wp.array(dtype=wp.vec3), ring_offsets: wp.array(dtype=int), ring: wp.array(dtype=int),
                 inv_mass_rest: wp.array(dtype=float), mass_scale: wp.float64, i: int):
    """grad_i V = sum over vertex i's triangles (i, j, k) of p_j x p_k / 6, and vertex i's shares
    of V (p.grad/3) and of sum w |grad V|^2. The triangles are the steps of the walk around the
    one-ring (mesh.fan_walks): each neighbour is loaded once, not once a triangle it is in."""
    g, share, weight = volume_terms_span(p, ring, ring_offsets[i], ring_offsets[i + 1], 1, inv_mass_rest,
                                         mass_scale, i)
    return g, share, weight


@wp.func
def volume_dlambda(params: Params, inv_dt2: wp.float64, volume: wp.float64, weight: wp.float64,
                   rest_volume: wp.float64, lambda_before: wp.float64):
    """XPBD step of the volume multiplier: (-C - alpha~ lambda) / (sum w |grad V|^2 + alpha~)."""
    alpha_t = params.volume_compliance * inv_dt2
    denom = weight + alpha_t
    dlam = wp.float64(0.0)
    if denom > wp.float64(0.0):
        dlam = (-(volume - rest_volume) - alpha_t * lambda_before) / denom
    return dlam


@wp.kernel
def volume_gradient(
    # Model:
    inv_mass_rest: wp.array(dtype=float),
    ring_offsets: wp.array(dtype=int),
    ring: wp.array(dtype=int),  # mesh.fan_walks
    # State in:
    body: wp.array(dtype=Body),
    p: wp.array(dtype=wp.vec3),
    # State out:
    grad: wp.array(dtype=wp.vec3),
    columns: wp.array2d(dtype=wp.float64),  # (2, N): p.grad/3, w |grad|^2
):
    i = wp.tid()
    g, share, weight = volume_terms(p, ring_offsets, ring, inv_mass_rest, body[0].mass_scale, i)
    grad[i] = g
    columns[0, i] = share
    columns[1, i] = weight


@wp.kernel
def volume_multiplier(params: Params, inv_dt2: wp.float64, sums: wp.array(dtype=wp.float64),
                      body: wp.array(dtype=Body)):
    b = body[0]
    dlam = volume_dlambda(params, inv_dt2, sums[0], sums[1], b.rest_volume, b.volume_lambda)
    b.volume_dlambda = dlam
    b.volume_lambda = b.volume_lambda + dlam
    body[0] = b


@wp.kernel
def project_volume(inv_mass_rest: wp.array(dtype=float), body: wp.array(dtype=Body),
                   grad: wp.array(dtype=wp.vec3), p: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    b = body[0]
    p[i] = p[i] + float(b.volume_dlambda / b.mass_scale) * inv_mass_rest[i] * grad[i]


@wp.func
def project_spring(
    params: Params, inv_dt2: float, inv_mass_rest: wp.array(dtype=float), springs: wp.array(dtype=wp.vec2i),
    rest_length: wp.array(dtype=float), s: int, mass_scale: float, rest_scale: float,
    p: wp.array(dtype=wp.vec3), lam: wp.array(dtype=float),
):
    """Exact XPBD projection of spring s, in place; returns |C| / L0 before the projection."""
    ab = springs[s]
    w_a = wp.div_approx(inv_mass_rest[ab[0]], mass_scale)  # solver.approx: no slow-path calls
    w_b = wp.div_approx(inv_mass_rest[ab[1]], mass_scale)
    d = p[ab[0]] - p[ab[1]]
    length = length_approx(d)
    rest = rest_length[s] * rest_scale
    alpha = params.bending_compliance
    if s < params.n_structural:
        alpha = params.structural_compliance
    alpha_t = alpha * inv_dt2
    denom = w_a + w_b + alpha_t
    strain = float(0.0)
    if length > 1.0e-12 and denom > 0.0:
        c = length - rest
        dlam = wp.div_approx(-c - alpha_t * lam[s], denom)
        lam[s] = lam[s] + dlam
        n = wp.div_approx(d, length)
        p[ab[0]] = p[ab[0]] + (w_a * dlam) * n
        p[ab[1]] = p[ab[1]] - (w_b * dlam) * n
        strain = wp.div_approx(wp.abs(c), rest)
    return strain


@wp.kernel
def project_springs_colour(
    # Model:
    params: Params,
    inv_dt2: float,
    inv_mass_rest: wp.array(dtype=float),
    springs: wp.array(dtype=wp.vec2i),  # each kind sorted by colour: no two springs of a colour share a vertex
    rest_length: wp.array(dtype=float),
    first_structural: int,  # this colour: its structural run starts here and has n_structural springs,
    n_structural: int,  # its bending run starts at first_bending (launch scalars, so no thread
    first_bending: int,  # waits on a load to find its spring)
    report: int,
    # State in / out:
    body: wp.array(dtype=Body),
    p: wp.array(dtype=wp.vec3),
    lam: wp.array(dtype=float),
    residual: wp.array(dtype=float),
):
    """Gauss-Seidel over colours on the GPU: the springs of one colour in parallel."""
    b = body[0]
    t = wp.tid()
    s = first_structural + t
    if t >= n_structural:
        s = first_bending + (t - n_structural)
    strain = project_spring(params, inv_dt2, inv_mass_rest, springs, rest_length, s,
                            float(b.mass_scale), float(b.rest_scale), p, lam)
    if report != 0:
        wp.atomic_max(residual, 0, strain)


@wp.kernel
def project_springs_serial(
    # Model:
    params: Params,
    inv_dt2: float,
    inv_mass_rest: wp.array(dtype=float),
    springs: wp.array(dtype=wp.vec2i),
    rest_length: wp.array(dtype=float),
    colour_offsets: wp.array(dtype=wp.vec2i),
    report: int,
    # State in / out:
    body: wp.array(dtype=Body),
    p: wp.array(dtype=wp.vec3),
    lam: wp.array(dtype=float),
    residual: wp.array(dtype=float),
):
    """The same sweep in one CPU thread (one launch instead of one per colour). Springs within a
    colour are independent, so the serial order gives the coloured sweep's result."""
    b = body[0]
    worst = float(0.0)
    for c in range(colour_offsets.shape[0] - 1):
        for kind in range(2):  # the colour's structural run, then its bending run
            for s in range(colour_offsets[c][kind], colour_offsets[c + 1][kind]):
                strain = project_spring(params, inv_dt2, inv_mass_rest, springs, rest_length, s,
                                        float(b.mass_scale), float(b.rest_scale), p, lam)
                worst = wp.max(worst, strain)
    if report != 0:
        residual[0] = wp.max(residual[0], worst)


# ---- fused iteration --------------------------------------------------------------------------
@wp.func
def volume_step(params: Params, inv_dt2: wp.float64, body: Body, sums: wp.array2d(dtype=wp.float64),
                count: int, lambda_before: wp.float64):
    """XPBD step of the volume multiplier from the sums (V, sum w |grad V|^2) of the shape the
    gradient was taken at: sums[:, :count] added in order (count 1: reduce.condense's totals;
    more: a small mesh's block partials, which every thread adds itself instead of a condense
    launch); count 0: no step pending."""
    dlam = wp.float64(0.0)
    if count > 0:
        volume = sums[0, 0]
        weight = sums[1, 0]
        for c in range(1, count):
            volume += sums[0, c]
            weight += sums[1, c]
        dlam = volume_dlambda(params, inv_dt2, volume, weight, body.rest_volume, lambda_before)
    return dlam


@wp.func
def take_volume_step(params: Params, inv_dt2: float, body: Body, sums: wp.array2d(dtype=wp.float64), count: int,
                     volume_lambda: wp.array(dtype=wp.float64), k: int, thread: int):
    """The pending volume step from volume_lambda[k]; thread 0 of the launch records the new
    multiplier in volume_lambda[k + 1] (another index than every reader's)."""
    lam_v = volume_lambda[k]
    dlam_v = volume_step(params, wp.float64(inv_dt2), body, sums, count, lam_v)
    if thread == 0:
        volume_lambda[k + 1] = lam_v + dlam_v
    return dlam_v


@wp.func
def volume_block_partials(share: wp.float64, weight: wp.float64, width: int, blk: int, lane: int,
                          partials: wp.array2d(dtype=wp.float64)):
    """partials[:, blk] = this block's sums of a volume step's shares (V | w |grad V|^2); every
    thread of the block calls it. Width 1 (the CPU's one-thread blocks, no tile ops there): the
    thread's own values. Both sums in one tile op (reduce.block_partial_row: the bits of two tile
    sums, as bench.volume_pass checks, in less time, as the force pass measured)."""
    if width == 1:
        partials[0, blk] = share
        partials[1, blk] = weight
    else:
        block_partial_row(wp.vec2d(share, weight), blk, lane, partials)


@wp.kernel
def volume_partials(
    # Model:
    inv_mass_rest: wp.array(dtype=float),
    ring_offsets: wp.array(dtype=int),
    ring: wp.array(dtype=int),  # mesh.fan_walks
    width: int,
    # State in:
    body: wp.array(dtype=Body),
    p: wp.array(dtype=wp.vec3),
    # State out:
    grad: wp.array(dtype=wp.vec3),
    partials: wp.array2d(dtype=wp.float64),  # (2, blocks): sum p.grad/3 | sum w |grad|^2
):
    """grad V at p and this block's share of V and of sum w |grad V|^2."""
    blk, lane = wp.tid()
    i = blk * width + lane
    share = wp.float64(0.0)
    weight = wp.float64(0.0)
    if i < p.shape[0]:
        g, share, weight = volume_terms(p, ring_offsets, ring, inv_mass_rest, body[0].mass_scale, i)
        grad[i] = g
    volume_block_partials(share, weight, width, blk, lane, partials)


@wp.func
def corrected(p: wp.array(dtype=wp.vec3), grad: wp.array(dtype=wp.vec3), inv_mass_rest: wp.array(dtype=float),
              j: int, shift: float, pending: int):
    """Position of vertex j after the pending volume correction (the same expression wherever
    it is evaluated, so both ends of a spring see the same numbers); p[j] itself when no step
    is pending (grad is not read then: it may be from another shape)."""
    if pending == 0:
        return p[j]
    return p[j] + (shift * inv_mass_rest[j]) * grad[j]


@wp.func
def jacobi_term(params: Params, inv_dt2: float, p_i: wp.vec3, w_i: float, p_j: wp.vec3, w_j: float, s: int,
                rest: float, scale: float, lam: float, report: int):
    """Vertex i's end of spring s in a Jacobi pass: (dlambda, dp_i, |C| / L0; the strain only when
    `report`, else 0: it costs a division a spring). Both ends evaluate the same operands in the
    same order, so they agree on dlambda without atomics."""
    d = p_i - p_j
    length = length_approx(d)  # solver.approx: no slow-path calls
    alpha = params.bending_compliance
    if s < params.n_structural:
        alpha = params.structural_compliance
    alpha_t = alpha * inv_dt2
    denom = wp.min(w_i, w_j) + wp.max(w_i, w_j) + alpha_t  # same sum at both ends
    dlam = float(0.0)
    dp = wp.vec3(0.0)
    strain = float(0.0)
    if length > 1.0e-12 and denom > 0.0:
        c = length - rest
        dlam = wp.div_approx(-c - alpha_t * lam, denom) * params.relaxation * scale
        dp = wp.div_approx(w_i * dlam, length) * d
        if report != 0:
            strain = wp.div_approx(wp.abs(c), rest)
    return dlam, dp, strain


@wp.func
def jacobi_vertex(
    params: Params, inv_dt2: float, inv_mass_rest: wp.array(dtype=float), spring_rows: wp.array(dtype=wp.vec3i),
    spring_other: wp.array(dtype=int), spring_index: wp.array(dtype=int), rest_length: wp.array(dtype=float),
    jacobi_scale: wp.array(dtype=float), mass_scale: float, rest_scale: float, p_in: wp.array(dtype=wp.vec3),
    grad: wp.array(dtype=wp.vec3), shift: float, pending: int, lambda_in: wp.array(dtype=float),
    lambda_out: wp.array(dtype=float), report: int, i: int, first: int, step: int,
):
    """Vertex i's Jacobi spring pass over its springs first, first + step, ... (its row of entries,
    in the CSR layout or the sliced one, sim.sliced_springs; 0, 1: all of them), after the pending
    volume correction `shift` (pending 0: none): its position p_i, the sum dp of those springs' corrections (the new position is p_i + dp) and (when
    `report`) their largest |C| / L0; writes the multipliers of the springs it owns (the
    lower-numbered end). (Taking four springs at a time, loads first, made the pass slower on an
    H200: 0.63 against 0.50 ms a frame at 100k, 4.4 against 3.0 at 1M; session 4. Unrolling all
    12 with the multiplier stores after the loop was slower too on an H100, 0.70 against 0.45 ms
    at 100k; session 7. What held each spring's loads back was the IEEE division and square
    root's slow-path calls: solver.approx.)"""
    w_i = wp.div_approx(inv_mass_rest[i], mass_scale)
    p_i = corrected(p_in, grad, inv_mass_rest, i, shift, pending)
    dp = wp.vec3(0.0)
    worst = float(0.0)
    row = spring_rows[i]  # (first entry, end, stride): CSR or sliced (mesh.spring_rows)
    for e in range(row[0] + first * row[2], row[1], step * row[2]):
        j = spring_other[e]
        s = spring_index[e]
        lam = lambda_in[s]
        dlam, g, strain = jacobi_term(params, inv_dt2, p_i, w_i, corrected(p_in, grad, inv_mass_rest, j, shift, pending),
                                      wp.div_approx(inv_mass_rest[j], mass_scale), s, rest_length[s] * rest_scale,
                                      jacobi_scale[s], lam, report)
        dp += g
        worst = wp.max(worst, strain)
        if i < j:
            lambda_out[s] = lam + dlam  # one writer per spring: the lower-numbered end
    return p_i, dp, worst


@wp.kernel
def project_springs_fused(
    # Model:
    params: Params,
    inv_dt2: float,
    inv_mass_rest: wp.array(dtype=float),
    spring_rows: wp.array(dtype=wp.vec3i),
    spring_other: wp.array(dtype=int),
    spring_index: wp.array(dtype=int),
    rest_length: wp.array(dtype=float),
    jacobi_scale: wp.array(dtype=float),
    width: int,
    report: int,
    # State in:
    body: wp.array(dtype=Body),
    p_in: wp.array(dtype=wp.vec3),
    grad: wp.array(dtype=wp.vec3),  # grad V at p_in (from volume_partials)
    partials: wp.array2d(dtype=wp.float64),  # (2, 1) its sums; count 0: no pending volume step
    count: int,
    volume_lambda: wp.array(dtype=wp.float64),  # [k] before this step; [k + 1] written here
    k: int,
    lambda_in: wp.array(dtype=float),
    # State out:
    p_out: wp.array(dtype=wp.vec3),
    lambda_out: wp.array(dtype=float),
    residual: wp.array(dtype=float),
):
    """Volume correction pending from the last iteration, then one Jacobi pass over the springs."""
    blk, lane = wp.tid()
    i = blk * width + lane
    b = body[0]
    dlam_v = take_volume_step(params, inv_dt2, b, partials, count, volume_lambda, k, i)
    if i < p_in.shape[0]:
        p_i, dp, worst = jacobi_vertex(params, inv_dt2, inv_mass_rest, spring_rows, spring_other, spring_index,
                                       rest_length, jacobi_scale, float(b.mass_scale), float(b.rest_scale), p_in, grad,
                                       float(dlam_v / b.mass_scale), count, lambda_in, lambda_out, report, i, 0, 1)
        p_out[i] = p_i + dp
        if report != 0:
            wp.atomic_max(residual, 0, worst)  # max is order-independent: still deterministic


SPLIT_LANES = 4  # threads a vertex in project_springs_split
SPLIT_VERTICES = TILE // SPLIT_LANES  # vertices a block of TILE threads


@wp.func
def vertex_lanes_total(value: wp.vec3, lane: int):
    """The sum of `value` over the SPLIT_LANES lanes of this thread's vertex, in a block of TILE
    threads (a tile sum over each vertex's lanes; every thread of the block must call it)."""
    lanes = wp.tile_zeros(shape=(wp.static(TILE),), dtype=wp.vec3, storage="shared")
    lanes[lane] = value
    return wp.tile_extract(wp.tile_sum(wp.tile_reshape(lanes, shape=(wp.static(SPLIT_VERTICES),
                                                                     wp.static(SPLIT_LANES))), axis=1),
                           lane // wp.static(SPLIT_LANES))


@wp.kernel
def project_springs_split(
    # Model:
    params: Params,
    inv_dt2: float,
    inv_mass_rest: wp.array(dtype=float),
    spring_rows: wp.array(dtype=wp.vec3i),
    spring_other: wp.array(dtype=int),
    spring_index: wp.array(dtype=int),
    rest_length: wp.array(dtype=float),
    jacobi_scale: wp.array(dtype=float),
    report: int,
    # State in:
    body: wp.array(dtype=Body),
    p_in: wp.array(dtype=wp.vec3),
    grad: wp.array(dtype=wp.vec3),
    partials: wp.array2d(dtype=wp.float64),
    count: int,
    volume_lambda: wp.array(dtype=wp.float64),
    k: int,
    lambda_in: wp.array(dtype=float),
    # State out:
    p_out: wp.array(dtype=wp.vec3),
    lambda_out: wp.array(dtype=float),
    residual: wp.array(dtype=float),
):
    """project_springs_fused with SPLIT_LANES threads a vertex (a small mesh on a GPU or the CPU's
    fibers; launch it as (blocks, TILE) with block_dim TILE, which its lane arithmetic assumes):
    each takes every SPLIT_LANES-th spring of the vertex's row, and a tile sum over the vertex's
    lanes adds their corrections. A thread's chain of dependent loads is a
    quarter as long, and a small mesh fills more of the GPU (2.6k vertices: 2.6k threads against
    ~270k the GPU holds). The same springs and multipliers as the fused pass; only the order in
    which a vertex's corrections are added differs."""
    blk, lane = wp.tid()
    i = blk * wp.static(SPLIT_VERTICES) + lane // wp.static(SPLIT_LANES)
    b = body[0]
    dlam_v = take_volume_step(params, inv_dt2, b, partials, count, volume_lambda, k, blk * wp.static(TILE) + lane)
    p_i = wp.vec3(0.0)
    dp = wp.vec3(0.0)
    if i < p_in.shape[0]:
        p_i, dp, worst = jacobi_vertex(params, inv_dt2, inv_mass_rest, spring_rows, spring_other, spring_index,
                                       rest_length, jacobi_scale, float(b.mass_scale), float(b.rest_scale), p_in, grad,
                                       float(dlam_v / b.mass_scale), count, lambda_in, lambda_out, report, i,
                                       lane % wp.static(SPLIT_LANES), wp.static(SPLIT_LANES))
        if report != 0:
            wp.atomic_max(residual, 0, worst)
    total = vertex_lanes_total(dp, lane)  # (every thread of the block: none returns early)
    if i < p_in.shape[0] and lane % wp.static(SPLIT_LANES) == 0:
        p_out[i] = p_i + total


# ---- predicted volume sums (solver.predicted_volume_max_vertices) ---------------------------------------------
@wp.func
def corrected_gradient(p_in: wp.array(dtype=wp.vec3), grad: wp.array(dtype=wp.vec3),
                       inv_mass_rest: wp.array(dtype=float), face_offsets: wp.array(dtype=int),
                       face_pair: wp.array(dtype=wp.vec2i), shift: float, pending: int, i: int, first: int,
                       step: int):
    """6 x vertex i's share of grad V over its triangles first, first + step, ..., at the
    positions the spring pass projects from (p_in after the pending volume correction): the
    neighbours it reads are its springs' ends, so the loads are mostly cache hits."""
    g = wp.vec3(0.0)
    for s in range(face_offsets[i] + first, face_offsets[i + 1], step):
        jk = face_pair[s]
        g += wp.cross(corrected(p_in, grad, inv_mass_rest, jk[0], shift, pending),
                      corrected(p_in, grad, inv_mass_rest, jk[1], shift, pending))
    return g


@wp.func
def predicted_shares(p_i: wp.vec3, dp: wp.vec3, g: wp.vec3, w_rest: float, mass_scale: wp.float64):
    """Vertex i's shares of the volume after the pass, to first order in its correction dp,
    V(q + dp) ~ V(q) + sum_i grad_i V(q) . dp_i with V(q) = (1/3) sum_i q_i . grad_i V(q), and of
    sum w |grad V|^2 at q (the gradient the next volume step moves along)."""
    share = wp.float64(wp.dot(p_i, g)) / wp.float64(3.0) + wp.float64(wp.dot(g, dp))
    weight = wp.float64(w_rest * wp.dot(g, g)) / mass_scale
    return share, weight


@wp.kernel
def project_springs_predicted(
    # Model:
    params: Params,
    inv_dt2: float,
    inv_mass_rest: wp.array(dtype=float),
    spring_rows: wp.array(dtype=wp.vec3i),
    spring_other: wp.array(dtype=int),
    spring_index: wp.array(dtype=int),
    rest_length: wp.array(dtype=float),
    jacobi_scale: wp.array(dtype=float),
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    width: int,
    report: int,
    # State in:
    body: wp.array(dtype=Body),
    p_in: wp.array(dtype=wp.vec3),
    grad: wp.array(dtype=wp.vec3),  # the pending volume step's gradient (at the last pass's input)
    partials: wp.array2d(dtype=wp.float64),  # its sums; count 0: no step pending
    count: int,
    volume_lambda: wp.array(dtype=wp.float64),
    k: int,
    lambda_in: wp.array(dtype=float),
    # State out:
    p_out: wp.array(dtype=wp.vec3),
    lambda_out: wp.array(dtype=float),
    residual: wp.array(dtype=float),
    grad_out: wp.array(dtype=wp.vec3),  # grad V at this pass's input (after the pending correction)
    partials_out: wp.array2d(dtype=wp.float64),  # (2, blocks): predicted V | sum w |grad V|^2
):
    """project_springs_fused that also forms the next volume step's sums (solver.predicted_volume_max_vertices):
    grad V at the positions it projects from, and V after its own corrections to first order, so
    no volume_partials launch follows it. The step it prepares moves along the gradient of the
    pass's input, not of its output: a one-pass-old gradient (a PBD step only needs a direction
    that lowers C; C itself is predicted to second order in the pass's corrections)."""
    blk, lane = wp.tid()
    i = blk * width + lane
    b = body[0]
    dlam_v = take_volume_step(params, inv_dt2, b, partials, count, volume_lambda, k, i)
    shift = float(dlam_v / b.mass_scale)
    share = wp.float64(0.0)
    weight = wp.float64(0.0)
    if i < p_in.shape[0]:
        p_i, dp, worst = jacobi_vertex(params, inv_dt2, inv_mass_rest, spring_rows, spring_other, spring_index,
                                       rest_length, jacobi_scale, float(b.mass_scale), float(b.rest_scale), p_in, grad,
                                       shift, count, lambda_in, lambda_out, report, i, 0, 1)
        g = corrected_gradient(p_in, grad, inv_mass_rest, face_offsets, face_pair, shift, count, i, 0, 1) * (1.0 / 6.0)
        share, weight = predicted_shares(p_i, dp, g, inv_mass_rest[i], b.mass_scale)
        grad_out[i] = g
        p_out[i] = p_i + dp
        if report != 0:
            wp.atomic_max(residual, 0, worst)
    volume_block_partials(share, weight, width, blk, lane, partials_out)


@wp.kernel
def project_springs_split_predicted(
    # Model:
    params: Params,
    inv_dt2: float,
    inv_mass_rest: wp.array(dtype=float),
    spring_rows: wp.array(dtype=wp.vec3i),
    spring_other: wp.array(dtype=int),
    spring_index: wp.array(dtype=int),
    rest_length: wp.array(dtype=float),
    jacobi_scale: wp.array(dtype=float),
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    report: int,
    # State in:
    body: wp.array(dtype=Body),
    p_in: wp.array(dtype=wp.vec3),
    grad: wp.array(dtype=wp.vec3),
    partials: wp.array2d(dtype=wp.float64),
    count: int,
    volume_lambda: wp.array(dtype=wp.float64),
    k: int,
    lambda_in: wp.array(dtype=float),
    # State out:
    p_out: wp.array(dtype=wp.vec3),
    lambda_out: wp.array(dtype=float),
    residual: wp.array(dtype=float),
    grad_out: wp.array(dtype=wp.vec3),
    partials_out: wp.array2d(dtype=wp.float64),  # (2, blocks of SPLIT_VERTICES)
):
    """project_springs_predicted with SPLIT_LANES threads a vertex (project_springs_split's
    layout): each lane takes every SPLIT_LANES-th spring and triangle of the vertex, and tile sums
    over the vertex's lanes add the corrections and the gradient."""
    blk, lane = wp.tid()
    i = blk * wp.static(SPLIT_VERTICES) + lane // wp.static(SPLIT_LANES)
    sub = lane % wp.static(SPLIT_LANES)
    b = body[0]
    dlam_v = take_volume_step(params, inv_dt2, b, partials, count, volume_lambda, k, blk * wp.static(TILE) + lane)
    shift = float(dlam_v / b.mass_scale)
    p_i = wp.vec3(0.0)
    dp = wp.vec3(0.0)
    g = wp.vec3(0.0)
    if i < p_in.shape[0]:
        p_i, dp, worst = jacobi_vertex(params, inv_dt2, inv_mass_rest, spring_rows, spring_other, spring_index,
                                       rest_length, jacobi_scale, float(b.mass_scale), float(b.rest_scale), p_in, grad,
                                       shift, count, lambda_in, lambda_out, report, i, sub, wp.static(SPLIT_LANES))
        g = corrected_gradient(p_in, grad, inv_mass_rest, face_offsets, face_pair, shift, count, i, sub,
                               wp.static(SPLIT_LANES))
        if report != 0:
            wp.atomic_max(residual, 0, worst)
    # every thread of the block takes part in the tile ops (none returns early)
    total = vertex_lanes_total(dp, lane)
    g_total = vertex_lanes_total(g, lane) * (1.0 / 6.0)
    share = wp.float64(0.0)
    weight = wp.float64(0.0)
    if i < p_in.shape[0] and sub == 0:
        share, weight = predicted_shares(p_i, total, g_total, inv_mass_rest[i], b.mass_scale)
        grad_out[i] = g_total
        p_out[i] = p_i + total
    volume_block_partials(share, weight, wp.static(TILE), blk, lane, partials_out)


@wp.kernel
def apply_volume(
    # Model:
    params: Params,
    inv_dt2: float,
    inv_mass_rest: wp.array(dtype=float),
    width: int,
    # State in:
    body: wp.array(dtype=Body),
    grad: wp.array(dtype=wp.vec3),
    partials: wp.array2d(dtype=wp.float64),
    count: int,
    volume_lambda: wp.array(dtype=wp.float64),
    k: int,
    # State in / out:
    p: wp.array(dtype=wp.vec3),
):
    """The pending volume correction, in place (after the last iteration / a Gauss-Seidel sweep)."""
    blk, lane = wp.tid()
    i = blk * width + lane
    b = body[0]
    dlam_v = take_volume_step(params, inv_dt2, b, partials, count, volume_lambda, k, i)
    if i < p.shape[0]:
        p[i] = corrected(p, grad, inv_mass_rest, i, float(dlam_v / b.mass_scale), count)


# ---- triangle-area floor ----------------------------------------------------------------------
@wp.func
def area_floor_vertex(inv_mass_rest: wp.array(dtype=float), face_offsets: wp.array(dtype=int),
                      face_pair: wp.array(dtype=wp.vec2i), area_rest: wp.array(dtype=float), min_fraction: float,
                      rest_scale: float, p_in: wp.array(dtype=wp.vec3), grad: wp.array(dtype=wp.vec3), shift: float,
                      pending: int, p_out: wp.array(dtype=wp.vec3), i: int) -> int:
    """Unilateral PBD constraint A_f >= min_fraction * A_rest * rest_scale^2 on every triangle
    (issue: stability): a collapsing triangle is pushed back open in its own plane instead of
    passing through zero area and inverting. Jacobi: each vertex evaluates its incident faces
    (all three gradients, so the three corners agree) and takes its full share of each face's
    correction. The gradients of a triangle's area sum to zero, so each face's correction, and
    the whole pass, keeps the centre of mass and the momentum. (Averaging a vertex's shares
    would not: its corners' counts differ. A vertex between two collapsing faces may overshoot
    a little, which a one-sided floor tolerates.) The positions are p_in after the pending volume
    correction (`corrected`; pending 0: p_in itself). Returns 1 if one of vertex i's faces was
    under the floor (the floor's second pass runs only after a first one that acted)."""
    rs = rest_scale
    acted = int(0)
    p_i = corrected(p_in, grad, inv_mass_rest, i, shift, pending)
    w_i = inv_mass_rest[i]
    dp = wp.vec3(0.0)
    k_last = int(-1)  # the rows follow the fan's walk (mesh.fan_walks): a row's j is the last row's k
    p_k = wp.vec3(0.0)
    w_k = float(0.0)
    for s in range(face_offsets[i], face_offsets[i + 1]):
        jk = face_pair[s]
        p_j = p_k
        w_j = w_k
        if jk[0] != k_last:
            p_j = corrected(p_in, grad, inv_mass_rest, jk[0], shift, pending)
            w_j = inv_mass_rest[jk[0]]
        p_k = corrected(p_in, grad, inv_mass_rest, jk[1], shift, pending)
        w_k = inv_mass_rest[jk[1]]
        k_last = jk[1]
        c = wp.cross(p_j - p_i, p_k - p_i)
        twice = wp.length(c)
        floor = 2.0 * min_fraction * area_rest[s] * rs * rs
        if twice < floor and twice > 1.0e-20:
            n = c / twice
            g_i = 0.5 * wp.cross(n, p_k - p_j)  # dA/dp, in the plane, away from the opposite edge
            g_j = 0.5 * wp.cross(n, p_i - p_k)
            g_k = 0.5 * wp.cross(n, p_j - p_i)
            denom = w_i * wp.dot(g_i, g_i) + w_j * wp.dot(g_j, g_j) + w_k * wp.dot(g_k, g_k)
            if denom > 0.0:
                dp += (-0.5 * (twice - floor) / denom * w_i) * g_i
                acted = 1
    p_out[i] = p_i + dp
    return acted


@wp.kernel
def area_floor(
    # Model:
    inv_mass_rest: wp.array(dtype=float),
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    area_rest: wp.array(dtype=float),  # m^2, rest area of each (vertex, incident face) entry
    min_fraction: float,
    # State in:
    body: wp.array(dtype=Body),
    p_in: wp.array(dtype=wp.vec3),
    # State out:
    p_out: wp.array(dtype=wp.vec3),
):
    """area_floor_vertex over the vertices."""
    area_floor_vertex(inv_mass_rest, face_offsets, face_pair, area_rest, min_fraction, float(body[0].rest_scale),
                      p_in, p_in, 0.0, 0, p_out, wp.tid())
