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
FLIPPED_FACES = 3  # triangles whose normal turned by more than 90 deg in the frame
FINAL_STRAIN = 4  # max |L - L0| / L0 of the structural springs at the end of the frame


@wp.func
def finite3(a: wp.vec3):
    return wp.isfinite(a[0]) and wp.isfinite(a[1]) and wp.isfinite(a[2])


@wp.func
def raise_max(verdict: wp.array2d(dtype=float), lane: int, slot: int, value: float):
    """verdict[lane, slot] = max(it, value); the atomic only where it could raise the max (the
    max only grows, so a stale read can only let an atomic through, never skip one that
    matters), so a GPU's threads do not all queue on one address."""
    if value > verdict[lane, slot]:
        wp.atomic_max(verdict, lane, slot, value)


@wp.kernel
def check_frame(body: wp.array(dtype=Body), x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                x_before: wp.array(dtype=wp.vec3), body_before: wp.array(dtype=Body),
                faces: wp.array(dtype=wp.vec3i), springs: wp.array(dtype=wp.vec2i),
                rest_length: wp.array(dtype=float), n_structural: int, lane: int, lanes: int,
                verdict: wp.array2d(dtype=float)):
    """Thread t checks structural spring t, triangle t and vertex t (those that exist: launched
    over the largest count), so each is checked once (a gather over each vertex's springs and
    triangles saw each from every end: 2.9 ms of a 20k-vertex frame on one CPU thread). A
    launch covers t = lane, lane + lanes, ... and writes row `lane` of the verdict: CPU threads
    each launch one lane (their atomics are plain read-modify-writes; interleaved, each gets an
    even share of vertices, triangles and springs); a GPU launches lane 0 of 1."""
    t = wp.tid() * lanes + lane
    b = body[0]
    if t < n_structural:  # the final shape's strain (the solver's own residual is taken inside the last iteration)
        ab = springs[t]
        rest = rest_length[t] * float(b.rest_scale)
        raise_max(verdict, lane, FINAL_STRAIN, wp.abs(wp.length(x[ab[0]] - x[ab[1]]) - rest) / rest)
    if t < faces.shape[0]:
        # A triangle that folds over within one frame (its normal turns > 90 deg relative to the
        # body's own rotation): the step was too large for it. (Normals are translation
        # invariant, so the floating origin does not matter.)
        f = faces[t]
        turn = wp.quat(b.orientation * wp.quat_inverse(body_before[0].orientation))
        n_now = wp.cross(x[f[1]] - x[f[0]], x[f[2]] - x[f[0]])
        n_before = wp.quat_rotate(turn, wp.cross(x_before[f[1]] - x_before[f[0]], x_before[f[2]] - x_before[f[0]]))
        if wp.dot(n_now, n_before) < 0.0:
            wp.atomic_add(verdict, lane, FLIPPED_FACES, 1.0)  # integer-valued: order cannot matter
    if t < x.shape[0]:
        if not (finite3(x[t]) and finite3(v[t])):
            wp.atomic_add(verdict, lane, NONFINITE_VERTICES, 1.0)
        else:
            raise_max(verdict, lane, MAX_DEFORMATION_SPEED, wp.length(v[t] - wp.vec3(b.com_velocity)))
    if t == 0:
        ok = wp.isfinite(b.moles) and wp.isfinite(b.volume) and wp.isfinite(b.pressure)
        ok = ok and wp.isfinite(b.angular_momentum[0] + b.angular_momentum[1] + b.angular_momentum[2])
        ok = ok and wp.isfinite(b.com[0] + b.com[1] + b.com[2])
        ok = ok and b.volume > wp.float64(0.0) and b.pressure > wp.float64(0.0)
        if not ok:
            verdict[lane, BAD_BODY] = 1.0


class DivergenceError(RuntimeError):
    """A frame could not be made stable; the solver kept the state from before it."""
