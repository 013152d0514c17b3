"""The CPU's threads (solver.cpu_threads, block_loop.Team): ms per frame of the timed scene
(bench/scenes.py: full model, 10 iterations x 1 substep) with one thread and with two, the two
sims stepped in alternating rounds so that host load falls on both alike; per-frame median, p90
and best, the ratio of the medians, and how far the two trajectories are apart (the threads add
the sums in another order, nothing else). The issue's CPU target is 20k vertices at 60 frames/s.

Then the host shared: two processes stepping the same sim at once, each on 1 thread and then
each on `--threads` threads (more threads than cores: a waiting thread must hand its core over).

    python -m bench.cpu_threads [--meshes icosphere:3,icosphere:4,...] [--threads 2] [--out DIR]

Writes cpu_threads_cpu.csv / .json (rows, and "shared" for the two-process runs) and
cpu_threads_cpu.png (ms per frame against vertices).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .common import REPO, RESULTS, load_mesh_cached, log, make_sim, metadata, print_table, write_csv, write_json
from .scaling import steady_scene
from .scenes import SIZE, timing_cfg

MESHES = "icosphere:3,icosphere:4,icosphere:5,sphere:20000,icosphere:6"
TARGET_FPS = 60.0


def _stepping_sim(mesh: str, method: str, threads: int):
    cfg = timing_cfg(mesh, method, "geodesic", "cpu")
    cfg["solver"]["cpu_threads"] = threads
    sim = make_sim(cfg)
    steady_scene(sim)
    for _ in range(3):  # kernel load, the recording of the frame
        sim.step()
    return sim


def measure(mesh: str, method: str, threads: int, frames: int, rounds: int = 8) -> dict:
    sims = {t: _stepping_sim(mesh, method, t) for t in (1, threads)}
    per = {1: [], threads: []}
    for _ in range(rounds):
        for t, sim in sims.items():
            for _ in range(max(1, frames // rounds)):
                t0 = time.perf_counter()
                sim.step()
                per[t].append(time.perf_counter() - t0)
    one, many = sims[1], sims[threads]
    x1, xt = one.vertices(), many.vertices()
    row = {"mesh": mesh, "n_vertices": one.n_vertices, "method": method, "threads": threads,
           "frames_each": len(per[1]), "max_dx_m": float(np.abs(x1 - xt).max()),
           "size_m": float(np.ptp(x1, axis=0).max())}
    for t, key in ((1, "1"), (threads, "n")):
        a = 1e3 * np.asarray(per[t])
        row.update({f"ms_median_{key}": float(np.median(a)), f"ms_p90_{key}": float(np.percentile(a, 90)),
                    f"ms_best_{key}": float(a.min())})
    row["speedup_median"] = row["ms_median_1"] / row["ms_median_n"]
    row["fps_median_n"] = 1e3 / row["ms_median_n"]
    return row


def _ms_per_frame(sim, seconds: float) -> float:
    t0, n = time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds:
        sim.step()
        n += 1
    return 1e3 * (time.perf_counter() - t0) / n


def worker(mesh: str, method: str, threads: int, seconds: float) -> int:
    """The second process of measure_shared: set up, say so, wait for the start, step, report."""
    sim = _stepping_sim(mesh, method, threads)
    print("ready", flush=True)
    sys.stdin.readline()
    print(f"{_ms_per_frame(sim, seconds):.6f}", flush=True)
    return 0


def measure_shared(mesh: str, method: str, threads: int, seconds: float = 6.0) -> dict:
    """ms per frame of two processes stepping the same sim at once, both on 1 thread and both on
    `threads` threads."""
    row = {"mesh": mesh, "method": method, "threads": threads, "processes": 2}
    for t, key in ((1, "1"), (threads, "n")):
        other = subprocess.Popen([sys.executable, "-m", "bench.cpu_threads", "--worker", mesh, method, str(t),
                                  str(seconds)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                 cwd=REPO)
        sim = _stepping_sim(mesh, method, t)
        while other.stdout.readline().strip() != "ready":
            if other.poll() is not None:
                raise RuntimeError("the second process of the shared-host run failed")
        other.stdin.write("go\n")
        other.stdin.flush()
        mine = _ms_per_frame(sim, seconds)
        theirs = float(other.stdout.readline())
        other.wait()
        row["n_vertices"] = sim.n_vertices
        row[f"ms_each_{key}"] = (mine + theirs) / 2
    row["shared_speedup"] = row["ms_each_1"] / row["ms_each_n"]
    return row


def chart(rows: list[dict], meta: dict, path: Path) -> Path | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for method, style in (("gauss_seidel", "-"), ("jacobi", "--")):
        rs = sorted((r for r in rows if r["method"] == method), key=lambda r: r["n_vertices"])
        if not rs:
            continue
        n = [r["n_vertices"] for r in rs]
        ax.plot(n, [r["ms_median_1"] for r in rs], "o" + style, color="tab:gray", label=f"{method}, 1 thread")
        ax.plot(n, [r["ms_median_n"] for r in rs], "o" + style, color="tab:blue",
                label=f"{method}, {rs[0]['threads']} threads")
    ax.axhline(1e3 / TARGET_FPS, color="tab:red", lw=0.8)
    ax.text(min(r["n_vertices"] for r in rows), 1e3 / TARGET_FPS * 1.08,
            f"{TARGET_FPS:.0f} frames/s", color="tab:red", fontsize=8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("vertices")
    ax.set_ylabel("ms per frame (median)")
    ax.set_title(f"CPU threads: {meta['host_cpu']}, {meta['host_cores']} cores\ncommit {meta['commit']}, "
                 f"{meta['date'][:10]}", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.cpu_threads", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", default=MESHES)
    ap.add_argument("--methods", default="gauss_seidel,jacobi")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", type=int, default=0, help="frames per sim (0: ~4 s of the one-thread sim)")
    ap.add_argument("--shared", default="icosphere:4,icosphere:5",
                    help="meshes for the two-process runs ('' = none)")
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("--worker", nargs=4, metavar=("MESH", "METHOD", "THREADS", "SECONDS"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        import warp as wp

        wp.config.quiet = True
        mesh, method, threads, seconds = args.worker
        return worker(mesh, method, int(threads), float(seconds))
    import warp as wp

    wp.config.quiet = True
    wp.init()
    rows = []
    for mesh in args.meshes.split(","):
        for method in args.methods.split(","):
            n = len(load_mesh_cached(mesh, SIZE).vertices)  # (the frames to time: ~4 s of one thread)
            frames = args.frames or int(np.clip(4000.0 / (1.3e-3 * n + 0.1), 40, 400))
            r = measure(mesh, method, args.threads, frames)
            rows.append(r)
            log(f"{mesh} N={r['n_vertices']} {method}: 1 thread {r['ms_median_1']:.2f} ms, {args.threads} threads "
                f"{r['ms_median_n']:.2f} ms (median; p90 {r['ms_p90_n']:.2f}) -> x{r['speedup_median']:.2f}, "
                f"{r['fps_median_n']:.0f} frames/s; trajectories {r['max_dx_m']:.2g} m apart")
    print_table(rows, ["mesh", "n_vertices", "method", "ms_median_1", "ms_median_n", "ms_p90_n", "ms_best_n",
                       "speedup_median", "fps_median_n", "max_dx_m"], "CPU threads (ms per frame):")
    shared = []
    for mesh in filter(None, args.shared.split(",")):
        r = measure_shared(mesh, "gauss_seidel", args.threads)
        shared.append(r)
        log(f"{mesh} N={r['n_vertices']} gauss_seidel, two processes at once: {r['ms_each_1']:.2f} ms a frame each "
            f"on 1 thread, {r['ms_each_n']:.2f} ms on {args.threads} threads -> x{r['shared_speedup']:.2f}")
    meta = metadata("cpu", False)
    out = Path(args.out)
    write_csv(out, "cpu_threads", meta, rows + shared)
    write_json(out, "cpu_threads", meta, {"target_fps": TARGET_FPS, "rows": rows, "shared": shared})
    p = chart(rows, meta, out / "cpu_threads_cpu.png")
    if p:
        log(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
