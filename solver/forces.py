"""External forces: gravity, buoyancy, drag and the outlet's reaction (METHOD.md §4, §6).

Each vertex gathers over its own triangles (CSR), so there are no atomics and the result is the
same bit for bit on every run.
"""
import warp as wp

from . import membrane
from .approx import sqrt_approx
from .reduce import block_partial, block_partial_row
from .types import MOMENT_COLUMNS, REACTION_GEODESIC, Body, Control, MomentRow, Params

# forward only: nothing differentiates through the solver (halves the kernels' compile time)
wp.set_module_options({"enable_backward": False})

THIRD = wp.constant(1.0 / 3.0)  # each corner's share of a face


@wp.func
def vertex_normal_span(x: wp.array(dtype=wp.vec3), face_pair: wp.array(dtype=wp.vec2i), first: int, end: int,
                       stride: int, i: int):
    """vertex_normal over vertex i's rows first, first + stride, ... < end: its CSR span (stride 1),
    or its row in a sliced layout (bench.face_layout)."""
    xi = x[i]
    acc = wp.vec3(0.0)
    k_last = int(-1)
    dk_last = wp.vec3(0.0)
    for s in range(first, end, stride):
        jk = face_pair[s]
        dj = dk_last
        if jk[0] != k_last:
            dj = x[jk[0]] - xi
        dk = x[jk[1]] - xi
        acc += wp.cross(dj, dk)
        k_last = jk[1]
        dk_last = dk
    return wp.normalize(acc)


@wp.func
def vertex_normal(i: int, x: wp.array(dtype=wp.vec3), face_offsets: wp.array(dtype=int),
                  face_pair: wp.array(dtype=wp.vec2i)):
    """Area-weighted outward normal at vertex i (unit). The rows follow the walk around the fan
    (mesh.fan_walks): a row's j is the last row's k, whose position is kept."""
    return vertex_normal_span(x, face_pair, face_offsets[i], face_offsets[i + 1], 1, i)


@wp.func
def surface_vertex(face_offsets: wp.array(dtype=int), face_pair: wp.array(dtype=wp.vec2i),
                   geodesic_factor: wp.array(dtype=float), o: int, n_exit: wp.vec3, x: wp.array(dtype=wp.vec3),
                   normal: wp.array(dtype=wp.vec3), weight_columns: wp.array2d(dtype=wp.float64),
                   outlet_frame: wp.array(dtype=wp.vec3d), i: int):
    """Vertex i's normal and reaction weight; the outlet vertex (o, its normal n_exit from the
    caller: the block loop forms it once a lane, the one-vertex-a-thread kernels once a vertex)
    also writes the outlet frame."""
    n_i = vertex_normal(i, x, face_offsets, face_pair)
    normal[i] = n_i
    # Geodesic weight (METHOD.md §6): near the outlet and facing the same way as it.
    weight_columns[0, i] = wp.float64(geodesic_factor[i] * wp.max(0.0, wp.dot(n_i, n_exit)))
    if i == o:
        outlet_frame[0] = wp.vec3d(x[i])
        outlet_frame[1] = wp.vec3d(n_i)


@wp.kernel
def surface_pass(
    # Model:
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    geodesic_factor: wp.array(dtype=float),  # exp(-(d/sigma)^p), 0 beyond the radius
    # Control:
    control: wp.array(dtype=Control),
    # State in:
    x: wp.array(dtype=wp.vec3),
    # State out:
    normal: wp.array(dtype=wp.vec3),
    weight_columns: wp.array2d(dtype=wp.float64),  # (1, N) reaction weight per vertex
    outlet_frame: wp.array(dtype=wp.vec3d),
):
    o = control[0].outlet_vertex
    surface_vertex(face_offsets, face_pair, geodesic_factor, o, vertex_normal(o, x, face_offsets, face_pair), x, normal,
                   weight_columns, outlet_frame, wp.tid())


@wp.kernel
def surface_pass_partials(
    # Model:
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    geodesic_factor: wp.array(dtype=float),
    width: int,
    # Control:
    control: wp.array(dtype=Control),
    # State in:
    x: wp.array(dtype=wp.vec3),
    # State out:
    normal: wp.array(dtype=wp.vec3),
    weight_columns: wp.array2d(dtype=wp.float64),
    outlet_frame: wp.array(dtype=wp.vec3d),
    partials: wp.array2d(dtype=wp.float64),  # (1, blocks): each block's sum of the reaction weights
):
    """surface_pass in blocks of `width` threads, adding each block's reaction weights as it forms
    them (reduce.block_sums' partials of weight_columns, bit for bit): one launch fewer."""
    blk, lane = wp.tid()
    i = blk * width + lane
    w = wp.float64(0.0)
    if i < x.shape[0]:
        o = control[0].outlet_vertex
        surface_vertex(face_offsets, face_pair, geodesic_factor, o, vertex_normal(o, x, face_offsets, face_pair), x,
                       normal, weight_columns, outlet_frame, i)
        w = weight_columns[0, i]
    block_partial(w, 0, blk, lane, partials)


@wp.func
def vertex_drag(params: Params, face_offsets: wp.array(dtype=int), face_pair: wp.array(dtype=wp.vec2i),
                x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), com: wp.vec3, omega: wp.vec3, wind: wp.vec3,
                i: int):
    """Drag and skin friction on vertex i (N): a third of each of its faces' (METHOD.md §4). Each face
    meeting the flow resists with its projected area (their sum is the frontal area). With a = the
    face's area vector (|a| = area) and vf its velocity through the air (corners' mean + the spin's
    omega x (centre - com) - wind): projected area x speed = a . vf, so the pressure drag
    1/2 rho Cd max(a . vf, 0) vf needs no |vf|; the skin friction 1/2 rho Cf |a| |vt| vt (vt: vf's
    tangential part) takes one square root, sqrt(|a|^2 |vt|^2). (Before session 23: three square
    roots and six divisions a corner, ~80% of the CPU's force pass; bench.drag_pass times both.)"""
    xi = x[i]
    third_rho_cd = float(wp.float64(0.5) / wp.float64(3.0) * params.ambient_density * params.drag_coefficient)
    third_rho_cf = float(wp.float64(0.5) / wp.float64(3.0) * params.ambient_density * params.skin_friction)
    f = wp.vec3(0.0)
    vi = v[i]
    k_last = int(-1)  # the rows follow the fan's walk (mesh.fan_walks): a row's j is the last row's k
    xk = wp.vec3(0.0)
    vk = wp.vec3(0.0)
    for s in range(face_offsets[i], face_offsets[i + 1]):
        jk = face_pair[s]
        xj = xk
        vj = vk
        if jk[0] != k_last:
            xj = x[jk[0]]
            vj = v[jk[0]]
        xk = x[jk[1]]
        vk = v[jk[1]]
        k_last = jk[1]
        centre = (xi + xj + xk) * THIRD
        vf = (vi + vj + vk) * THIRD + wp.cross(omega, centre - com) - wind
        area_vector = 0.5 * wp.cross(xj - xi, xk - xi)
        flux = wp.dot(area_vector, vf)  # projected area x speed, > 0 where the face meets the flow
        f -= (third_rho_cd * wp.max(flux, 0.0)) * vf  # (no branch: half the faces meet the flow)
        area2 = wp.dot(area_vector, area_vector)
        if area2 > 1.0e-30:  # skin friction: the tangential flow drags the surface along (what damps spin);
            # (the floor keeps div_approx's divisor a normal float: a degenerate face has none)
            vt = vf - wp.div_approx(flux, area2) * area_vector
            f -= (third_rho_cf * sqrt_approx(area2 * wp.dot(vt, vt))) * vt
    return f


@wp.func
def force_vertex_moments(params: Params, dt: float, mass_rest: wp.array(dtype=float),
                         face_offsets: wp.array(dtype=int), face_pair: wp.array(dtype=wp.vec2i), c: Control, b: Body,
                         x: wp.array(dtype=wp.vec3), weight_columns: wp.array2d(dtype=wp.float64),
                         volume_grad: wp.array(dtype=wp.vec3), corner_dm_inv: wp.array(dtype=wp.mat22),
                         corner_area0: wp.array(dtype=float), v: wp.array(dtype=wp.vec3),
                         v_out: wp.array(dtype=wp.vec3), i: int):
    """force_vertex's velocity update, returning what its moment-table row is made of: the mass
    (kg), r about the previous CoM (m), the new velocity (m/s) and every force but the reaction (N)."""
    share = mass_rest[i] / float(params.shell_mass)  # by-mass share of whole-body forces
    m = mass_rest[i] * float(b.mass_scale)  # shell + its share of the gas
    g = wp.vec3(params.gravity)
    f = m * g
    if params.buoyancy != 0:
        f -= float(params.ambient_density * b.volume) * g * share
    if params.material != 0:  # gas pressure on the rubber (dP grad V) and the rubber's tension
        f += float(b.pressure - params.ambient_pressure) * volume_grad[i]
        for s in range(face_offsets[i], face_offsets[i + 1]):
            jk = face_pair[s]
            f += membrane.corner_force(params, x[i], x[jk[0]], x[jk[1]], corner_dm_inv[s], corner_area0[s])

    f += vertex_drag(params, face_offsets, face_pair, x, v, wp.vec3(b.com), wp.vec3(b.omega), wp.vec3(c.wind), i)

    # Outlet reaction: translational part spread over vertices, normalised to the jet's total.
    thrust = wp.vec3(b.thrust)
    f_react = share * thrust
    if params.reaction_mode == REACTION_GEODESIC and b.weight_sum > wp.float64(0.0):
        f_react = float(weight_columns[0, i] / b.weight_sum) * thrust
    f += f_react

    vi = v[i] + dt * f / m
    v_out[i] = vi

    # Moments about the previous CoM (a nearby reference keeps float64 sums well conditioned).
    r = wp.vec3d(x[i]) - b.com
    fd = wp.vec3d(f - f_react)  # every force but the reaction (whose torque is exactly r x F)
    return wp.float64(m), r, wp.vec3d(vi), fd


@wp.func
def moment_row(md: wp.float64, r: wp.vec3d, vd: wp.vec3d, fd: wp.vec3d):
    """A vertex's row of the moment table (types.MOMENT_COLUMNS) from force_vertex_moments' mass,
    r, velocity and force: m | m r | m r r^T (xx yy zz xy xz yz) | m v | m r x v | r x f | f."""
    row = MomentRow()
    row[0] = md
    row[1] = md * r[0]
    row[2] = md * r[1]
    row[3] = md * r[2]
    row[4] = md * r[0] * r[0]
    row[5] = md * r[1] * r[1]
    row[6] = md * r[2] * r[2]
    row[7] = md * r[0] * r[1]
    row[8] = md * r[0] * r[2]
    row[9] = md * r[1] * r[2]
    lin = md * vd
    ang = md * wp.cross(r, vd)
    tau = wp.cross(r, fd)
    for k in range(3):
        row[10 + k] = lin[k]
        row[13 + k] = ang[k]
        row[16 + k] = tau[k]
        row[19 + k] = fd[k]
    return row


@wp.func
def force_vertex(params: Params, dt: float, mass_rest: wp.array(dtype=float), face_offsets: wp.array(dtype=int),
                 face_pair: wp.array(dtype=wp.vec2i), c: Control, b: Body, x: wp.array(dtype=wp.vec3),
                 weight_columns: wp.array2d(dtype=wp.float64), volume_grad: wp.array(dtype=wp.vec3),
                 corner_dm_inv: wp.array(dtype=wp.mat22), corner_area0: wp.array(dtype=float),
                 v: wp.array(dtype=wp.vec3), v_out: wp.array(dtype=wp.vec3), moments: wp.array2d(dtype=wp.float64),
                 i: int):
    """v += dt f / m for every vertex, and the vertex's row of the moment table (its last six
    columns hold the torque and force of everything but the outlet's reaction)."""
    md, r, vd, fd = force_vertex_moments(params, dt, mass_rest, face_offsets, face_pair, c, b, x, weight_columns,
                                         volume_grad, corner_dm_inv, corner_area0, v, v_out, i)
    row = moment_row(md, r, vd, fd)
    for k in range(MOMENT_COLUMNS):
        moments[k, i] = row[k]


@wp.kernel
def apply_forces(
    # Model:
    params: Params,
    dt: float,
    mass_rest: wp.array(dtype=float),  # kg, shell share per vertex
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    # Control:
    control: wp.array(dtype=Control),
    # State in:
    body: wp.array(dtype=Body),
    x: wp.array(dtype=wp.vec3),
    weight_columns: wp.array2d(dtype=wp.float64),
    volume_grad: wp.array(dtype=wp.vec3),  # m^2, grad V at x (rubber: the gas pushes along it)
    corner_dm_inv: wp.array(dtype=wp.mat22),  # rubber: rest frame of each (vertex, face) pair
    corner_area0: wp.array(dtype=float),  # m^2
    v: wp.array(dtype=wp.vec3),
    # State out:
    v_out: wp.array(dtype=wp.vec3),  # a separate array: neighbours read v for their drag
    moments: wp.array2d(dtype=wp.float64),  # (MOMENT_COLUMNS, N)
):
    force_vertex(params, dt, mass_rest, face_offsets, face_pair, control[0], body[0], x, weight_columns, volume_grad,
                 corner_dm_inv, corner_area0, v, v_out, moments, wp.tid())


@wp.kernel
def apply_forces_partials(
    # Model:
    params: Params,
    dt: float,
    mass_rest: wp.array(dtype=float),
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    width: int,
    # Control:
    control: wp.array(dtype=Control),
    # State in:
    body: wp.array(dtype=Body),
    x: wp.array(dtype=wp.vec3),
    weight_columns: wp.array2d(dtype=wp.float64),
    volume_grad: wp.array(dtype=wp.vec3),
    corner_dm_inv: wp.array(dtype=wp.mat22),
    corner_area0: wp.array(dtype=float),
    v: wp.array(dtype=wp.vec3),
    # State out:
    v_out: wp.array(dtype=wp.vec3),
    partials: wp.array2d(dtype=wp.float64),  # (MOMENT_COLUMNS, blocks): each block's sums of the table
):
    """apply_forces that sums the moment table over its block instead of writing it (blocks of
    `width` threads, launched (blocks, width)), without the 22 float64 columns' round trip through
    memory (176 MB a substep at 1M vertices). One tile sum of each thread's whole row
    (moment_row, reduce.block_partial_row), not one a column: on an H100 the pass takes 0.63x the
    time of 22 sums at 100k and 0.83x at 1M (bench.force_pass), and its sums are those of
    reduce.block_sums over the table, bit for bit (tested: test_solver_fused.py)."""
    blk, lane = wp.tid()
    i = blk * width + lane
    row = MomentRow()
    if i < x.shape[0]:
        md, r, vd, fd = force_vertex_moments(params, dt, mass_rest, face_offsets, face_pair, control[0], body[0], x,
                                             weight_columns, volume_grad, corner_dm_inv, corner_area0, v, v_out, i)
        row = moment_row(md, r, vd, fd)
    block_partial_row(row, blk, lane, partials)
