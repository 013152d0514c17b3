"""Where the force pass's time goes: the 22 moment columns' block sums against the force itself.

At 1M vertices on an H100 `forces.apply_forces_partials` took ~283 µs a substep, 1.6 spring
passes (bench.kernel_profile, session 25), of which the drag is ~84 µs (bench.drag_pass). On an
H100 (session 26) one tile sum of each row took 0.54x / 0.63x / 0.83x the 22 sums' time at 2.6k /
100k / 1M, with the same sums bit for bit, and the force alone 0.29-0.33x: bench/results/gpu/
h100_run26/README.md. This times, on the timed scene (bench/scenes.py) after a few frames, each as a graph of REPS launches
with the variants alternating round by round:

- `partials`: the solver's path from 50k vertices on a GPU: apply_forces_partials (since session
  26 one tile sum of each thread's 22-column row a block) + condense;
- `columns`: that kernel as it was before, 22 tile sums a block, one a column (the baseline);
- `table`: the path below 50k: apply_forces writing the (22, N) float64 table, then
  reduce.block_sums and condense;
- `velocity`: the force and velocity update alone, no moments (what the moments cost over it).

The moment sums of `table` and `columns` are checked against `partials`' (largest difference over
the largest column value). On the CPU, blocks are one thread wide (tile sums of one value) unless
wp.config.enable_cpu_blocks runs them as 256 fibers, as the test does.

    python -m bench.force_pass [--device cuda] [--meshes icosphere:4,sphere:100000,sphere:1000000] [--rounds 8]
"""
from __future__ import annotations

import numpy as np
import warp as wp

from solver import forces
from solver.reduce import block_partial, block_sums, block_width, condense, n_blocks
from solver.types import MOMENT_COLUMNS, Body, Control, MomentRow, Params

from .common import log
from .scaling import stepped_scene
from .spring_variants import alternating_medians, variant_bench_main

wp.set_module_options({"enable_backward": False})

REPS = 20  # launches a timed graph
MESHES = "icosphere:4,sphere:100000,sphere:1000000"


@wp.kernel
def apply_forces_columns(
    # Model:
    params: Params,
    dt: float,
    mass_rest: wp.array(dtype=float),
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    width: int,
    # Control:
    control: wp.array(dtype=Control),
    # State in:
    body: wp.array(dtype=Body),
    x: wp.array(dtype=wp.vec3),
    weight_columns: wp.array2d(dtype=wp.float64),
    volume_grad: wp.array(dtype=wp.vec3),
    corner_dm_inv: wp.array(dtype=wp.mat22),
    corner_area0: wp.array(dtype=float),
    v: wp.array(dtype=wp.vec3),
    # State out:
    v_out: wp.array(dtype=wp.vec3),
    partials: wp.array2d(dtype=wp.float64),
):
    """forces.apply_forces_partials as it was up to session 26 (the baseline): one tile sum a
    column, 22 a block."""
    blk, lane = wp.tid()
    i = blk * width + lane
    row = MomentRow()
    if i < x.shape[0]:
        md, r, vd, fd = forces.force_vertex_moments(params, dt, mass_rest, face_offsets, face_pair, control[0],
                                                    body[0], x, weight_columns, volume_grad, corner_dm_inv,
                                                    corner_area0, v, v_out, i)
        row = forces.moment_row(md, r, vd, fd)
    for k in range(MOMENT_COLUMNS):
        block_partial(row[k], k, blk, lane, partials)


@wp.kernel
def apply_forces_velocity(
    params: Params,
    dt: float,
    mass_rest: wp.array(dtype=float),
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    control: wp.array(dtype=Control),
    body: wp.array(dtype=Body),
    x: wp.array(dtype=wp.vec3),
    weight_columns: wp.array2d(dtype=wp.float64),
    volume_grad: wp.array(dtype=wp.vec3),
    corner_dm_inv: wp.array(dtype=wp.mat22),
    corner_area0: wp.array(dtype=float),
    v: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """The force pass's velocity update alone (the moments it returns are dropped)."""
    i = wp.tid()
    forces.force_vertex_moments(params, dt, mass_rest, face_offsets, face_pair, control[0], body[0], x,
                                weight_columns, volume_grad, corner_dm_inv, corner_area0, v, v_out, i)


def launchers(sim):
    """{variant: fn launching it once} and {variant: its (22, 1) moment sums}."""
    n, dev = sim.n_vertices, sim.device
    w = block_width(dev)  # 256 on a GPU; on the CPU 1, or 256 with wp.config.enable_cpu_blocks (fibers)
    blocks = n_blocks(n, w)
    model, state = sim.force_pass_inputs(1.0 / 60.0)
    v_out = wp.zeros_like(sim.v)
    table = wp.zeros((MOMENT_COLUMNS, n), dtype=wp.float64, device=dev)
    part = {k: wp.zeros((MOMENT_COLUMNS, blocks), dtype=wp.float64, device=dev) for k in ("partials", "table", "columns")}
    sums = {k: wp.zeros((MOMENT_COLUMNS, 1), dtype=wp.float64, device=dev) for k in part}

    def fold(k):
        wp.launch(condense, (MOMENT_COLUMNS, w), block_dim=w, device=dev, inputs=[part[k], blocks, w], outputs=[sums[k]])

    def partials():
        wp.launch(forces.apply_forces_partials, (blocks, w), block_dim=w, device=dev, inputs=model + [w] + state,
                  outputs=[v_out, part["partials"]])
        fold("partials")

    def tabled():
        wp.launch(forces.apply_forces, n, device=dev, inputs=model + state, outputs=[v_out, table])
        wp.launch(block_sums, (MOMENT_COLUMNS, blocks, w), block_dim=w, device=dev, inputs=[table, w],
                  outputs=[part["table"]])
        fold("table")

    def columns():
        wp.launch(apply_forces_columns, (blocks, w), block_dim=w, device=dev, inputs=model + [w] + state,
                  outputs=[v_out, part["columns"]])
        fold("columns")

    def velocity():
        wp.launch(apply_forces_velocity, n, device=dev, inputs=model + state, outputs=[v_out])

    return {"partials": partials, "columns": columns, "table": tabled, "velocity": velocity}, sums


def measure(mesh: str, device: str, rounds: int) -> dict:
    sim = stepped_scene(mesh, device, "jacobi")
    fns, sums = launchers(sim)
    for f in fns.values():  # each once, for the sums
        f()
    wp.synchronize_device(device)
    ref = sums["partials"].numpy()[:, 0]
    scale = np.abs(ref).max()
    agree = {k: float(np.abs(sums[k].numpy()[:, 0] - ref).max() / scale) for k in ("table", "columns")}
    ms = alternating_medians(fns, device, rounds, REPS)
    row = {"mesh": mesh, "n_vertices": sim.n_vertices, "rounds": rounds}
    row |= {f"ms_{k}": v for k, v in ms.items()}
    row |= {f"{k}_over_partials": ms[k] / ms["partials"] for k in ("columns", "table", "velocity")}
    row |= {f"{k}_sums_vs_partials": v for k, v in agree.items()}
    log(f"{mesh} ({sim.n_vertices} vertices): ms a pass " + ", ".join(f"{k} {v:.4f}" for k, v in ms.items())
        + f"; sums against partials' {agree['table']:.1e} (table), {agree['columns']:.1e} (columns)")
    return row


def main(argv=None) -> int:
    return variant_bench_main("force_pass", __doc__, MESHES, measure,
                              ["mesh", "n_vertices", "ms_partials", "ms_columns", "ms_table", "ms_velocity",
                               "columns_over_partials", "velocity_over_partials"],
                              "the force pass, ms (median of rounds)", argv)


if __name__ == "__main__":
    raise SystemExit(main())
