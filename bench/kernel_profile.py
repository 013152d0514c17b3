"""Where a frame's GPU time goes: each kernel's device time (CUDA events around every launch,
wp.timing_begin) per frame of the timed scene (bench/scenes.py), beside the frame time with the
CUDA graph. The difference between the graph's frame time and the kernels' summed time is what
the launches and their gaps cost.

    python -m bench.kernel_profile --device cuda [--meshes icosphere:4,sphere:100000] [--out DIR]

Writes kernel_profile_<device>.json / .csv. CUDA only (CPU kernels have no device timer).
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from .common import bench_parser, init_cuda_only, log, make_sim, metadata, write_csv, write_json
from .scaling import steady_scene
from .scenes import timing_cfg


def profile(mesh: str, method: str, fused: bool, device: str, frames: int = 20) -> tuple[list[dict], dict]:
    import warp as wp

    from . import perf

    cfg = timing_cfg(mesh, method, "geodesic", device, graph=True)
    cfg["solver"]["fused_iterations"] = fused
    sim = make_sim(cfg)
    steady_scene(sim)
    graph_ms = perf.time_frames(sim, device, 200, warmup=10, per_frame=False)["ms_mean"]
    sim.cfg.solver.cuda_graph = False
    for _ in range(3):
        sim.step()
    wp.synchronize_device(device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMSET | wp.TIMING_MEMCPY)
    for _ in range(frames):
        sim.step()
    results = wp.timing_end()
    per = defaultdict(lambda: [0, 0.0])
    for r in results:
        per[r.name][0] += 1
        per[r.name][1] += r.elapsed
    rows = [{"mesh": mesh, "n_vertices": sim.n_vertices, "method": method, "fused": fused, "kernel": name,
             "launches_per_frame": c / frames, "us_per_frame": 1e3 * t / frames,
             "us_per_launch": 1e3 * t / c} for name, (c, t) in per.items()]
    rows.sort(key=lambda r: -r["us_per_frame"])
    busy = sum(r["us_per_frame"] for r in rows)
    launches = sum(r["launches_per_frame"] for r in rows)
    summary = {"mesh": mesh, "n_vertices": sim.n_vertices, "method": method, "fused": fused,
               "graph_ms_per_frame": graph_ms, "kernel_busy_ms_per_frame": busy / 1e3,
               "launches_per_frame": launches,
               "gap_us_per_launch": (1e3 * graph_ms - busy) / max(launches, 1)}
    return rows, summary


def main(argv=None) -> int:
    ap = bench_parser("kernel_profile", __doc__, device="cuda", meshes="icosphere:4,sphere:100000,sphere:1000000")
    ap.add_argument("--methods", default="jacobi:fused,jacobi,gauss_seidel")
    args = ap.parse_args(argv)
    if not init_cuda_only(args.device, "kernel_profile", "no device timer on the CPU"):
        return 1
    rows, summaries = [], []
    for mesh in args.meshes.split(","):
        for spec in args.methods.split(","):
            method, _, tag = spec.partition(":")
            r, s = profile(mesh, method, tag == "fused", args.device)
            rows += r
            summaries.append(s)
            log(f"{mesh} {spec}: graph {s['graph_ms_per_frame']:.3f} ms/frame, kernels busy "
                f"{s['kernel_busy_ms_per_frame']:.3f} ms in {s['launches_per_frame']:.0f} launches "
                f"(gap {s['gap_us_per_launch']:.2f} us/launch)")
            for k in r[:8]:
                log(f"    {k['kernel']:<40} x{k['launches_per_frame']:<5.0f} {k['us_per_frame']:8.1f} us "
                    f"({k['us_per_launch']:.2f} us each)")
    meta = metadata(args.device, False)
    out = Path(args.out)
    write_csv(out, f"kernel_profile_{args.device.split(':')[0]}", meta, rows)
    write_json(out, f"kernel_profile_{args.device.split(':')[0]}", meta, {"summary": summaries, "kernels": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
