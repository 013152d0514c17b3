"""Step guards: catch a frame that went wrong before anyone sees it (issue: stability).

One kernel scans the frame's result: non-finite numbers anywhere, a non-positive volume or
pressure, deformation speeds that cross too much of an edge per substep (the step is too large
for the mesh), and the spring residual. The solver rolls the frame back and retries it with
more substeps; if that cannot save it, it keeps the last good state and says what diverged.
"""
import warp as wp

from .types import Body

# forward only: nothing differentiates through the solver (halves the kernels' compile time)
wp.set_module_options({"enable_backward": False})

# verdict slots
NONFINITE_VERTICES = 0  # count
MAX_DEFORMATION_SPEED = 1  # m/s, |v - v_com| (spin is exact and excluded)
BAD_BODY = 2  # 1 if a body scalar is non-finite or non-physical
FLIPPED_CORNERS = 3  # triangle corners whose face normal turned by more than 90 deg in the frame
FINAL_STRAIN = 4  # max |L - L0| / L0 of the structural springs at the end of the frame


@wp.func
def finite3(a: wp.vec3):
    return wp.isfinite(a[0]) and wp.isfinite(a[1]) and wp.isfinite(a[2])


@wp.kernel
def check_frame(body: wp.array(dtype=Body), x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                x_before: wp.array(dtype=wp.vec3), body_before: wp.array(dtype=Body),
                face_offsets: wp.array(dtype=int),
                face_pair: wp.array(dtype=wp.vec2i), spring_offsets: wp.array(dtype=int),
                spring_other: wp.array(dtype=int), spring_index: wp.array(dtype=int),
                rest_length: wp.array(dtype=float), n_structural: int,
                verdict: wp.array(dtype=float)):
    i = wp.tid()
    b = body[0]
    # Strain of the final shape (the solver's own residual is taken inside the last iteration).
    strain = float(0.0)
    for e in range(spring_offsets[i], spring_offsets[i + 1]):
        s = spring_index[e]
        if s < n_structural:
            rest = rest_length[s] * float(b.rest_scale)
            strain = wp.max(strain, wp.abs(wp.length(x[i] - x[spring_other[e]]) - rest) / rest)
    if strain > 0.0:
        wp.atomic_max(verdict, FINAL_STRAIN, strain)
    # A triangle that folds over within one frame (its normal turns > 90 deg relative to the
    # body's own rotation): the step was too large for it. (Normals are translation invariant,
    # so the floating origin does not matter.)
    turn = wp.quat(b.orientation * wp.quat_inverse(body_before[0].orientation))
    flipped = float(0.0)
    for s in range(face_offsets[i], face_offsets[i + 1]):
        jk = face_pair[s]
        n_now = wp.cross(x[jk[0]] - x[i], x[jk[1]] - x[i])
        n_before = wp.quat_rotate(turn, wp.cross(x_before[jk[0]] - x_before[i], x_before[jk[1]] - x_before[i]))
        if wp.dot(n_now, n_before) < 0.0:
            flipped += 1.0
    if flipped > 0.0:
        wp.atomic_add(verdict, FLIPPED_CORNERS, flipped)
    if not (finite3(x[i]) and finite3(v[i])):
        wp.atomic_add(verdict, NONFINITE_VERTICES, 1.0)  # integer-valued: order cannot matter
    else:
        wp.atomic_max(verdict, MAX_DEFORMATION_SPEED, wp.length(v[i] - wp.vec3(b.com_velocity)))
    if i == 0:
        ok = wp.isfinite(b.moles) and wp.isfinite(b.volume) and wp.isfinite(b.pressure)
        ok = ok and wp.isfinite(b.angular_momentum[0] + b.angular_momentum[1] + b.angular_momentum[2])
        ok = ok and wp.isfinite(b.com[0] + b.com[1] + b.com[2])
        ok = ok and b.volume > wp.float64(0.0) and b.pressure > wp.float64(0.0)
        if not ok:
            verdict[BAD_BODY] = 1.0


class DivergenceError(RuntimeError):
    """A frame could not be made stable; the solver kept the state from before it."""
