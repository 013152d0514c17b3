"""The triangle-area floor's passes (shell.min_area_passes 1 against 2): how close each holds the
floor where it is tested hardest, and what the second pass costs a frame, in one run.

Holding: fast inflate-then-release runs at 1 substep, guards off (test/test_solver_guards.py's
scene: inflate for 20 frames, release for 40), for each mesh x iterations x inflow rate, Gauss-Seidel
(the default; Jacobi at 1 substep blows up in these releases, guards off);
the smallest triangle area seen over its floor (min_area_fraction x rest area x rest_scale^2, what
the floor holds to). 1.0: the floor held; a run with a vertex 2 m from the mean (blew up) is NaN.
Cost: the timed scene (bench/scenes.py) with 1 and with 2 passes and with the floor off
(shell.min_area_fraction 0: the whole floor's cost, its first pass's detection included), three
sims stepped in alternating rounds in this process (the host's drift between processes is larger
than the pass).

    python -m bench.area_floor [--device cpu|cuda] [--meshes meshes/dog_2k5.obj,meshes/star_2k6.obj] [--methods gauss_seidel]
        [--cost-meshes icosphere:4,sphere:20000] [--rounds 6] [--out DIR] [--no-charts]
"""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from .common import bench_parser, chart_beside, log, make_sim, metadata, write_csv, write_json
from .perf import time_frames
from .scaling import steady_scene
from .scenes import timing_cfg

ITERATIONS = (3, 5, 8)
RATES = (0.1, 0.2, 0.4)  # mol/s into a slack 20 cm balloon
FLOOR = 0.05


def worst_over_floor(mesh: str, device: str, passes: int, method: str, iterations: int, rate: float) -> float:
    """The smallest area / floor over a run (NaN: it blew up)."""
    sim = make_sim({"mesh": {"path": mesh, "size": 0.2},
                    "shell": {"min_area_fraction": FLOOR, "min_area_passes": passes, "shape_frequency": 0.0},
                    "solver": {"device": device, "iterations": iterations, "substeps": 1, "guards": False,
                               "method": method}})
    f = sim.mesh.faces

    def areas(x):
        return 0.5 * np.linalg.norm(np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]), axis=1)
    a0, worst = areas(sim.vertices()), np.inf
    sim.inflate(rate)
    for frame in range(60):
        if frame == 20:
            sim.inflate(0.0)
            sim.open_outlet(1.0)
        sim.step()
        x = sim.vertices()
        if not np.all(np.abs(x - x.mean(axis=0)) < 2.0):  # (the released balloon flies: its shape, not its place)
            return float("nan")
        rs = float(sim.body.numpy()[0]["rest_scale"])
        worst = min(worst, float((areas(x) / (a0 * rs * rs)).min()) / FLOOR)
    return worst


def holding(meshes: list[str], methods: list[str], device: str) -> list[dict]:
    rows = []
    for mesh, method in itertools.product(meshes, methods):
        for iterations, rate in itertools.product(ITERATIONS, RATES):
            r = {"mesh": mesh, "method": method, "iterations": iterations, "rate_mol_s": rate}
            for passes in (1, 2):
                r[f"worst_over_floor_{passes}"] = worst_over_floor(mesh, device, passes, method, iterations, rate)
            rows.append(r)
        sel = [r for r in rows if r["mesh"] == mesh and r["method"] == method]
        one, two = (np.array([r[f"worst_over_floor_{p}"] for r in sel]) for p in (1, 2))
        log(f"{mesh} {method}: worst area over the floor, 1 pass min {np.nanmin(one):.3f} median "
            f"{np.nanmedian(one):.3f}; 2 passes min {np.nanmin(two):.3f} median {np.nanmedian(two):.3f} "
            f"(runs that blew up: {int(np.isnan(one).sum())} and {int(np.isnan(two).sum())} of {len(sel)})")
    return rows


def cost(meshes: list[str], device: str, rounds: int) -> list[dict]:
    rows = []
    for mesh in meshes:
        for method in ("gauss_seidel", "jacobi"):
            sims = {}
            for passes in (0, 1, 2):  # 0: the floor off (shell.min_area_fraction 0), its whole cost
                cfg = timing_cfg(mesh, method, "geodesic", device)
                cfg.setdefault("shell", {})["min_area_passes"] = max(passes, 1)
                if passes == 0:
                    cfg["shell"]["min_area_fraction"] = 0.0
                sims[passes] = make_sim(cfg)
                steady_scene(sims[passes])
                time_frames(sims[passes], device, 5, warmup=10, per_frame=False)
            frames = 100 if sims[1].n_vertices <= 20000 else 300
            ms = {0: [], 1: [], 2: []}
            for _ in range(rounds):
                for passes, sim in sims.items():
                    ms[passes].append(time_frames(sim, device, frames, warmup=2, per_frame=False)["ms_mean"])
            ratio = float(np.median(np.array(ms[2]) / np.array(ms[1])))
            floor = float(np.median(np.array(ms[1]) / np.array(ms[0])))
            rows.append({"mesh": mesh, "n_vertices": sims[1].n_vertices, "method": method, "rounds": rounds,
                         "frames": frames, "ms_1_pass": float(np.median(ms[1])), "ms_2_passes": float(np.median(ms[2])),
                         "two_over_one": ratio, "ms_floor_off": float(np.median(ms[0])), "one_over_off": floor})
            log(f"{mesh} {method}: {rows[-1]['ms_1_pass']:.4f} ms a frame with 1 pass, {rows[-1]['ms_2_passes']:.4f} "
                f"with 2 (median of the rounds' ratios {ratio:.3f}x), {rows[-1]['ms_floor_off']:.4f} with the floor off "
                f"(1 pass over off: {floor:.3f}x)")
    return rows


def chart(payload: dict, path: Path) -> Path:
    from . import charts

    plt = charts.plt
    rows = payload["holding"]
    short = {"gauss_seidel": "GS", "jacobi": "J"}
    fig, ax = plt.subplots(figsize=(8.0, 4.4))
    x = np.arange(len(rows))
    for k, passes in enumerate((1, 2)):
        worst = [r[f"worst_over_floor_{passes}"] for r in rows]  # (the JSON's null: a run that blew up)
        ax.bar(x + (k - 0.5) * 0.4, [np.nan if w is None else w for w in worst], 0.4,
               label=f"{passes} pass{'es' if passes > 1 else ''}")
    for xi, r in zip(x, rows):
        if r["worst_over_floor_1"] is None or r["worst_over_floor_2"] is None:
            ax.text(xi, 0.02, "blew up", rotation=90, fontsize=5, ha="center", va="bottom", color="0.4")
    ax.axhline(1.0, color="0.3", lw=0.8, ls="--")
    ax.set_xticks(x, [f"{Path(r['mesh']).stem} {short.get(r['method'], r['method'])}\n{r['iterations']} it "
                      f"{r['rate_mol_s']} mol/s"
                      for r in rows], fontsize=5, rotation=90)
    ax.set_ylabel("smallest area / floor in the run")
    costs = "; ".join(f"{Path(c['mesh']).stem} {short.get(c['method'], c['method'])} {c['two_over_one']:.3f}x"
                      for c in payload["cost"])
    ax.set_title(f"Triangle-area floor, 1 against 2 passes ({payload['meta']['device_name']})\n"
                 f"the frame with 2 passes over 1: {costs}", fontsize=7)
    ax.legend(fontsize=7)
    ax.grid(True, axis="y", alpha=0.3)
    return charts.save(fig, payload["meta"], path)


def main(argv=None) -> int:
    ap = bench_parser("area_floor", __doc__, device="cpu", meshes="meshes/dog_2k5.obj,meshes/star_2k6.obj")
    ap.add_argument("--methods", default="gauss_seidel",
                    help="for the holding runs (Jacobi at 1 substep blows up in them: all 18 runs, CPU and H100)")
    ap.add_argument("--cost-meshes", default="icosphere:4,sphere:20000")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--no-charts", action="store_true", help="write CSV/JSON only")
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    hold = holding(args.meshes.split(","), args.methods.split(","), args.device) if args.meshes else []
    costs = cost(args.cost_meshes.split(","), args.device, args.rounds) if args.cost_meshes else []
    meta = metadata(args.device, False)
    out, tag = Path(args.out), args.device.split(":")[0]
    write_csv(out, f"area_floor_{tag}", meta, hold)
    write_csv(out, f"area_floor_cost_{tag}", meta, costs)
    path = write_json(out, f"area_floor_{tag}", meta, {"holding": hold, "cost": costs})
    if not args.no_charts:
        chart_beside(path, chart)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
