"""The one-pass Jacobi iteration (solver.jacobi_one_pass) against the two-pass one, same sim, side
by side: ms per frame of the timed scene (bench/scenes.py: 10 iterations, 1 substep, full model,
CUDA graph on), in interleaved rounds (A B A B ...: the host's drift hits both alike), and the
frame's spring strain and volume residual at the end, for each mesh.

The two-pass iteration is the spring pass (with the pending volume step) plus the volume gradient
and its block sums (and above solver.sim.FOLD_MAX_BLOCKS blocks their condense): 2-3 launches an
iteration. The one-pass iteration is one launch (constraints.project_springs_one_pass). How
accurate each is against a converged reference is the accuracy sweep's business (its
"jacobi_1pass" series).

    python -m bench.one_pass --device cuda [--meshes icosphere:4,...] [--frames 200] [--rounds 3]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .common import REPO, log, make_sim, metadata, print_table, write_csv, write_json
from .scaling import steady_scene
from .scenes import timing_cfg

MESHES = "icosphere:3,icosphere:4,icosphere:5,icosphere:6,sphere:100000,icosphere:7,icosphere:8,sphere:1000000"


def measure(mesh: str, device: str, frames: int, rounds: int) -> dict:
    from . import perf

    sim = make_sim(timing_cfg(mesh, "jacobi", "geodesic", device))
    steady_scene(sim)
    times = {False: [], True: []}
    ends = {}
    for _ in range(rounds):
        for one in (False, True):
            sim.one_pass = one
            times[one].append(perf.time_frames(sim, device, frames, warmup=5, per_frame=False)["ms_mean"])
            st = sim.state()
            ends[one] = (st.spring_residual, st.volume_residual)
    best = {one: min(t) for one, t in times.items()}
    return {"mesh": mesh, "n_vertices": sim.n_vertices, "ms_two_pass": best[False], "ms_one_pass": best[True],
            "speedup": best[False] / best[True], "strain_two_pass": ends[False][0], "strain_one_pass": ends[True][0],
            "volume_residual_two_pass": ends[False][1], "volume_residual_one_pass": ends[True][1],
            "rounds": rounds, "frames": frames}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.one_pass", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--meshes", default=MESHES)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=str(REPO / "bench" / "results"))
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    rows = []
    for mesh in args.meshes.split(","):
        r = measure(mesh, args.device, args.frames, args.rounds)
        log(f"{mesh} N={r['n_vertices']} Jacobi: two-pass {r['ms_two_pass']:.3f} / one-pass {r['ms_one_pass']:.3f} "
            f"ms/frame -> x{r['speedup']:.2f} (strain {r['strain_two_pass']:.3g} / {r['strain_one_pass']:.3g}, "
            f"volume residual {r['volume_residual_two_pass']:.2g} / {r['volume_residual_one_pass']:.2g})")
        rows.append(r)
    print_table(rows, ["mesh", "n_vertices", "ms_two_pass", "ms_one_pass", "speedup", "strain_two_pass",
                       "strain_one_pass"], "one-pass Jacobi:")
    meta = metadata(args.device, False)
    write_csv(Path(args.out), "one_pass", meta, rows)
    write_json(Path(args.out), "one_pass", meta, {"rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
