"""Does the GPU hold too few threads of the hot kernels? Register caps, timed side by side.

The Jacobi spring pass compiles to 48 registers a thread and the volume gather to 38
(`python scripts/sass_report.py solver.constraints`, sm_90). An H100 multiprocessor has 64k
registers, so blocks of 256 such threads fit 5 (springs) or 6 (volume) at a time: 1280 or 1536
of the 2048 threads it could hold. A pass that waits on loads hides that wait with other
threads' work, so more resident threads may finish it sooner, unless a capped kernel spills to
local memory. `launch_bounds=(256, K)` asks the compiler for at most 65536 / (256 K) registers:
K = 6 -> 40, K = 8 -> 32 (full occupancy). Warp's grid-stride loop around each kernel body
costs registers too; `grid_stride=False` (lean) drops it.

Each variant is the solver's own kernel function compiled again with the cap (same code, same
arithmetic: outputs are checked bit for bit against the uncapped kernel), timed two ways:
  kernel  us a launch inside a CUDA graph of back-to-back launches, on the sim's arrays;
  frame   ms a frame of the timed scene (bench/scenes.py, CUDA graph) with the capped kernels
          swapped into the solver module, interleaved rounds (median of each).

    python -m bench.occupancy --device cuda [--meshes icosphere:4,sphere:100000,sphere:1000000] [--out DIR]
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import warp as wp

from .common import bench_parser, init_cuda_only, log, make_sim, metadata, write_json
from .scaling import steady_scene
from .scenes import timing_cfg
from .spring_variants import graph_time

# name -> (blocks of TILE threads a multiprocessor must fit, or None: the compiler's choice; grid-stride loop)
CAPS = {"default": (None, True), "lb6": (6, True), "lb8": (8, True), "lean": (None, False), "lean_lb8": (8, False)}
KERNELS = ("project_springs_fused", "project_springs_split", "volume_partials")


def capped(kernel, cap: str):
    """`kernel` compiled again with __launch_bounds__(TILE, blocks) and / or without Warp's
    grid-stride loop (grid_stride=False: one element a thread, fewer registers; the solver never
    caps a launch's block count, which that forbids), in a module of its own."""
    from solver.reduce import TILE

    blocks, stride = CAPS[cap]
    if cap == "default":
        return kernel
    return wp.kernel(kernel.func, launch_bounds=(TILE, blocks) if blocks else None, grid_stride=stride,
                     module="unique", enable_backward=False, name=f"{kernel.func.__name__}_{cap}")


def variants():
    from solver import constraints

    return {name: {k: capped(getattr(constraints, name), k) for k in CAPS} for name in KERNELS}


TABLE = variants()  # built on import, so scripts/sass_report.py bench.occupancy reads their registers


def kernel_rows(mesh: str, device: str, table: dict) -> dict:
    """us a launch of each kernel and cap, on the state of a stepped sim with noise added."""
    from solver import constraints
    from solver.reduce import TILE, n_blocks

    sim = make_sim(timing_cfg(mesh, "jacobi", "geodesic", device))
    steady_scene(sim)
    sim.step()
    n = sim.n_vertices
    rng = np.random.default_rng(0)
    p_in, p_out = sim.p
    p_in.assign(sim.x.numpy() + rng.normal(0.0, 1e-4, (n, 3)).astype(np.float32))
    l_in, l_out = sim.lam
    sums, count = sim._volume_partials(p_in)  # a volume step pending, as in every pass but the first
    inv_h2 = 3600.0
    model = [sim.params, inv_h2, sim.d_inv_mass, sim.d_spring_rows, sim.d_spring_other, sim.d_spring_index,
             sim.d_rest_length, sim.d_jacobi_scale]
    vol_lam = wp.zeros(4, dtype=wp.float64, device=device)
    res = wp.zeros(1, dtype=float, device=device)
    state = [sim.body, p_in, sim.grad, sums, count, vol_lam, 0, l_in]
    grad = wp.zeros_like(sim.grad)
    parts = wp.zeros_like(sim.volume_partials)
    launches = {
        "project_springs_fused": lambda k: wp.launch(k, (sim.blocks, TILE), block_dim=TILE, device=device,
                                                     inputs=model + [TILE, 0] + state, outputs=[p_out, l_out, res]),
        "project_springs_split": lambda k: wp.launch(k, (n_blocks(n, constraints.SPLIT_VERTICES), TILE),
                                                     block_dim=TILE, device=device, inputs=model + [0] + state,
                                                     outputs=[p_out, l_out, res]),
        "volume_partials": lambda k: wp.launch(k, (sim.blocks, TILE), block_dim=TILE, device=device,
                                               inputs=[sim.d_inv_mass, sim.d_ring_offsets, sim.d_ring, TILE,
                                                       sim.body, p_in], outputs=[grad, parts]),
    }
    outputs = {"project_springs_fused": (p_out, l_out), "project_springs_split": (p_out, l_out),
               "volume_partials": (grad, parts)}
    rows, same = {}, {}
    for name, by_cap in table.items():
        if name == "project_springs_split" and not sim.jacobi_split:
            continue  # the sim runs the split pass only on small meshes
        ref = None
        for cap, k in by_cap.items():
            rows[f"{name}/{cap}"] = graph_time(device, lambda: launches[name](k))
            for a in outputs[name]:
                a.zero_()
            launches[name](k)
            got = [a.numpy().copy() for a in outputs[name]]
            if ref is None:
                ref = got
            else:
                same[f"{name}/{cap}"] = all(np.array_equal(x, y) for x, y in zip(got, ref))
    return {"n_vertices": n, "us_per_launch": rows, "bitwise_same_as_default": same}


def frame_rows(mesh: str, device: str, table: dict, rounds: int, frames: int) -> dict:
    """ms a frame with each cap swapped into solver.constraints (all three kernels at once)."""
    from solver import constraints

    from . import perf

    keep = {name: getattr(constraints, name) for name in KERNELS}
    sims = {}
    for cap in CAPS:
        for name in KERNELS:
            setattr(constraints, name, table[name][cap])
        sim = make_sim(timing_cfg(mesh, "jacobi", "geodesic", device))
        steady_scene(sim)
        perf.time_frames(sim, device, 5, warmup=5, per_frame=False)  # capture the graph with these kernels
        sims[cap] = sim
    for name, k in keep.items():
        setattr(constraints, name, k)
    times = {cap: [] for cap in CAPS}
    for _ in range(rounds):
        for cap, sim in sims.items():
            times[cap].append(perf.time_frames(sim, device, frames, warmup=3, per_frame=False)["ms_mean"])
    return {f"frame/{cap}": float(np.median(t)) for cap, t in times.items()}


def main(argv=None) -> int:
    ap = bench_parser("occupancy", __doc__, device="cuda", meshes="icosphere:4,sphere:100000,sphere:1000000")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args(argv)
    if not init_cuda_only(args.device, "occupancy", "launch bounds and graphs are CUDA's"):
        return 1
    table = TABLE
    results = []
    for mesh in args.meshes.split(","):
        r = {"mesh": mesh, **kernel_rows(mesh, args.device, table)}
        r["ms_per_frame"] = frame_rows(mesh, args.device, table, args.rounds, args.frames)
        results.append(r)
        log(f"{mesh} N={r['n_vertices']}: " + ", ".join(f"{k} {v:.2f}" for k, v in r["us_per_launch"].items())
            + " us/launch; " + ", ".join(f"{k} {v:.3f}" for k, v in r["ms_per_frame"].items()) + " ms/frame; bitwise: "
            + ", ".join(f"{k} {v}" for k, v in r["bitwise_same_as_default"].items()))
    write_json(Path(args.out), f"occupancy_{args.device.split(':')[0]}", metadata(args.device, False),
               {"caps": {k: {"min_blocks": b, "grid_stride": g} for k, (b, g) in CAPS.items()}, "results": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
