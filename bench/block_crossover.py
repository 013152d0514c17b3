"""Where the one-block constraint loop (solver/block_loop.py) stops paying: ms per frame of the
timed scene (bench/scenes.py) with the block loop and with the multi-launch sequence, same sim,
CUDA graph on, for growing meshes. solver.block_loop_max_vertices is set from this.

--default-path times each mesh's default path instead, beside it the fused and the unfused
iteration, and up to FOLD_AB_MAX_BLOCKS blocks the fused iteration with its volume sums folded
into the consumers against condensed first (sim.fold_volume_sums, on up to solver.sim.FOLD_MAX_BLOCKS).

    python -m bench.block_crossover --device cuda [--meshes icosphere:3,icosphere:4,...] [--default-path]
"""
from __future__ import annotations

from pathlib import Path

from .common import bench_parser, log, make_sim, metadata, print_table, write_csv, write_json
from .scaling import steady_scene
from .scenes import timing_cfg

FOLD_AB_MAX_BLOCKS = 64  # --default-path: fold against condense up to this many blocks of 256

MESHES = "icosphere:3,icosphere:4,sphere:5000,sphere:8000,icosphere:5,sphere:20000,icosphere:6"


def measure(mesh: str, method: str, device: str, frames: int) -> dict:
    from . import perf

    cfg = timing_cfg(mesh, method, "geodesic", device)
    cfg["solver"]["block_loop_max_vertices"] = 10**9
    sim = make_sim(cfg)
    steady_scene(sim)
    out = {"mesh": mesh, "n_vertices": sim.n_vertices, "method": method}
    for block in (True, False):
        sim.block_loop = block
        t = perf.time_frames(sim, device, frames, warmup=10, per_frame=False)
        out["ms_block" if block else "ms_multi"] = t["ms_mean"]
    out["multi_over_block"] = out["ms_multi"] / out["ms_block"]
    return out


def measure_default(mesh: str, method: str, device: str, frames: int, block_max: int | None = None) -> dict:
    """ms per frame on the default path for the mesh (block loop or not, as configured; block_max
    sets solver.block_loop_max_vertices)."""
    from . import perf

    cfg = timing_cfg(mesh, method, "geodesic", device)
    if block_max is not None:
        cfg["solver"]["block_loop_max_vertices"] = block_max
    sim = make_sim(cfg)
    steady_scene(sim)
    t = perf.time_frames(sim, device, frames, warmup=10, per_frame=False)
    out = {"mesh": mesh, "n_vertices": sim.n_vertices, "method": method, "block_loop": sim.block_loop,
           "ms_default": t["ms_mean"], "spring_residual_end": sim.state().spring_residual,
           "ms_fused": None, "ms_unfused": None, "ms_fused_fold": None, "ms_fused_condense": None}
    if not sim.block_loop and wp_is_cuda(device):  # the fused and the unfused iteration side by side
        default = sim.fused
        out["ms_fused" if default else "ms_unfused"] = t["ms_mean"]
        sim.fused = not default
        out["ms_unfused" if default else "ms_fused"] = perf.time_frames(sim, device, frames, warmup=10,
                                                                         per_frame=False)["ms_mean"]
        sim.fused = default
        if sim.blocks <= FOLD_AB_MAX_BLOCKS:  # the fused iteration with the volume sums folded or condensed
            fold_default, sim.fused = sim.fold_volume_sums, True
            for fold in (True, False):
                sim.fold_volume_sums = fold
                out["ms_fused_fold" if fold else "ms_fused_condense"] = perf.time_frames(
                    sim, device, frames, warmup=10, per_frame=False)["ms_mean"]
            sim.fold_volume_sums, sim.fused = fold_default, default
    return out


def wp_is_cuda(device: str) -> bool:
    import warp as wp

    return wp.get_device(device).is_cuda


def main(argv=None) -> int:
    ap = bench_parser("block_crossover", __doc__, device="cuda", meshes=MESHES)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--default-path", action="store_true",
                    help="time only the default path of each mesh (a short scaling table)")
    ap.add_argument("--block-max", type=int, default=None, help="solver.block_loop_max_vertices for --default-path")
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    rows = []
    for mesh in args.meshes.split(","):
        for method in ("jacobi", "gauss_seidel"):
            if args.default_path:
                r = measure_default(mesh, method, args.device, args.frames, args.block_max)
                fused = (f", fused {r['ms_fused']:.3f} / unfused {r['ms_unfused']:.3f} ms/frame"
                         if r["ms_fused"] is not None else "")
                if r["ms_fused_fold"] is not None:
                    fused += (f"; fused, volume sums folded {r['ms_fused_fold']:.3f} / condensed "
                              f"{r['ms_fused_condense']:.3f} ms/frame")
                log(f"{mesh} N={r['n_vertices']} {method}: {r['ms_default']:.3f} ms/frame "
                    f"(block loop {'on' if r['block_loop'] else 'off'}, strain {r['spring_residual_end']:.3g}){fused}")
            else:
                r = measure(mesh, method, args.device, args.frames)
                log(f"{mesh} N={r['n_vertices']} {method}: block {r['ms_block']:.3f} ms, multi-launch "
                    f"{r['ms_multi']:.3f} ms -> x{r['multi_over_block']:.2f}")
            rows.append(r)
    cols = (["ms_default", "ms_fused", "ms_unfused", "ms_fused_fold", "ms_fused_condense", "block_loop",
             "spring_residual_end"] if args.default_path
            else ["ms_block", "ms_multi", "multi_over_block"])
    print_table(rows, ["mesh", "n_vertices", "method"] + cols, "block loop:")
    meta = metadata(args.device, False)
    tag = args.device.split(":")[0] + ("_default" if args.default_path else "")
    write_csv(Path(args.out), f"block_crossover_{tag}", meta, rows)
    write_json(Path(args.out), f"block_crossover_{tag}", meta, {"rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
