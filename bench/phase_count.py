"""Fewer dependent phases a frame: the same sim timed with the launches it saves turned on one by
one, side by side in interleaved rounds (A B C A B C ...: the host's drift hits all alike), on
the timed scene (bench/scenes.py: 10 iterations, 1 substep, full model, CUDA graph on):

  base       each sum a block-sums launch and a condense launch, then a one-thread launch for the
             gas / rigid step; Jacobi two passes an iteration (the spring pass, then the volume
             gradient and its sums). (What session 10 also merged is in all three: predict zeroes
             the multipliers, close_substep ends the substep. Against session 9's whole
             sequence: bench.ab with its commit.)
  sums       + the sums that one thread uses ended in their producer's last block, which takes the
             step (BalloonSim.last_block_sums: the same bits)
  one_pass   + Jacobi's one-pass iteration (solver.jacobi_one_pass: one launch an iteration, the
             volume step one pass behind; its accuracy is the accuracy sweep's "jacobi_1pass")

Per variant: ms per frame (the best round), launches a frame (counted on one uncaptured frame:
kernels and memsets, what the CUDA graph holds), and the frame's spring strain and volume residual
at the end.

    python -m bench.phase_count --device cuda [--meshes icosphere:4,...] [--frames 200] [--rounds 3]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .common import REPO, log, make_sim, metadata, print_table, write_csv, write_json
from .scaling import steady_scene
from .scenes import timing_cfg

MESHES = "icosphere:3,icosphere:4,icosphere:5,icosphere:6,sphere:100000,icosphere:7,icosphere:8,sphere:1000000"
VARIANTS = {"base": dict(last_block_sums=False, one_pass=False), "sums": dict(last_block_sums=True, one_pass=False),
            "one_pass": dict(last_block_sums=True, one_pass=True)}


def set_variant(sim, name: str) -> None:
    for attr, value in VARIANTS[name].items():
        setattr(sim, attr, value)


def launches_a_frame(sim) -> int:
    """Kernel launches and memsets of one frame, run uncaptured (what the graph would hold)."""
    count = [0]
    launch, call = sim._launch, sim._call

    def counted_launch(*a, **k):
        count[0] += 1
        launch(*a, **k)

    def counted_call(fn):
        count[0] += 1
        call(fn)

    sim._launch, sim._call = counted_launch, counted_call
    try:
        sim._frame(sim.cfg.solver.dt, sim.cfg.solver.substeps)
    finally:
        del sim._launch, sim._call  # back to the class's methods
    return count[0]


def measure(mesh: str, method: str, device: str, frames: int, rounds: int) -> dict:
    from . import perf

    sim = make_sim(timing_cfg(mesh, method, "geodesic", device))
    steady_scene(sim)
    names = [v for v in VARIANTS if method == "jacobi" or v != "one_pass"]
    times = {v: [] for v in names}
    out = {"mesh": mesh, "n_vertices": sim.n_vertices, "method": method, "block_loop": sim.block_loop}
    for name in names:
        set_variant(sim, name)
        out[f"launches_{name}"] = launches_a_frame(sim)
    for _ in range(rounds):
        for name in names:
            set_variant(sim, name)
            times[name].append(perf.time_frames(sim, device, frames, warmup=5, per_frame=False)["ms_mean"])
            st = sim.state()
            out[f"strain_{name}"], out[f"volume_residual_{name}"] = st.spring_residual, st.volume_residual
    for name in names:
        out[f"ms_{name}"] = min(times[name])
        out[f"speedup_{name}"] = out["ms_base"] / out[f"ms_{name}"]
    out.update(rounds=rounds, frames=frames)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.phase_count", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--meshes", default=MESHES)
    ap.add_argument("--methods", default="jacobi,gauss_seidel")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=str(REPO / "bench" / "results"))
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    rows = []
    for mesh in args.meshes.split(","):
        for method in args.methods.split(","):
            r = measure(mesh, method, args.device, args.frames, args.rounds)
            parts = [f"{v} {r[f'ms_{v}']:.3f} ({r[f'launches_{v}']} launches)" for v in VARIANTS if f"ms_{v}" in r]
            log(f"{mesh} N={r['n_vertices']} {method}{' (block loop)' if r['block_loop'] else ''}: "
                + " / ".join(parts) + " ms/frame -> x" + "/".join(f"{r[f'speedup_{v}']:.2f}" for v in VARIANTS
                                                          if f"ms_{v}" in r))
            rows.append(r)
    print_table(rows, ["mesh", "n_vertices", "method", "ms_base", "ms_sums", "ms_one_pass", "launches_base",
                       "launches_sums", "launches_one_pass"], "phases a frame:")
    meta = metadata(args.device, False)
    write_csv(Path(args.out), "phase_count", meta, rows)
    write_json(Path(args.out), "phase_count", meta, {"rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
