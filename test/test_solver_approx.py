"""solver.approx (approximate square root and division on a GPU, exact on the CPU).

Reference: IEEE sqrt and division in float64. On the CPU both fall back to the exact float32
operation, so they must equal NumPy's float32 results bit for bit (what keeps CPU trajectories
unchanged). On a GPU PTX bounds them: sqrt.approx.f32 within ~2^-23 relative, div.approx.f32
within 2 ulp for divisors in [2^-126, 2^126]; we allow 4 ulp (2^-21) relative to float64.
"""
import numpy as np
import warp as wp

from solver.approx import length_approx, sqrt_approx
from solver_scenes import TEST_DEVICE

wp.config.quiet = True


@wp.kernel
def approx_ops(a: wp.array(dtype=float), b: wp.array(dtype=float), d: wp.array(dtype=wp.vec3),
               root: wp.array(dtype=float), quotient: wp.array(dtype=float), length: wp.array(dtype=float)):
    i = wp.tid()
    root[i] = sqrt_approx(a[i])
    quotient[i] = wp.div_approx(a[i], b[i])
    length[i] = length_approx(d[i])


def run(n: int = 4096):
    rng = np.random.default_rng(5)
    # the operands the solver divides by: lengths, masses, compliance sums over many decades
    a = (10.0 ** rng.uniform(-12, 6, n)).astype(np.float32)
    b = (10.0 ** rng.uniform(-12, 6, n)).astype(np.float32)
    d = (rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-6, 2, (n, 1))).astype(np.float32)
    out = [wp.zeros(n, dtype=float, device=TEST_DEVICE) for _ in range(3)]
    wp.launch(approx_ops, n, inputs=[wp.array(a, device=TEST_DEVICE), wp.array(b, device=TEST_DEVICE),
                                     wp.array(d, dtype=wp.vec3, device=TEST_DEVICE)], outputs=out, device=TEST_DEVICE)
    return a, b, d, [o.numpy() for o in out]


def test_approx_matches_ieee():
    a, b, d, (root, quotient, length) = run()
    d2 = np.float32(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + np.float32(d[:, 2] * d[:, 2])  # wp.dot's order
    if TEST_DEVICE == "cpu":  # exact fallbacks: bitwise float32 IEEE
        np.testing.assert_array_equal(root, np.sqrt(a))
        np.testing.assert_array_equal(quotient, a / b)
        np.testing.assert_array_equal(length, np.sqrt(d2.astype(np.float32)))
    tol = 2.0 ** -21
    for got, ref in ((root, np.sqrt(a.astype(np.float64))), (quotient, a.astype(np.float64) / b),
                     (length, np.linalg.norm(d.astype(np.float64), axis=1))):
        rel = np.abs(got - ref) / ref
        assert rel.max() < tol, rel.max()
