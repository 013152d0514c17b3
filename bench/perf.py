"""Frame timing, device copy bandwidth and the memory-traffic (roofline) model of a frame.

Timing: `time_frames` runs warm-up frames (kernel load, CUDA-graph capture, geodesics), then
  1. a throughput loop: synchronize, N frames back to back, synchronize -> mean ms/frame;
  2. a per-frame loop: synchronize before and after every frame -> mean, median and p95.
The throughput mean is what a render loop sees; the per-frame numbers include one host/device
round trip each (a few us on CUDA).

Roofline: `traffic` counts the bytes the kernels of one frame move, from the sim's own arrays
(N vertices, S springs, 3F vertex-face entries), in two models:
  access     - every global load/store a thread issues, gathers included (e.g. each spring reads
               both end positions, 2 x 12 B, and writes them back); an upper bound on DRAM traffic
               when nothing stays in cache;
  compulsory - every array element touched once per kernel (gathered neighbours come from cache);
               the lower bound.
Per constraint iteration:
  Gauss-Seidel springs (per spring): vec2i ends 8 + 2 inverse masses 8 + 2 positions read 24 +
      written 24 + rest length 4 + lambda read/write 8 = 76 B  (compulsory: 20 S + 28 N)
  Jacobi springs: per vertex its row (first entry, end, stride) 12 + own position 12 + inverse
      mass 4 + new position 12, per incident spring (2S entries) other/index/inverse mass/position/
      rest/scale/lambda 4+4+4+12+4+4+4, + lambda out 4 S  ->  40 N + 76 S  (compulsory: 40 N + 32 S;
      the sliced layout's padding, < 1.3% of the entries, not counted)
  volume step (both): gradient gather (per vertex 52 B, per face entry 2 positions + pair 32 B),
      column sum 16 N, projection 40 N  ->  108 N + 32 (3F)  (compulsory: 104 N + 8 (3F)), taken
      after every solver.volume_every-th pass and after the last (Jacobi's default: every 2nd)
Per substep outside the iterations: surface pass, force pass (with its 22-column moment table,
unless it adds the table's block partials itself), its column sums, predict, finish, the closing volume gradient: see `traffic` below.
Time at the memory limit = bytes / (device copy bandwidth, read + write counted);
% of limit = that time / measured time. Above 100% means the working set lived in cache.
"""
from __future__ import annotations

import time

import numpy as np

_BANDWIDTH: dict = {}


def sync(device):
    import warp as wp

    wp.synchronize_device(device)


def time_frames(sim, device: str, frames: int, warmup: int = 10, per_frame: bool = True) -> dict:
    t0 = time.perf_counter()
    for _ in range(warmup):
        sim.step()
    sync(device)
    warm_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(frames):
        sim.step()
    sync(device)
    thr = (time.perf_counter() - t0) / frames
    out = {"frames": frames, "warmup_frames": warmup, "warmup_s": warm_s, "ms_mean": 1e3 * thr}
    if per_frame:
        per = np.empty(frames)
        for k in range(frames):
            t1 = time.perf_counter()
            sim.step()
            sync(device)
            t2 = time.perf_counter()
            per[k] = t2 - t1
        out.update(ms_sync_mean=1e3 * per.mean(), ms_sync_p50=1e3 * float(np.median(per)),
                   ms_sync_p95=1e3 * float(np.percentile(per, 95)), ms_sync_max=1e3 * per.max())
    return out


def adaptive_frames(sim, device: str, target_s: float, lo: int, hi: int) -> tuple[int, float]:
    """Frames that fit `target_s` for one loop, from two probe frames (after warm-up)."""
    sync(device)
    t0 = time.perf_counter()
    for _ in range(2):
        sim.step()
    sync(device)
    per = (time.perf_counter() - t0) / 2
    return int(np.clip(target_s / max(per, 1e-6), lo, hi)), per


def copy_bandwidth(device: str, nbytes: int | None = None, reps: int | None = None) -> dict:
    """Device-to-device wp.copy of a large float32 array; bandwidth counts read + write."""
    import warp as wp

    if device in _BANDWIDTH:
        return _BANDWIDTH[device]
    is_cpu = wp.get_device(device).is_cpu
    nbytes = nbytes or (256 << 20 if is_cpu else 1 << 30)
    reps = reps or (5 if is_cpu else 30)
    n = nbytes // 4
    src = wp.full(n, 1.0, dtype=wp.float32, device=device)
    dst = wp.zeros(n, dtype=wp.float32, device=device)
    wp.copy(dst, src)
    sync(device)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        wp.copy(dst, src)
        sync(device)
        times.append(time.perf_counter() - t0)
    ok = bool(np.array_equal(dst[n - 4096:].numpy(), src[n - 4096:].numpy()))
    del src, dst
    best, med = min(times), float(np.median(times))
    res = {"bytes": nbytes, "reps": reps, "best_s": best, "median_s": med,
           "bandwidth_GBps": 2 * nbytes / best / 1e9, "bandwidth_median_GBps": 2 * nbytes / med / 1e9,
           "copy_verified": ok}
    _BANDWIDTH[device] = res
    return res


def volume_steps(iterations: int, every: int) -> int:
    """Volume steps in a substep of `iterations` spring passes at solver.volume_every `every`
    (after passes every, 2 every, ... and after the last: ceil(iterations / every))."""
    from solver.config import volume_step_after

    return sum(volume_step_after(it, iterations, every) for it in range(iterations))


def traffic(sim, method: str | None = None) -> dict:
    """Bytes moved per constraint iteration (springs and the volume steps, averaged over the
    passes) and per frame (both models; see module doc)."""
    from dataclasses import replace

    from solver.config import volume_cadence

    cfg = sim.cfg.solver
    method = method or cfg.method
    n = sim.n_vertices
    s = len(sim.topology.springs)
    fe = 3 * sim.n_faces
    if method == "gauss_seidel":
        spr_a, spr_c = 76 * s, 20 * s + 28 * n
    else:
        spr_a, spr_c = 40 * n + 76 * s, 40 * n + 32 * s
    vol_a, vol_c = 108 * n + 32 * fe, 104 * n + 8 * fe
    # per substep, outside the iterations
    # the force pass writes its 22-column moment table (176 B a vertex, in the 232 / 228) and a
    # column sum reads it back, as it does the weight column (8); neither when the producers add
    # their block partials themselves (a GPU sim from solver.sim.MOMENT_PARTIALS_FROM)
    table = 0 if getattr(sim, "moment_partials", False) else 1
    surface_a, surface_c = 44 * n + 32 * fe + 8 * n * table, 40 * n + 8 * fe + 8 * n * table
    forces_a = (232 - 176 * (1 - table)) * n + 56 * fe + 176 * n * table
    forces_c = (228 - 176 * (1 - table)) * n + 8 * fe + 176 * n * table
    predict, finish, zero_lam = 60 * n, 60 * n, 4 * s
    closing_a, closing_c = 52 * n + 32 * fe + 16 * n, 48 * n + 8 * fe + 16 * n
    sub_a = surface_a + forces_a + predict + finish + zero_lam + closing_a
    sub_c = surface_c + forces_c + predict + finish + zero_lam + closing_c
    # volume steps a substep: one after every volume_every-th spring pass and one after the last
    # (sim._iterate), none for a rubber shell (its gas is a pressure force); the closing
    # gradient is in closing_* above
    every = volume_cadence(replace(cfg, method=method))  # (`method` may not be the sim's)
    steps = 0 if getattr(sim, "rubber", False) else volume_steps(cfg.iterations, every)
    loop_a, loop_c = cfg.iterations * spr_a + steps * vol_a, cfg.iterations * spr_c + steps * vol_c
    it_a, it_c = loop_a / cfg.iterations, loop_c / cfg.iterations  # averaged over the passes
    frame_a = cfg.substeps * (loop_a + sub_a) + 24 * n
    frame_c = cfg.substeps * (loop_c + sub_c) + 24 * n
    return {"n_vertices": n, "n_springs": s, "n_faces": sim.n_faces,
            "n_colours": len(sim.colour_offsets) - 1, "volume_steps_per_substep": steps,
            "bytes_iter_access": it_a, "bytes_iter_compulsory": it_c,
            "bytes_iter_springs_access": spr_a, "bytes_iter_volume_access": vol_a,
            "bytes_substep_other_access": sub_a, "bytes_substep_other_compulsory": sub_c,
            "bytes_frame_access": frame_a, "bytes_frame_compulsory": frame_c}


def roofline(traffic_row: dict, ms_frame: float, bandwidth_GBps: float) -> dict:
    bw = bandwidth_GBps * 1e9
    t_a = traffic_row["bytes_frame_access"] / bw
    t_c = traffic_row["bytes_frame_compulsory"] / bw
    t = ms_frame * 1e-3
    return {"mem_limit_ms_access": 1e3 * t_a, "mem_limit_ms_compulsory": 1e3 * t_c,
            "pct_of_mem_limit_access": 100 * t_a / t, "pct_of_mem_limit_compulsory": 100 * t_c / t,
            "achieved_GBps_access": traffic_row["bytes_frame_access"] / t / 1e9}
