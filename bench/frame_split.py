"""How a frame splits into a fixed part and a part per constraint iteration, from frame times in
the mode users run (CUDA graph on a GPU, the replayed launches on the CPU), not from per-kernel
timers: the timed scene (bench/scenes.py, 1 substep) at several iteration counts, the same mesh
and method, and a least-squares line through (iterations, ms a frame):

    ms(n) = fixed + n * per_iteration

Writes frame_split_<device>.csv / .json / .png. `fixed` is everything outside the constraint
loop (re-basing, surface and force passes, gas and rigid steps, predict, the closing volume step
and sums); `per_iteration` is one spring pass plus its share of the volume steps (Jacobi's
default: one every 2nd pass, so half a step). Why not the
kernel profile (bench/kernel_profile.py): its CUDA events around each launch put every small
kernel at the ~7 us floor of a lone launch, which a graph overlaps; its sum overstates a small
frame by up to 2x. A line that fits badly (max residual above 10% of the smallest frame) says
so in `fit_ok`.

    python -m bench.frame_split --device cuda [--meshes icosphere:4,sphere:100000] [--iterations 1,2,5,10,20]
    python -m bench.frame_split --from-csv bench/results/speed_accuracy_<device>.csv   # the same lines
        through a speed/accuracy sweep's frame times (each series at 1 substep; nothing is run)
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .common import bench_parser, log, make_sim, metadata, write_csv, write_json
from .scaling import steady_scene
from .scenes import timing_cfg

FIT_TOLERANCE = 0.10  # max |residual| / smallest frame for fit_ok


def fit_line(iterations, ms) -> dict:
    """Least-squares ms = fixed + n * per_iteration over the points; the worst residual."""
    n = np.asarray(iterations, dtype=float)
    t = np.asarray(ms, dtype=float)
    if len(n) < 2 or np.ptp(n) == 0:
        raise ValueError("a line needs at least two different iteration counts")
    per, fixed = np.polyfit(n, t, 1)
    worst = float(np.max(np.abs(t - (fixed + per * n))))
    return {"fixed_ms": float(fixed), "per_iteration_ms": float(per), "max_residual_ms": worst,
            "fit_ok": bool(worst <= FIT_TOLERANCE * float(t.min()))}


def line_text(line: dict) -> str:
    """fit_line's result in words, as the log prints it."""
    return (f"fixed {line['fixed_ms']:.4f} ms + {line['per_iteration_ms'] * 1e3:.2f} us an iteration; worst "
            f"residual {line['max_residual_ms'] * 1e3:.2f} us" + ("" if line["fit_ok"] else "; NOT A LINE"))


def timed_sim(mesh: str, method: str, iterations: int, device: str):
    """The timed scene at `iterations` (graph on)."""
    cfg = timing_cfg(mesh, method, "geodesic", device, graph=True)
    cfg["solver"]["iterations"] = iterations
    sim = make_sim(cfg)
    steady_scene(sim)
    return sim


def split(mesh: str, method: str, device: str, counts: list[int], frames: int, rounds: int = 2):
    """Frame times at each iteration count (one sim a count, built once; the counts interleaved,
    `rounds` times; the median taken), and the line through them."""
    from . import perf

    sims = {n: timed_sim(mesh, method, n, device) for n in counts}
    times = {n: [] for n in counts}
    for _ in range(rounds):
        for n in counts:
            times[n].append(perf.time_frames(sims[n], device, frames, warmup=10, per_frame=False)["ms_mean"])
    n_vertices = sims[counts[0]].n_vertices
    ms = [float(np.median(times[n])) for n in counts]
    line = fit_line(counts, ms)
    rows = [{"mesh": mesh, "n_vertices": n_vertices, "method": method, "iterations": n, "ms_frame": m,
             "ms_line": line["fixed_ms"] + n * line["per_iteration_ms"]} for n, m in zip(counts, ms)]
    summary = {"mesh": mesh, "n_vertices": n_vertices, "method": method, **line}
    return rows, summary


def split_sweep(path: Path) -> list[dict]:
    """The line through each series of a speed/accuracy CSV (bench/accuracy.py) at 1 substep."""
    import csv

    with open(path) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    out = []
    for series in dict.fromkeys(r["series"] for r in rows):
        pts = sorted((int(r["iterations"]), float(r["ms_frame"])) for r in rows
                     if r["series"] == series and r["substeps"] == "1" and r["ms_frame"])
        if len({n for n, _ in pts}) < 2:
            continue
        first = next(r for r in rows if r["series"] == series)
        out.append({"series": series, "method": first["method"], "n_vertices": int(first["n_vertices"]),
                    "iterations": [n for n, _ in pts], **fit_line(*zip(*pts))})
    return out


def main(argv=None) -> int:
    ap = bench_parser("frame_split", __doc__, device="cuda", meshes="icosphere:4,sphere:100000")
    ap.add_argument("--methods", default="jacobi")
    ap.add_argument("--iterations", default="1,2,5,10,20")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--no-charts", action="store_true", help="write CSV/JSON only")
    ap.add_argument("--from-csv", type=Path, help="fit a speed/accuracy sweep's frame times instead of running")
    args = ap.parse_args(argv)
    if args.from_csv:
        for s in split_sweep(args.from_csv):
            log(f"{s['series']} ({s['method']}, {s['n_vertices']} vertices, iterations {s['iterations']}): "
                + line_text(s))
        return 0
    counts = sorted({int(x) for x in args.iterations.split(",")})
    if len(counts) < 2 or counts[0] < 1:
        ap.error("--iterations needs at least two counts >= 1")
    rows, summaries = [], []
    for mesh in args.meshes.split(","):
        for method in args.methods.split(","):
            r, s = split(mesh, method, args.device, counts, args.frames, args.rounds)
            rows += r
            summaries.append(s)
            at10 = s["fixed_ms"] + 10 * s["per_iteration_ms"]
            log(f"{mesh} ({s['n_vertices']} vertices) {method}: {line_text(s)}; at 10 iterations "
                f"{100 * s['fixed_ms'] / at10:.0f}% fixed")
            for row in r:
                log(f"    {row['iterations']:>3} iterations: {row['ms_frame']:.4f} ms (line {row['ms_line']:.4f})")
    meta = metadata(args.device, False)
    out = Path(args.out)
    tag = args.device.split(":")[0]
    write_csv(out, f"frame_split_{tag}", meta, rows)
    path = write_json(out, f"frame_split_{tag}", meta, {"summary": summaries, "frames": rows})
    if not args.no_charts:
        try:
            from . import charts
        except ImportError as exc:  # (the GPU machine carries no matplotlib: `python -m bench chart` later)
            log(f"chart skipped ({exc}); run `python -m bench chart {out}` where matplotlib is installed")
        else:
            log(f"wrote {charts.frame_split_chart(json.loads(path.read_text()), path.with_suffix('.png'))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
