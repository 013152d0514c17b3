"""Part 1: frame time against mesh size, for both spring methods, CUDA graph on/off, geodesic
and uniform ("simple PBD") reaction, with memory per vertex, memory-traffic roofline and the
fitted growth exponent.
"""
from __future__ import annotations

import gc
import time

import numpy as np

from . import perf
from .common import (log, make_sim, positions_finite, print_table, sim_device_bytes, solver_has, write_csv,
                     write_json)
from .scenes import TIMING_ITERATIONS, TIMING_SUBSTEPS, scaling_meshes, timing_cfg

_MEASURED: dict = {}  # (mesh path, method, reaction) -> rows (one per CUDA-graph setting)


def frames_for(ctx) -> dict:
    if ctx.is_cuda:
        return {"fixed": 200 if ctx.quick else 500}
    if ctx.quick:
        return {"target_s": 0.8, "lo": 10, "hi": 500}
    return {"fixed": 500}


def steady_scene(sim) -> None:
    """The timed scene: gas held at 3000 Pa by the regulator, a 2 m/s wind, outlet closed. Every
    kernel of the full model runs each substep (the geodesic reaction with zero thrust costs the
    same). A released jet at 1 substep diverges from ~10k vertices on; this scene stays finite
    longer (Gauss-Seidel: all sizes over 500 H100 frames; Jacobi: up to 10k), and the `finite`
    column says which timings ran on a finite state. Accuracy is the accuracy part's business."""
    sim.hold_pressure(3000.0)
    sim.set_wind((2.0, 0.0, 0.0))


def stepped_scene(mesh: str, device: str, method: str, frames: int = 5):
    """A sim of the timed scene (no graph) after `frames` frames, so the velocities and the spin
    are the scene's: what the benches of one kernel alone launch their variants on
    (bench.drag_pass, bench.force_pass, bench.volume_pass)."""
    sim = make_sim(timing_cfg(mesh, method, "geodesic", device, graph=False))
    steady_scene(sim)
    for _ in range(frames):
        sim.step()
    return sim


def measure(ctx, mesh: dict, method: str, reaction: str, graph_modes=None, guards: bool = False) -> list[dict]:
    """Time one (mesh, method, reaction) on ctx.device; CUDA: graph on, then off on the same sim."""
    key = (mesh["path"], method, reaction, guards)
    if key in _MEASURED:
        return _MEASURED[key]
    import warp as wp

    dev = ctx.device
    # (CUDA graph, fused iterations): unfused with the graph, without it, then the fused
    # iterations (solver.fused_iterations, the GPU default since session 5) for the fusion ratio
    # (Jacobi up to solver.predicted_volume_max_vertices: fused includes the predicted volume step).
    # (CUDA graph, fused, block loop): block loop None = the sim's default for the mesh
    # (solver.block_loop_max_vertices); where that is the one-launch loop, one more row times the
    # multi-launch sequence with the graph for the block loop's ratio (fused rows are multi-launch).
    graph_modes = graph_modes or ([True, False, (True, True, False), (True, False, False)] if ctx.is_cuda else [False])
    graph_modes = [m if isinstance(m, tuple) else (m, False, None) for m in graph_modes]
    cfg = timing_cfg(mesh["path"], method, reaction, dev, graph=graph_modes[0][0], fill_holes=mesh["fill_holes"],
                     guards=guards)
    pool0 = None
    if ctx.is_cuda and wp.is_mempool_enabled(dev):
        wp.synchronize_device(dev)
        pool0 = wp.get_mempool_used_mem_current(dev)
    t0 = time.perf_counter()
    sim = make_sim(cfg)
    t_build = time.perf_counter() - t0
    pool = None
    if pool0 is not None:
        wp.synchronize_device(dev)
        pool = wp.get_mempool_used_mem_current(dev) - pool0
    steady_scene(sim)
    t0 = time.perf_counter()
    sim.step()  # kernel load, geodesics, graph capture
    perf.sync(dev)
    t_first = time.perf_counter() - t0
    nbytes = sim_device_bytes(sim)
    traffic = perf.traffic(sim)
    fr = frames_for(ctx)
    rows = []
    block_default = getattr(sim, "block_loop", False)
    for k, (graph, fused, block) in enumerate(graph_modes):
        reference = block is False and not fused  # the explicit multi-launch mode
        if reference and not block_default:
            continue  # the default row is the multi-launch sequence already
        block = block_default if block is None else block
        sim.cfg.solver.cuda_graph = graph  # read by step() each frame; no other state depends on it
        if hasattr(sim, "fused"):
            sim.fused = fused
        if hasattr(sim, "block_loop"):
            sim.block_loop = block
        warm = 10 if k == 0 else 5
        if guards:  # frames may be redone several times: a short loop
            frames, warm = (100 if sim.n_vertices < 200_000 else 50) if ctx.is_cuda else 10, 3
        elif "fixed" in fr:
            frames = fr["fixed"]
        else:
            for _ in range(warm):
                sim.step()
            frames, _ = perf.adaptive_frames(sim, dev, fr["target_s"], fr["lo"], fr["hi"])
            warm = 0
        rej0 = getattr(sim, "rejections", 0)
        try:
            t = perf.time_frames(sim, dev, frames, warmup=warm)
        except Exception as exc:  # DivergenceError with guards on: nothing left to time
            log(f"  {mesh['name']} {method} {reaction} guards={guards}: {type(exc).__name__}: {exc}")
            rows.append({"mesh": mesh["name"], "n_vertices": sim.n_vertices, "method": method,
                         "reaction": reaction, "guards": "on" if guards else "off",
                         "cuda_graph": (("on" if graph else "off") if ctx.is_cuda else "n/a"),
                         "error": f"{type(exc).__name__}: {exc}"[:300]})
            break
        rejected = getattr(sim, "rejections", 0) - rej0
        st = sim.state() if k == 0 else None
        finite = positions_finite(sim)
        ms = t["ms_mean"]
        its = TIMING_ITERATIONS * TIMING_SUBSTEPS
        row = {
            "mesh": mesh["name"], "n_vertices": sim.n_vertices, "n_faces": sim.n_faces,
            "n_springs": traffic["n_springs"], "n_colours": traffic["n_colours"],
            "method": method, "reaction": reaction,
            "cuda_graph": (("on" if graph else "off") if ctx.is_cuda else "n/a"),
            "fused": "on" if fused else "off",
            "block_loop": "on" if block else "off",
            # the multi-launch sequence timed beside a default that is the block loop
            "reference": "multi-launch" if reference else "",
            "guards": "on" if guards else "off",
            "iterations": TIMING_ITERATIONS, "substeps": TIMING_SUBSTEPS,
            "frames": t["frames"], "ms_mean": ms, "ms_sync_mean": t["ms_sync_mean"],
            "ms_sync_p50": t["ms_sync_p50"], "ms_sync_p95": t["ms_sync_p95"],
            "us_per_iteration": 1e3 * ms / its,
            "vertex_iterations_per_s": sim.n_vertices * its / (ms * 1e-3),
            "bytes_device": nbytes, "bytes_per_vertex": nbytes / sim.n_vertices,
            "mempool_bytes": pool, "build_s": t_build, "first_frame_s": t_first,
            "geodesic_method": cfg["forces"]["geodesic_method"] if reaction == "geodesic" else "",
            "finite": finite, "rejected_frames_per_frame": rejected / (2 * t["frames"] + t["warmup_frames"]),
            "spring_residual_end": (st.spring_residual if st is not None else None),
            **{k2: traffic[k2] for k2 in ("bytes_iter_access", "bytes_iter_compulsory",
                                          "bytes_frame_access", "bytes_frame_compulsory")},
        }
        rows.append(row)
        log(f"  {mesh['name']:>16} N={sim.n_vertices:>7} {method:>12} {reaction:>8} graph={row['cuda_graph']:>3}"
            f" fused={row['fused']:>3} block={row['block_loop']:>3}{' guards' if guards else ''}: "
            f"{ms:8.3f} ms/frame (sync'd mean {t['ms_sync_mean']:.3f}, p95 {t['ms_sync_p95']:.3f}; "
            f"{t['frames']} frames) {row['us_per_iteration']:.1f} us/iter, {row['bytes_per_vertex']:.0f} B/vertex"
            + ("" if finite else "  ** NOT FINITE **"))
    del sim
    gc.collect()
    _MEASURED[key] = rows
    return rows


def measure_rigid(ctx, mesh: dict) -> list[dict]:
    """solver.fidelity 'rigid' (one rigid body on the host, no shell) on the same scene."""
    cfg = timing_cfg(mesh["path"], "gauss_seidel", "uniform", ctx.device, fill_holes=mesh["fill_holes"])
    cfg["solver"]["fidelity"] = "rigid"
    try:
        sim = make_sim(cfg)
        steady_scene(sim)
        for _ in range(5):
            sim.step()
        frames, _ = perf.adaptive_frames(sim, "cpu", 0.5 if ctx.quick else 2.0, 10, 500)
        t = perf.time_frames(sim, "cpu", frames, warmup=0)
    except Exception as exc:
        return [{"mesh": mesh["name"], "method": "rigid", "fidelity": "rigid", "error": f"{type(exc).__name__}: {exc}"[:300]}]
    ms = t["ms_mean"]
    log(f"  {mesh['name']:>16} N={sim.n_vertices:>7} rigid fidelity (host): {ms:.3f} ms/frame")
    return [{"mesh": mesh["name"], "n_vertices": sim.n_vertices, "n_faces": sim.n_faces, "method": "rigid",
             "reaction": "uniform", "cuda_graph": "n/a", "guards": "off", "fidelity": "rigid",
             "iterations": TIMING_ITERATIONS, "substeps": TIMING_SUBSTEPS, "frames": t["frames"], "ms_mean": ms,
             "ms_sync_mean": t["ms_sync_mean"], "ms_sync_p50": t["ms_sync_p50"], "ms_sync_p95": t["ms_sync_p95"],
             "finite": positions_finite(sim)}]


def add_roofline(rows: list[dict], bandwidth_GBps: float) -> None:
    for r in rows:
        if r.get("ms_mean") and "bytes_frame_access" in r:
            r.update(perf.roofline(r, r["ms_mean"], bandwidth_GBps))


def fit_exponents(rows: list[dict]) -> list[dict]:
    """Slope of log(ms/frame) against log(N) over the icospheres, per variant; also over the
    three largest (the asymptotic growth once launch overhead stops dominating)."""
    out = []
    groups: dict = {}
    for r in rows:
        if (str(r["mesh"]).startswith(("icosphere", "sphere:")) and r.get("ms_mean") and r.get("guards") != "on"
                and r.get("fidelity", "shell") == "shell"):
            groups.setdefault((r["method"], r["reaction"], r["cuda_graph"], r.get("fused"), r.get("reference", "")),
                              []).append(r)
    for (method, reaction, graph, fused, ref), rs in groups.items():
        rs = sorted(rs, key=lambda r: r["n_vertices"])
        if len(rs) < 2:
            continue
        n = np.log([r["n_vertices"] for r in rs])
        t = np.log([r["ms_mean"] for r in rs])
        slope_all = float(np.polyfit(n, t, 1)[0])
        slope_big = float(np.polyfit(n[-3:], t[-3:], 1)[0]) if len(rs) >= 3 else slope_all
        out.append({"method": method, "reaction": reaction, "cuda_graph": graph, "fused": fused, "reference": ref,
                    "points": len(rs),
                    "n_min": rs[0]["n_vertices"], "n_max": rs[-1]["n_vertices"],
                    "exponent_all": slope_all, "exponent_largest3": slope_big})
    return out


def run(ctx) -> dict:
    log(f"== scaling on {ctx.meta['device_name']} (iterations {TIMING_ITERATIONS}, substeps {TIMING_SUBSTEPS}) ==")
    bw = perf.copy_bandwidth(ctx.device)
    log(f"device copy bandwidth: {bw['bandwidth_GBps']:.1f} GB/s (read+write, best of {bw['reps']} copies "
        f"of {bw['bytes'] >> 20} MiB)")
    rows, notes = [], []
    combos = [("gauss_seidel", "geodesic"), ("jacobi", "geodesic"), ("gauss_seidel", "uniform"), ("jacobi", "uniform")]
    last_cost, last_n = None, None
    for mesh in scaling_meshes(ctx.is_cuda, ctx.quick):
        if mesh["path"] is None:
            notes.append(f"{mesh['name']}: skipped, {mesh['note']}")
            log(notes[-1])
            continue
        try:
            from .common import load_mesh_cached
            from .scenes import SIZE

            m = load_mesh_cached(mesh["path"], SIZE, mesh["fill_holes"])
        except Exception as exc:  # MeshError: e.g. the bunny's holes are too large to fill
            notes.append(f"{mesh['name']}: skipped, mesh did not load: {exc}")
            log(notes[-1])
            continue
        n = len(m.vertices)
        if last_cost is not None:
            est = last_cost * max(1.0, n / last_n) ** 0.8  # fixed costs (compile, launches) do not grow
            if not ctx.budget.allows(est, f"scaling {mesh['name']} (N={n})"):
                notes.append(f"{mesh['name']}: skipped, over the time budget")
                continue
        t0 = time.perf_counter()
        big = n > 50_000  # CUDA: graph-off and unfused rows only where launch overhead matters
        for method, reaction in combos:
            graph_modes = None if reaction == "geodesic" and not big else ([True] if ctx.is_cuda else [False])
            rows += measure(ctx, mesh, method, reaction, graph_modes)
        if solver_has("guards") and n <= (200_000 if ctx.is_cuda else 12_000):  # the default: guards on
            rows += measure(ctx, mesh, "gauss_seidel", "geodesic", [True] if ctx.is_cuda else [False], guards=True)
        if solver_has("fidelity") and not big:  # host-side per-vertex transform: cost grows with N
            rows += measure_rigid(ctx, mesh)
        last_cost, last_n = time.perf_counter() - t0, n
    add_roofline(rows, bw["bandwidth_GBps"])
    # launch-overhead ratio: graph off / graph on, and unfused / fused iterations, same sim
    def twin(r, **want):
        return [q for q in rows if q["mesh"] == r["mesh"] and q["method"] == r["method"] and "ms_mean" in q
                and q["reaction"] == r["reaction"] and q.get("guards") == r.get("guards")
                and all(q.get(k) == v for k, v in want.items())]
    for r in rows:
        if r.get("cuda_graph") == "off" and "ms_mean" in r:
            on = twin(r, cuda_graph="on", fused=r.get("fused"), block_loop=r.get("block_loop"))
            if on:
                r["graph_off_over_on"] = r["ms_mean"] / on[0]["ms_mean"]
        if ctx.is_cuda and r.get("fused") == "off" and r.get("block_loop") != "on" and "ms_mean" in r:
            on = twin(r, cuda_graph=r["cuda_graph"], fused="on")
            if on:
                r["unfused_over_fused"] = r["ms_mean"] / on[0]["ms_mean"]
        if ctx.is_cuda and r.get("block_loop") == "on" and "ms_mean" in r:
            multi = twin(r, cuda_graph=r["cuda_graph"], fused="off", block_loop="off")
            if multi:
                r["multi_launch_over_block_loop"] = multi[0]["ms_mean"] / r["ms_mean"]
    # simple PBD ratio: uniform / geodesic, same method and graph
    for r in rows:
        if r.get("reaction") == "uniform" and r.get("fidelity", "shell") == "shell" and "ms_mean" in r:
            g = [q for q in rows if q["mesh"] == r["mesh"] and q["method"] == r["method"] and q.get("guards") == "off"
                 and "ms_mean" in q and q.get("fused") == r.get("fused")
                 and q["reaction"] == "geodesic" and q["cuda_graph"] == r["cuda_graph"]]
            if g:
                r["geodesic_over_uniform"] = g[0]["ms_mean"] / r["ms_mean"]
    fits = fit_exponents(rows)
    print_table(rows, ["mesh", "n_vertices", "method", "reaction", "cuda_graph", "fused", "block_loop", "guards",
                       "frames", "ms_mean",
                       "ms_sync_p95", "us_per_iteration", "vertex_iterations_per_s", "bytes_per_vertex",
                       "pct_of_mem_limit_access", "finite", "rejected_frames_per_frame"], "scaling:")
    print_table(fits, ["method", "reaction", "cuda_graph", "fused", "points", "n_min", "n_max", "exponent_all",
                       "exponent_largest3"], "growth exponent (ms ~ N^k):")
    for nline in notes:
        print("note:", nline, flush=True)
    payload = {"scene": {"description": "inflated helium balloon held at 3000 Pa excess by the regulator, "
                                        "2 m/s wind, outlet closed, full model; iterations 10, substeps 1, "
                                        "other settings SimConfig defaults", "iterations": TIMING_ITERATIONS,
                         "substeps": TIMING_SUBSTEPS, "dt": 1 / 60},
               "bandwidth": bw, "rows": rows, "exponents": fits, "notes": notes,
               "timing": "ms_mean: throughput loop (sync before/after the loop); ms_sync_*: every frame "
                         "synchronised; frames after warm-up"}
    write_csv(ctx.out, "scaling", ctx.meta, rows)
    write_json(ctx.out, "scaling", ctx.meta, payload)
    ctx.results["scaling"] = payload
    return payload
