"""The GPU's approximate square root (and how we use wp.div_approx), exact on the CPU.

An IEEE division or square root on a GPU is a fast sequence plus a branch to a slow-path
subroutine (denormals, overflow); the compiler cannot move a load across that call, so a loop
over a vertex's springs reads its operands in rounds, one per call (scripts/sass_report.py:
`LLL M C LLL M C L M C` a spring). `div.approx.f32` (2 ulp) and `sqrt.approx.ftz.f32`
(relative error ~2^-23) have no call, and the whole loop's loads can be issued together.
Warp has the division (`wp.div_approx`, a builtin of kernels only); this adds the square root.
On the CPU both fall back to the exact operation, so CPU trajectories are bitwise unchanged.
Used where the operands are lengths, masses, compliance sums and, in the drag, squared face areas
(~2e-14 m^4 on a 1M-vertex balloon) and area^2 x speed^2: a divisor above 2^126 (which no sane
compliance gives) would make div.approx return 0, one below 2^-126 (~1e-38) overflow; a length
below ~1e-19 m flushes to 0. The solver's guards keep every operand far inside (1e-12 m for
lengths, 1e-30 m^4 for a squared area).
"""
import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func_native("""
#if defined(__CUDA_ARCH__)
    float r;
    asm("sqrt.approx.ftz.f32 %0, %1;" : "=f"(r) : "f"(x));
    return r;
#else
    return sqrtf(x);
#endif
""")
def sqrt_approx(x: float) -> float:
    """sqrt(x): sqrt.approx.ftz.f32 on a GPU (no slow path), sqrtf on the CPU."""
    ...


@wp.func
def length_approx(d: wp.vec3):
    """|d| (wp.length's operand order: sqrt(dot(d, d)))."""
    return sqrt_approx(wp.dot(d, d))
