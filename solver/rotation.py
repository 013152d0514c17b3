"""The paper's single rigid-body rotation about the centre of mass (METHOD.md §5).

The balloon's spin lives in one angular momentum L (about the CoM); vertex velocities carry only
translation and deformation. Each substep L gains exactly the external angular impulse (the
outlet's (r_outlet - c) x F plus the torques of drag, friction and the other vertex forces) times
dt, any spin left in the vertex velocities is stripped, and every predicted position is rotated
about the CoM by the quaternion increment of omega = I^-1 L. Keeping spin out of the per-vertex velocities avoids
PBD's artificial spin decay (the (omega dt)^2 / 2 per step loss of predict-then-project).
"""
import warp as wp

from .constraints import area_floor_vertex, corrected, take_volume_step
from .types import Body, Params

# forward only: nothing differentiates through the solver (halves the kernels' compile time)
wp.set_module_options({"enable_backward": False})


@wp.func
def quat_from_rotation_vector(theta: wp.vec3d):
    angle = wp.length(theta)
    if angle < wp.float64(1.0e-300):
        return wp.quatd(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), wp.float64(1.0))
    return wp.quat_from_axis_angle(theta / angle, angle)


@wp.func
def rigid_update(dt: wp.float64, s: wp.array(dtype=wp.float64), b: Body):
    """CoM, inertia and spin from the moment table's column sums s; L += spin picked up + outlet
    torque impulse."""
    mass = s[0]
    d = wp.vec3d(s[1], s[2], s[3]) / mass  # new CoM relative to the reference (previous CoM)
    com = b.com + d
    vel = wp.vec3d(s[10], s[11], s[12]) / mass
    # Inertia about the reference, then shifted to the CoM (parallel axis).
    sxx = s[4] - mass * d[0] * d[0]
    syy = s[5] - mass * d[1] * d[1]
    szz = s[6] - mass * d[2] * d[2]
    sxy = s[7] - mass * d[0] * d[1]
    sxz = s[8] - mass * d[0] * d[2]
    syz = s[9] - mass * d[1] * d[2]
    inertia = wp.mat33d(syy + szz, -sxy, -sxz,
                        -sxy, sxx + szz, -syz,
                        -sxz, -syz, sxx + syy)
    spin = wp.vec3d(s[13], s[14], s[15]) - mass * wp.cross(d, vel)  # vertices' L about the CoM
    tau_other = wp.vec3d(s[16], s[17], s[18]) - wp.cross(d, wp.vec3d(s[19], s[20], s[21]))
    tau_outlet = wp.cross(b.outlet_position - com, b.thrust)
    inv_inertia = wp.inverse(inertia)
    # L changes by the external torques alone: the outlet's r x F plus drag, friction, gravity...
    # The spin the vertices carry is stripped and dropped: internal forces cannot make any, and
    # what a Gauss-Seidel sweep leaves behind (its corrections are central only at the positions
    # it saw, in sweep order) would otherwise accumulate into a spin with no torque.
    ang = b.angular_momentum + dt * (tau_outlet + tau_other)
    omega = inv_inertia * ang
    b.omega_strip = inv_inertia * spin
    b.com = com
    b.com_velocity = vel
    b.inertia = inertia
    b.angular_momentum = ang
    b.omega = omega
    b.torque = tau_outlet
    dq = quat_from_rotation_vector(omega * dt)
    b.rotation_step = dq
    b.orientation = wp.normalize(dq * b.orientation)
    return b


@wp.kernel
def rigid_step(dt: wp.float64, moment_sums: wp.array(dtype=wp.float64), body: wp.array(dtype=Body)):
    body[0] = rigid_update(dt, moment_sums, body[0])


@wp.func
def predict_vertex(params: Params, dt: float, damping: float, rest_offset: wp.array(dtype=wp.vec3), b: Body,
                   x: wp.array(dtype=wp.vec3), v_in: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                   p: wp.array(dtype=wp.vec3), p_pred: wp.array(dtype=wp.vec3), i: int):
    """p = x + dt v (spin removed from v), then rotated about the predicted CoM; then the
    whole-body shape spring: an XPBD zero-length spring from each vertex to its goal, the rest
    shape scaled to V0 and turned by the body's orientation about the same CoM, with compliance
    1 / (m omega^2): p += (h omega)^2 / (1 + (h omega)^2) (goal - p), a shape mode of natural
    frequency omega whatever the step.
    Why: a Gauss-Seidel or Jacobi pass carries a load only a few edges, so at 10 iterations a
    2.6k-vertex balloon rising at 2 m/s dents by 25% of its radius (0.03% converged) and finer
    meshes worse. The goal moves with the CoM and the rigid rotation, so it takes no momentum
    (the sum of m (goal - p) is zero; a torque it leaves is stripped with the vertices' spin, L
    is the body's) and the local springs still shape everything finer than the whole body.
    p_pred keeps the bare prediction: the correction becomes velocity like any constraint's."""
    com = wp.vec3(b.com)
    r = x[i] - com
    vi = v_in[i] - wp.cross(wp.vec3(b.omega_strip), r)
    if damping > 0.0:  # deformation only: the CoM velocity and the spin are not damped
        vc = wp.vec3(b.com_velocity)
        vi = vc + (vi - vc) * wp.exp(-damping * dt)
    v[i] = vi
    com_p = com + dt * wp.vec3(b.com_velocity)
    dq = wp.quat(b.rotation_step)
    pi = com_p + wp.quat_rotate(dq, x[i] + dt * vi - com_p)
    p_pred[i] = pi
    if params.shape_omega > 0.0 and params.material == 0:  # (rubber: the membrane forces shape it)
        goal = com_p + wp.quat_rotate(wp.quat(b.orientation), float(b.shape_scale) * rest_offset[i])
        hw2 = (dt * params.shape_omega) * (dt * params.shape_omega)
        pi = pi + (hw2 / (1.0 + hw2)) * (goal - pi)
    p[i] = pi


@wp.kernel
def predict(
    # Model:
    params: Params,
    dt: float,
    damping: float,
    rest_offset: wp.array(dtype=wp.vec3),  # m, rest position - rest CoM (body frame)
    # State in:
    body: wp.array(dtype=Body),
    x: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),  # after the force impulse
    # State out:
    v: wp.array(dtype=wp.vec3),
    p: wp.array(dtype=wp.vec3),
    p_pred: wp.array(dtype=wp.vec3),
    lam: wp.array(dtype=float),  # the springs' multipliers: zeroed
    volume_lambda: wp.array(dtype=wp.float64),  # the volume multiplier before the first step: zeroed
    residual: wp.array(dtype=float),  # the last iteration's largest strain: zeroed
):
    """predict_vertex over the vertices; and the constraint solve that follows starts from zero
    multipliers and no strain recorded (here rather than three memsets: three graph nodes fewer)."""
    i = wp.tid()
    predict_vertex(params, dt, damping, rest_offset, body[0], x, v_in, v, p, p_pred, i)
    e = i
    while e < lam.shape[0]:
        lam[e] = 0.0
        e += x.shape[0]
    if i == 0:
        volume_lambda[0] = wp.float64(0.0)
        residual[0] = 0.0


@wp.func
def finish_vertex(dt: float, b: Body, p: wp.array(dtype=wp.vec3), p_pred: wp.array(dtype=wp.vec3),
                  x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), i: int):
    """v = (p - x_rotated) / dt, written as the rotated prediction velocity plus the constraint
    correction / dt (exactly zero when nothing was corrected: no float32 cancellation). The
    rigid spin stays in L, not in v; then x = p."""
    vc = wp.vec3(b.com_velocity)
    v_pred = vc + wp.quat_rotate(wp.quat(b.rotation_step), v[i] - vc)
    v[i] = v_pred + (p[i] - p_pred[i]) / dt
    x[i] = p[i]


@wp.kernel
def rebase_body(body: wp.array(dtype=Body), shift: wp.array(dtype=wp.vec3)):
    """Floating origin: move the storage frame to the CoM once a frame, so float32 vertex
    positions keep ~1e-8 m resolution however far the balloon flies (world = origin + x)."""
    b = body[0]
    d = wp.vec3(b.com)  # a float32-representable shift: subtracting it from x is exact-ish
    dd = wp.vec3d(d)
    b.origin = b.origin + dd
    b.com = b.com - dd
    b.outlet_position = b.outlet_position - dd
    shift[0] = d
    body[0] = b


@wp.kernel
def rebase_vertices(shift: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    x[i] = x[i] - shift[0]


@wp.kernel
def area_floor_again(
    # Model:
    inv_mass_rest: wp.array(dtype=float),
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    area_rest: wp.array(dtype=float),
    min_fraction: float,
    dt: float,  # s, the substep
    # State in:
    body: wp.array(dtype=Body),
    p_in: wp.array(dtype=wp.vec3),  # close_substep's p_out (= x), which nothing here writes
    floor_stamp: wp.array(dtype=wp.int64),  # close_substep's: body.substeps if its floor acted
    # State out:
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
):
    """The floor's second pass (shell.min_area_passes 2), after close_substep: a face next to a
    collapsing one can be pushed under the floor by the first pass's correction of their shared
    corners. x = the floored p_in, and v gains (x - p_in) / dt: what finish gives for the floored
    positions, v being linear in p (exactly v where nothing moved). Where the first pass moved
    no vertex of the mesh this substep, p_in holds the positions it evaluated (after the pending
    volume step), so this pass would move nothing either: it returns at once, which gives the
    same state but for the sign of a zero (no stamp reset is needed, the stamp is the substep
    count; a stale one after a rollback only makes the pass run)."""
    if floor_stamp[0] != body[0].substeps:
        return
    i = wp.tid()
    area_floor_vertex(inv_mass_rest, face_offsets, face_pair, area_rest, min_fraction, float(body[0].rest_scale),
                      p_in, p_in, 0.0, 0, x, i)
    v[i] = v[i] + (x[i] - p_in[i]) / dt


@wp.kernel
def close_substep(
    # Model:
    params: Params,
    inv_dt2: float,
    dt: float,
    inv_mass_rest: wp.array(dtype=float),
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    area_rest: wp.array(dtype=float),
    min_fraction: float,  # 0: no area floor
    # State in:
    body: wp.array(dtype=Body),
    p_in: wp.array(dtype=wp.vec3),
    grad: wp.array(dtype=wp.vec3),  # the pending volume step's gradient (constraints.apply_volume's)
    partials: wp.array2d(dtype=wp.float64),
    count: int,  # 0: no volume step pending
    volume_lambda: wp.array(dtype=wp.float64),
    k: int,
    p_pred: wp.array(dtype=wp.vec3),
    # State out:
    p_out: wp.array(dtype=wp.vec3),
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    floor_stamp: wp.array(dtype=wp.int64),  # = body.substeps where the floor acted (area_floor_again reads it)
):
    """The end of a substep in one launch: the pending volume step (constraints.apply_volume), the
    area floor (constraints.area_floor, on the corrected positions) and finish, the same
    expressions as the three launches (each vertex's finish reads only its own position; the
    floor reads p_in, which nothing here writes): two graph nodes fewer."""
    i = wp.tid()
    b = body[0]
    dlam_v = take_volume_step(params, inv_dt2, b, partials, count, volume_lambda, k, i)
    shift = float(dlam_v / b.mass_scale)
    if min_fraction > 0.0:
        if area_floor_vertex(inv_mass_rest, face_offsets, face_pair, area_rest, min_fraction, float(b.rest_scale),
                             p_in, grad, shift, count, p_out, i) != 0:
            floor_stamp[0] = b.substeps  # (every writer writes the same value)
    else:
        p_out[i] = corrected(p_in, grad, inv_mass_rest, i, shift, count)
    finish_vertex(dt, b, p_out, p_pred, x, v, i)
