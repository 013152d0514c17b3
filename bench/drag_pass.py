"""The drag's arithmetic, now (forces.vertex_drag) against as it was before session 23 (`plain`:
|vf|, the projected area a . vf / |vf| and the unit normal, three square roots and six
divisions a face corner, a branch on facing), side by side in one run, and the whole force pass
(forces.apply_forces) beside them for its share.

Each variant is a kernel writing every vertex's drag, on the timed scene (bench/scenes.py) after a
few frames, so the velocities and the spin are the scene's. CUDA: each as a graph of REPS
launches; CPU: launches in a loop (one thread, as Warp runs a CPU kernel). The variants alternate
for `--rounds` rounds and the median is taken; the two drags are checked to agree (largest
difference over the largest vertex force).

    python -m bench.drag_pass [--device cpu|cuda] [--meshes sphere:20000,sphere:100000] [--rounds 8]

Writes drag_pass_<device>.json / .csv and a PNG chart (ms per pass, each variant, each mesh).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import warp as wp

from solver import forces
from solver.approx import length_approx
from solver.types import MOMENT_COLUMNS, Body, Control, Params

from .common import bench_parser, chart_beside, log, metadata, write_csv, write_json
from .scaling import stepped_scene
from .spring_variants import alternating_medians

wp.set_module_options({"enable_backward": False})

REPS = 20  # launches a timed graph (CUDA) or loop (CPU)


@wp.func
def plain_vertex_drag(params: Params, face_offsets: wp.array(dtype=int), face_pair: wp.array(dtype=wp.vec2i),
                      x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), com: wp.vec3, omega: wp.vec3,
                      wind: wp.vec3, i: int):
    """forces.vertex_drag as the solver wrote it up to session 22 (the baseline)."""
    xi = x[i]
    half_rho_cd = float(wp.float64(0.5) * params.ambient_density * params.drag_coefficient)
    half_rho_cf = float(wp.float64(0.5) * params.ambient_density * params.skin_friction)
    f = wp.vec3(0.0)
    for s in range(face_offsets[i], face_offsets[i + 1]):
        jk = face_pair[s]
        xj = x[jk[0]]
        xk = x[jk[1]]
        centre = wp.div_approx(xi + xj + xk, 3.0)
        vf = wp.div_approx(v[i] + v[jk[0]] + v[jk[1]], 3.0) + wp.cross(omega, centre - com) - wind
        speed = length_approx(vf)
        if speed > 0.0:
            area_normal = 0.5 * wp.cross(xj - xi, xk - xi)
            facing = wp.div_approx(wp.dot(area_normal, vf), speed)
            if facing > 0.0:
                f -= wp.div_approx(half_rho_cd * facing * speed, 3.0) * vf
            area = length_approx(area_normal)
            if area > 0.0:
                n = wp.div_approx(area_normal, area)
                vt = vf - wp.dot(vf, n) * n
                f -= wp.div_approx(half_rho_cf * area * length_approx(vt), 3.0) * vt
    return f


def drag_kernel(vertex_drag):
    """A kernel writing every vertex's drag as `vertex_drag` (a wp.func of forces.vertex_drag's
    signature) forms it: one kernel body for both variants."""
    @wp.kernel(module="unique")
    def kernel(params: Params, face_offsets: wp.array(dtype=int), face_pair: wp.array(dtype=wp.vec2i),
               control: wp.array(dtype=Control), body: wp.array(dtype=Body), x: wp.array(dtype=wp.vec3),
               v: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        b = body[0]
        out[i] = vertex_drag(params, face_offsets, face_pair, x, v, wp.vec3(b.com), wp.vec3(b.omega),
                             wp.vec3(control[0].wind), i)
    return kernel


drag_now = drag_kernel(forces.vertex_drag)
drag_plain = drag_kernel(plain_vertex_drag)


def launchers(sim):
    """{variant: fn launching it once}; and the drag arrays the two drag variants write."""
    n, dev = sim.n_vertices, sim.device
    drag = {k: wp.zeros(n, dtype=wp.vec3, device=dev) for k in ("now", "plain")}
    common = [sim.params, sim.d_face_offsets, sim.d_face_pair, sim.control, sim.body, sim.x, sim.v]
    v_out = wp.zeros_like(sim.v)
    moments = wp.zeros((MOMENT_COLUMNS, n), dtype=wp.float64, device=dev)
    model, state = sim.force_pass_inputs(1.0 / 60.0)
    return {
        "now": lambda: wp.launch(drag_now, n, device=dev, inputs=common, outputs=[drag["now"]]),
        "plain": lambda: wp.launch(drag_plain, n, device=dev, inputs=common, outputs=[drag["plain"]]),
        "force_pass": lambda: wp.launch(forces.apply_forces, n, device=dev, inputs=model + state, outputs=[v_out, moments]),
    }, drag


def measure(mesh: str, device: str, rounds: int) -> dict:
    sim = stepped_scene(mesh, device, "gauss_seidel")
    fns, drag = launchers(sim)
    ms = alternating_medians(fns, device, rounds, REPS, best_of=3)
    now, plain = drag["now"].numpy().astype(np.float64), drag["plain"].numpy().astype(np.float64)
    scale = float(np.abs(plain).max())
    row = {"mesh": mesh, "n_vertices": sim.n_vertices, "rounds": rounds, "reps": REPS,
           "max_difference_over_largest": float(np.abs(now - plain).max() / scale) if scale > 0 else float("nan")}
    for k, v in ms.items():
        row[f"ms_{k}"] = v
    row["plain_over_now"] = row["ms_plain"] / row["ms_now"]
    return row


def chart(payload: dict, path: Path) -> Path:
    from . import charts

    plt = charts.plt
    rows = payload["rows"]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    labels = [f"{r['mesh']}\n({r['n_vertices']} vertices)" for r in rows]
    x = np.arange(len(rows))
    for k, (key, name) in enumerate((("ms_plain", "drag, before (plain)"), ("ms_now", "drag, now"),
                                     ("ms_force_pass", "whole force pass, now"))):
        ax.bar(x + (k - 1) * 0.27, [r[key] for r in rows], 0.27, label=name)
    for xi, r in zip(x, rows):
        ax.annotate(f"{r['plain_over_now']:.2f}x", (xi - 0.14, max(r["ms_plain"], r["ms_now"])), ha="center",
                    va="bottom", fontsize=8)
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("ms a pass (median)")
    ax.set_title(f"The drag's arithmetic, {payload['meta']['device_name']}", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, axis="y", alpha=0.3)
    return charts.save(fig, payload["meta"], path, dpi=80)


def main(argv=None) -> int:
    ap = bench_parser("drag_pass", __doc__, device="cpu", meshes="sphere:20000")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--no-charts", action="store_true", help="write CSV/JSON only")
    args = ap.parse_args(argv)
    wp.init()
    rows = []
    for mesh in args.meshes.split(","):
        r = measure(mesh, args.device, args.rounds)
        rows.append(r)
        log(f"{mesh} ({r['n_vertices']} vertices) on {args.device}: drag before {r['ms_plain']:.4f} ms, now "
            f"{r['ms_now']:.4f} ms ({r['plain_over_now']:.2f}x); whole force pass {r['ms_force_pass']:.4f} ms; "
            f"the two drags differ by {r['max_difference_over_largest']:.1e} of the largest")
    meta = metadata(args.device, False)
    out = Path(args.out)
    tag = args.device.split(":")[0]
    write_csv(out, f"drag_pass_{tag}", meta, rows)
    path = write_json(out, f"drag_pass_{tag}", meta, {"rows": rows})
    if not args.no_charts:
        chart_beside(path, chart)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
