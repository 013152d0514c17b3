"""The face-row gathers' layout: does what the slices did for the spring pass (bench.spring_layout:
0.81x at 1M vertices, H100) hold for the gathers over each vertex's triangles (`face_pair` rows,
read by the surface, force and area-floor passes, ~0.4 ms of the 1M frame)? Two gathers, each
over CSR rows (the solver's layout) and over SELL-32 slices of the same rows (mesh.spring_rows:
entry k of a warp's 32 vertices side by side), as CUDA graphs of REPS launches alternating round
by round:

- `normal`: forces.vertex_normal's area-weighted normal (positions, the walk's carry of k), the
  solver's own gather over either layout's rows (forces.vertex_normal_span);
- `drag`: a gather of positions and velocities a triangle, the force pass's heaviest part
  (forces.vertex_drag reads both), here the plain sum of each triangle's corner velocities
  weighted by its area vector.

Each sliced gather visits a vertex's rows in their CSR order, so it gives the CSR gather's bits
(checked each run).

    python -m bench.face_layout [--device cuda] [--meshes icosphere:4,sphere:100000,sphere:1000000] [--rounds 8]
"""
from __future__ import annotations

import numpy as np
import warp as wp

from solver import forces
from solver.mesh import SLICE_ROWS, spring_rows

from .common import log
from .scaling import stepped_scene
from .spring_variants import alternating_medians, variant_bench_main

wp.set_module_options({"enable_backward": False})

REPS = 20
MESHES = "icosphere:4,sphere:100000,sphere:1000000"
VARIANTS = ("normal_csr", "normal_sliced", "drag_csr", "drag_sliced")


@wp.func
def row_drag(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), face_pair: wp.array(dtype=wp.vec2i),
             row: wp.vec3i, i: int):
    """Sum over vertex i's triangles of (a . mean corner velocity) x mean corner velocity, a the
    area vector: the drag's loads (two positions, two velocities a row, k carried) and its shape."""
    xi = x[i]
    vi = v[i]
    f = wp.vec3(0.0)
    k_last = int(-1)
    xk = wp.vec3(0.0)
    vk = wp.vec3(0.0)
    for s in range(row[0], row[1], row[2]):
        jk = face_pair[s]
        xj = xk
        vj = vk
        if jk[0] != k_last:
            xj = x[jk[0]]
            vj = v[jk[0]]
        xk = x[jk[1]]
        vk = v[jk[1]]
        k_last = jk[1]
        vf = (vi + vj + vk) / 3.0
        f -= wp.max(wp.dot(wp.cross(xj - xi, xk - xi), vf), 0.0) * vf
    return f


@wp.kernel
def normal_pass(x: wp.array(dtype=wp.vec3), rows: wp.array(dtype=wp.vec3i), face_pair: wp.array(dtype=wp.vec2i),
                out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    row = rows[i]
    out[i] = forces.vertex_normal_span(x, face_pair, row[0], row[1], row[2], i)


@wp.kernel
def drag_pass(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), rows: wp.array(dtype=wp.vec3i),
              face_pair: wp.array(dtype=wp.vec2i), out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = row_drag(x, v, face_pair, rows[i], i)


def face_layouts(sim):
    """{'csr' | 'sliced': (rows, face_pair)} of the sim's face rows on its device."""
    t, dev = sim.topology, sim.device
    out = {}
    for name, width in (("csr", 1), ("sliced", SLICE_ROWS)):
        rows, pos, total = spring_rows(t.face_offsets, width)
        pairs = np.zeros((total, 2), dtype=np.int32)  # (padding: never read)
        pairs[pos] = t.face_pair
        out[name] = (wp.array(rows, dtype=wp.vec3i, device=dev), wp.array(pairs, dtype=wp.vec2i, device=dev))
    return out


def measure(mesh: str, device: str, rounds: int) -> dict:
    sim = stepped_scene(mesh, device, "jacobi")
    n = sim.n_vertices
    v = wp.array(np.random.default_rng(5).normal(size=(n, 3)).astype(np.float32), dtype=wp.vec3, device=device)
    lay = face_layouts(sim)
    outs = {k: wp.zeros(n, dtype=wp.vec3, device=device) for k in VARIANTS}
    fns = {}
    for name in ("csr", "sliced"):
        rows, pairs = lay[name]
        fns[f"normal_{name}"] = (lambda r=rows, p=pairs, o=outs[f"normal_{name}"]:
                                 wp.launch(normal_pass, n, inputs=[sim.x, r, p], outputs=[o], device=device))
        fns[f"drag_{name}"] = (lambda r=rows, p=pairs, o=outs[f"drag_{name}"]:
                               wp.launch(drag_pass, n, inputs=[sim.x, v, r, p], outputs=[o], device=device))
    for f in fns.values():
        f()
    wp.synchronize_device(device)
    same = {g: bool(np.array_equal(outs[f"{g}_csr"].numpy(), outs[f"{g}_sliced"].numpy())) for g in ("normal", "drag")}
    ms = alternating_medians(fns, device, rounds, REPS)
    row = {"mesh": mesh, "n_vertices": n, "rounds": rounds,
           "padding": float(lay["sliced"][1].shape[0] / len(sim.topology.face_pair) - 1)}
    row |= {f"ms_{k}": val for k, val in ms.items()}
    row |= {f"{g}_sliced_over_csr": ms[f"{g}_sliced"] / ms[f"{g}_csr"] for g in ("normal", "drag")}
    row |= {f"{g}_bits_of_csr": val for g, val in same.items()}
    log(f"{mesh} ({n} vertices, padding {row['padding']:.1%}): ms a pass " + ", ".join(f"{k} {val:.4f}" for k, val in
                                                                                       ms.items())
        + "; sliced gives the CSR bits: " + ", ".join(f"{g} {val}" for g, val in same.items()))
    return row


def main(argv=None) -> int:
    return variant_bench_main("face_layout", __doc__, MESHES, measure,
                              ["mesh", "n_vertices", "padding", "ms_normal_csr", "ms_normal_sliced", "ms_drag_csr",
                               "ms_drag_sliced", "normal_sliced_over_csr", "drag_sliced_over_csr"],
                              "the face-row gathers by layout, ms (median of rounds)", argv)


if __name__ == "__main__":
    raise SystemExit(main())
