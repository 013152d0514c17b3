"""Newton's XPBD on our own meshes, beside our default path in the same process: the peer ratio
of issue #5 ("≥ 2× Newton's XPBD, springs only, same mesh and iterations") at the target sizes.

The CEO's probe (.baselines/newton_probe.py) builds its own icospheres (2.6k, 10k, 41k, 164k,
655k), so the target meshes of 100k and 1M vertices (Fibonacci spheres) had no Newton figure.
Here Newton gets the mesh our solver loads, in our numbering, and the same springs
(solver.mesh.shell_springs: structural + bending), at the probe's settings: one particle per
vertex, ke 1e3, no damping, no particle contact, `SolverXPBD(iterations=10)`, dt 1/60, one
substep a frame, CUDA graph. Our frame is the timed scene (bench/scenes.py) on the default path
of each method: the full model, not springs alone. Rounds alternate ours and Newton's, so drift
of the card's clock falls on both.

Newton's `ModelBuilder.add_spring` computes each rest length in Python (~10 µs a spring, a
minute at 1M vertices); `add_springs` below fills the same builder lists from NumPy instead.

    python -m bench.newton_peer --device cuda [--meshes sphere:100000,sphere:1000000] [--rounds 3]
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .common import (RESULTS, bench_parser, has_module, load_mesh_cached, log, make_sim, metadata, print_table, write_csv,
                     write_json)
from .scaling import steady_scene
from .scenes import SIZE, TIMING_ITERATIONS, timing_cfg

MESHES = "icosphere:4,sphere:100000,sphere:1000000"
SPRING_KE = 1.0e3  # N/m, the probe's stiffness
PARTICLE_MASS = 1.0e-3  # kg, the probe's


def add_springs(builder, pairs: np.ndarray, positions: np.ndarray, ke: float) -> None:
    """What `ModelBuilder.add_spring` does for each pair (Newton 1.8: append the indices, ke, kd 0,
    control 0 and the rest length |p_i - p_j| in float32), for all pairs at once."""
    pairs = np.asarray(pairs, dtype=np.int64)
    p = np.asarray(positions, dtype=np.float32)
    rest = np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1)
    builder.spring_indices.extend(pairs.reshape(-1).tolist())
    builder.spring_stiffness.extend([ke] * len(pairs))
    builder.spring_damping.extend([0.0] * len(pairs))
    builder.spring_control.extend([0.0] * len(pairs))
    builder.spring_rest_length.extend(rest.tolist())


class NewtonSprings:
    """Newton's XPBD on the mesh's springs; `frame()` advances one frame (one substep)."""

    def __init__(self, vertices: np.ndarray, pairs: np.ndarray, device: str, iterations: int = TIMING_ITERATIONS):
        import newton
        import warp as wp

        b = newton.ModelBuilder()
        n = len(vertices)
        b.add_particles(pos=[wp.vec3(*q) for q in np.asarray(vertices, dtype=np.float32)],
                        vel=[wp.vec3(0.0)] * n, mass=[PARTICLE_MASS] * n, radius=[1.0e-3] * n)
        add_springs(b, pairs, vertices, SPRING_KE)
        model = b.finalize(device=device)
        model.particle_max_velocity = 1.0e6
        model.particle_grid = None  # no particle-particle contact: springs only, as in the probe
        model.particle_max_radius = 0.0
        self.model, self.device = model, device
        self.solver = newton.solvers.SolverXPBD(model, iterations=iterations)
        self.s0, self.s1, self.ctrl = model.state(), model.state(), model.control()
        self.n_springs = model.spring_count
        self.graph = None

    def frame(self) -> None:
        self.s0.clear_forces()
        self.solver.step(self.s0, self.s1, self.ctrl, None, 1.0 / 60.0)
        self.s0, self.s1 = self.s1, self.s0

    def capture(self) -> None:
        """Two frames in one CUDA graph (the state swap returns to s0 after two)."""
        import warp as wp

        self.frame(); self.frame()
        with wp.ScopedCapture(device=self.device) as cap:
            self.frame(); self.frame()
        self.graph = cap.graph

    def time(self, frames: int) -> float:
        """ms a frame over `frames` (rounded to even) frames, graph-launched on CUDA."""
        import warp as wp

        wp.synchronize_device(self.device)
        t0 = time.perf_counter()
        if self.graph is not None:
            for _ in range(max(1, frames // 2)):
                wp.capture_launch(self.graph)
            n = 2 * max(1, frames // 2)
        else:
            for _ in range(frames):
                self.frame()
            n = frames
        wp.synchronize_device(self.device)
        return 1e3 * (time.perf_counter() - t0) / n

    def finite(self) -> bool:
        return bool(np.isfinite(self.s0.particle_q.numpy()).all())


def measure(mesh: str, methods: list[str], device: str, frames: int, rounds: int) -> list[dict]:
    import warp as wp

    from solver.mesh import shell_springs

    from . import perf

    shell = load_mesh_cached(mesh, SIZE)
    # (not the sims' Topology.springs: those are sorted by colour, which would scatter Newton's
    # per-spring accesses; shell_springs gives the same pairs in edge order, as the probe has them)
    pairs, n_structural = shell_springs(shell.faces)
    t0 = time.perf_counter()
    peer = NewtonSprings(shell.vertices, pairs, device)
    build_s = time.perf_counter() - t0
    if wp.get_device(device).is_cuda:
        peer.capture()
    sims = {}
    for m in methods:
        sims[m] = make_sim(timing_cfg(mesh, m, "geodesic", device))
        steady_scene(sims[m])
        perf.time_frames(sims[m], device, 10, warmup=10, per_frame=False)
    peer.time(10)
    newton_ms, ours_ms = [], {m: [] for m in methods}
    for _ in range(rounds):
        newton_ms.append(peer.time(frames))
        for m in methods:
            ours_ms[m].append(perf.time_frames(sims[m], device, frames, warmup=0, per_frame=False)["ms_mean"])
    row = {"mesh": mesh, "n_vertices": len(shell.vertices), "n_springs": len(pairs), "n_structural": n_structural,
           "newton_springs_match": int(peer.n_springs == len(pairs)), "newton_build_s": build_s,
           "ms_newton_xpbd": float(np.median(newton_ms)), "newton_finite": int(peer.finite())}
    for m in methods:
        row[f"ms_ours_{m}"] = float(np.median(ours_ms[m]))
        row[f"ours_{m}_over_newton"] = row[f"ms_ours_{m}"] / row["ms_newton_xpbd"]
        row[f"ours_{m}_ratio_spread"] = float(np.ptp(np.array(ours_ms[m]) / np.array(newton_ms)))
    return [row]


def peer_rows(meshes: list[str], device: str, frames: int, rounds: int = 3, allows=lambda mesh: True,
              methods: tuple[str, ...] = ("jacobi", "gauss_seidel")) -> tuple[list[dict], list[str]]:
    """measure() over `meshes` (main, bench.speed); (rows, notes). `allows(mesh)` False skips a
    mesh (the run's time budget); without newton installed, no rows and one note."""
    if not has_module("newton"):
        return [], ["newton not installed (pip install newton==1.8.0): no Newton on our meshes"]
    rows, notes = [], []
    for mesh in meshes:
        if not allows(mesh):
            notes.append(f"{mesh}: skipped (time budget)")
            continue
        try:
            rows += measure(mesh, list(methods), device, frames, rounds)
        except Exception as e:  # (e.g. a Newton release whose builder moved: the note says so, the run goes on)
            notes.append(f"{mesh}: not measured: {type(e).__name__}: {e}")
            log(f"  {notes[-1]}")
    return rows, notes


def main(argv=None) -> int:
    ap = bench_parser("newton_peer", __doc__, device="cuda", meshes=MESHES, out=False)
    ap.add_argument("--methods", default="jacobi,gauss_seidel")
    ap.add_argument("--frames", type=int, default=None, help="frames a round, each side (200 on CUDA, 20 on the CPU)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=RESULTS)
    a = ap.parse_args(argv)
    bad = sorted(set(a.methods.split(",")) - {"jacobi", "gauss_seidel"})
    if bad:
        ap.error(f"--methods: unknown {', '.join(bad)} (jacobi, gauss_seidel)")
    if not has_module("newton"):
        log("newton is not installed here (pip install newton==1.8.0): nothing to compare")
        return 2
    import warp as wp

    wp.init()
    methods = [m for m in a.methods.split(",") if m]
    frames = a.frames or (20 if a.device == "cpu" else 200)
    rows = []
    for mesh in [m for m in a.meshes.split(",") if m]:
        log(f"{mesh}: building Newton's model and ours")
        got, _ = peer_rows([mesh], a.device, frames, a.rounds, methods=tuple(methods))  # (failures logged)
        rows += got
        for r in got:
            log(f"{mesh}: {r['n_vertices']} vertices, {r['n_springs']} springs; ms/frame newton-xpbd "
                + f"{r['ms_newton_xpbd']:.3f} " + " ".join(f"{m} {r[f'ms_ours_{m}']:.3f}" for m in methods))
    if not rows:
        return 1
    cols = ["mesh", "n_vertices", "n_springs", "ms_newton_xpbd"] + [f"ms_ours_{m}" for m in methods] \
        + [f"ours_{m}_over_newton" for m in methods]
    print_table(rows, cols, "ours (full model, default path) and Newton's XPBD (springs only), ms/frame")
    meta = metadata(a.device, False)
    meta["newton"] = __import__("newton").__version__
    write_csv(a.out, "newton_peer", meta, rows)
    write_json(a.out, "newton_peer", meta, {"rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
