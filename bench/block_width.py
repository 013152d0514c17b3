"""Is the one-block substep (solver/block_loop.py) slow on a GPU because of its size? Times it
with blocks of 256, 512 and 1024 threads (each compiled with launch_bounds of its width, so a
narrower block gets more registers a thread) and with 1024 threads spilling registers to shared
memory, and reads each compiled kernel's registers and local (spill) bytes from the driver.

    python -m bench.block_width --device cuda [--meshes icosphere:3,icosphere:4]
"""
from __future__ import annotations

import ctypes
from pathlib import Path

from .common import bench_parser, init_cuda_only, log, make_sim, metadata, print_table, write_csv, write_json
from .scaling import steady_scene
from .scenes import timing_cfg

VARIANTS = [  # (name, threads, extra wp.kernel options)
    ("w1024", 1024, {}),
    ("w1024_smem_spill", 1024, {"enable_cuda_smem_spilling": True}),
    ("w512", 512, {}),
    ("w256", 256, {}),
]


def kernel_attributes(kernel, device, width: int) -> dict:
    """Registers a thread and local (spill) bytes of a loaded CUDA kernel, from the driver. The
    module is looked up by the block width it was loaded for (Module.get_kernel_hooks finds only
    the default width of 256: the wider rows of session 6's H100 run read nothing)."""
    import warp as wp

    try:
        cuda = ctypes.CDLL("libcuda.so.1")
        dev = wp.get_device(device)
        hooks = kernel.module.execs[(dev.context, width)].get_kernel_hooks(kernel)
        out = {}
        for name, attr in (("registers", 4), ("local_bytes", 3), ("max_threads", 0)):
            v = ctypes.c_int(0)
            rc = cuda.cuFuncGetAttribute(ctypes.byref(v), attr, ctypes.c_void_p(hooks.forward))
            out[name] = v.value if rc == 0 else None
        return out
    except Exception as e:  # a diagnostic only: report, do not fail the timing
        return {"attributes_error": repr(e)}


def measure(mesh: str, method: str, device: str, frames: int) -> list[dict]:
    import warp as wp

    from solver import block_loop

    from . import perf

    original = block_loop.solve_substep
    rows = []
    try:
        for name, width, options in VARIANTS:
            k = wp.kernel(original.func, launch_bounds=width, module="unique", enable_backward=False, **options)
            block_loop.solve_substep = k  # BalloonSim._substep looks it up at each launch
            cfg = timing_cfg(mesh, method, "geodesic", device)
            cfg["solver"]["block_loop_max_vertices"] = 10**9
            sim = make_sim(cfg)
            sim.block_loop, sim.block_loop_width = True, width  # (on CUDA Jacobi's default is multi-launch)
            steady_scene(sim)
            t = perf.time_frames(sim, device, frames, warmup=10, per_frame=False)
            row = {"mesh": mesh, "n_vertices": sim.n_vertices, "method": method, "variant": name,
                   "threads": width, "ms_frame": t["ms_mean"], "spring_residual_end": sim.state().spring_residual}
            row.update(kernel_attributes(k, device, width))
            rows.append(row)
            log(f"{mesh} N={sim.n_vertices} {method} {name}: {t['ms_mean']:.3f} ms/frame, "
                f"{row.get('registers')} registers, {row.get('local_bytes')} B local")
    finally:
        block_loop.solve_substep = original
    return rows


def main(argv=None) -> int:
    ap = bench_parser("block_width", __doc__, device="cuda", meshes="icosphere:3,icosphere:4")
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args(argv)
    if not init_cuda_only(args.device, "block_width", "block widths and registers are a GPU question"):
        return 1
    rows = []
    for mesh in args.meshes.split(","):
        for method in ("jacobi", "gauss_seidel"):
            rows += measure(mesh, method, args.device, args.frames)
    print_table(rows, ["mesh", "n_vertices", "method", "variant", "ms_frame", "registers", "local_bytes"],
                "block loop by width:")
    meta = metadata(args.device, False)
    write_csv(Path(args.out), "block_width", meta, rows)
    write_json(Path(args.out), "block_width", meta, {"rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
