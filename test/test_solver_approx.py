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
    # the operands the solver divides by and roots: lengths, masses, compliance sums, and the drag's
    # squared face areas (~2e-14 m^4 on a 1M-vertex balloon) and their products with speeds squared
    a = (10.0 ** rng.uniform(-24, 6, n)).astype(np.float32)
    b = (10.0 ** rng.uniform(-20, 6, n)).astype(np.float32)
    d = (rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-6, 2, (n, 1))).astype(np.float32)
    out = [wp.zeros(n, dtype=float, device=TEST_DEVICE) for _ in range(3)]
    wp.launch(approx_ops, n, inputs=[wp.array(a, device=TEST_DEVICE), wp.array(b, device=TEST_DEVICE),
                                     wp.array(d, dtype=wp.vec3, device=TEST_DEVICE)], outputs=out, device=TEST_DEVICE)
    return a, b, d, [o.numpy() for o in out]


def test_approx_matches_ieee():
    a, b, d, (root, quotient, length) = run()
    d2 = (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]  # float32, wp.dot's order
    if TEST_DEVICE == "cpu":  # exact fallbacks: bitwise float32 IEEE
        np.testing.assert_array_equal(root, np.sqrt(a))
        np.testing.assert_array_equal(quotient, a / b)
        np.testing.assert_array_equal(length, np.sqrt(d2))
    tol = 2.0 ** -21
    for got, ref in ((root, np.sqrt(a.astype(np.float64))), (quotient, a.astype(np.float64) / b),
                     (length, np.linalg.norm(d.astype(np.float64), axis=1))):
        rel = np.abs(got - ref) / ref
        assert rel.max() < tol, rel.max()


SPRING_KERNELS = ("project_springs_fused", "project_springs_split", "project_springs_colour",
                  "project_springs_serial", "project_springs_predicted", "project_springs_split_predicted")


def test_spring_kernels_compile_to_approximate_arithmetic(tmp_path):
    """What the GPU runs, checked without one: solver.constraints compiled to PTX for sm_90 by
    Warp's bundled NVRTC. Every spring kernel uses div.approx / sqrt.approx and no IEEE float32
    division or square root (whose slow-path calls would keep each spring's loads waiting:
    scripts/sass_report.py). The float64 divisions of the volume step stay exact."""
    import re

    import solver.constraints  # noqa: F401 (registers the module's kernels)

    wp.compile_aot_module("solver.constraints", arch=90, module_dir=str(tmp_path), use_ptx=True)
    (ptx,) = tmp_path.glob("*.ptx")
    entries = {e.split("(", 1)[0].strip(): e for e in re.split(r"\.entry\s+", ptx.read_text(errors="replace"))[1:]}
    for kernel in SPRING_KERNELS:
        (body,) = [e for name, e in entries.items() if re.match(kernel + "_[0-9a-f]+_", name) and "forward" in name]
        assert "div.approx.f32" in body and "sqrt.approx" in body, kernel
        assert "div.rn.f32" not in body and "sqrt.rn.f32" not in body, kernel
    # and the check can tell: a kernel that keeps IEEE float32 divisions (the area floor) shows them
    (floor,) = [e for name, e in entries.items() if name.startswith("area_floor_") and "forward" in name]
    assert "div.rn.f32" in floor
