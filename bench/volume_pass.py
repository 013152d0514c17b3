"""The volume gather's two block sums (V and sum w |grad V|^2) as one tile sum or two, against the
gradient alone: the force pass's lesson (bench.force_pass: one tile sum of the 22-column row took
0.63x the time of 22 at 100k on an H100) applied to `constraints.volume_partials`, which runs six
times a Jacobi frame (66 µs each at 1M on an H100, session 25's kernel profile). Since session 27
the solver sums the pair as one wp.vec2d; `two_sums` is the kernel before that.

On the timed scene (bench/scenes.py) after a few frames, each variant is a CUDA graph of REPS
launches; the variants alternate round by round:

- `partials`: constraints.volume_partials as the solver runs it (one tile sum of (share, weight)
  as a wp.vec2d, reduce.block_partial_row);
- `two_sums`: the same with a tile sum each (reduce.block_partial twice: the solver until session 26);
- `gradient`: grad V alone, no sums (what the sums cost over it).

The block sums of `partials` are checked against `two_sums`' (largest difference over the larger
sum). CPU: blocks of one thread unless wp.config.enable_cpu_blocks (256 fibers, as the test runs).

    python -m bench.volume_pass [--device cuda] [--meshes icosphere:4,sphere:100000,sphere:1000000] [--rounds 8]
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import warp as wp

from solver.constraints import volume_partials, volume_terms
from solver.reduce import block_partial, block_width, n_blocks
from solver.types import Body

from .common import bench_parser, log, metadata, print_table, write_csv, write_json
from .scaling import stepped_scene
from .spring_variants import alternating_medians

wp.set_module_options({"enable_backward": False})

REPS = 20  # launches a timed graph
MESHES = "icosphere:4,sphere:100000,sphere:1000000"


@wp.kernel
def volume_partials_two_sums(
    # Model:
    inv_mass_rest: wp.array(dtype=float),
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    width: int,
    # State in:
    body: wp.array(dtype=Body),
    p: wp.array(dtype=wp.vec3),
    # State out:
    grad: wp.array(dtype=wp.vec3),
    partials: wp.array2d(dtype=wp.float64),
):
    """constraints.volume_partials with a tile sum for each of share and weight (the solver until
    session 26; GPU blocks only: no width-1 branch)."""
    blk, lane = wp.tid()
    i = blk * width + lane
    share = wp.float64(0.0)
    weight = wp.float64(0.0)
    if i < p.shape[0]:
        g, share, weight = volume_terms(p, face_offsets, face_pair, inv_mass_rest, body[0].mass_scale, i)
        grad[i] = g
    block_partial(share, 0, blk, lane, partials)
    block_partial(weight, 1, blk, lane, partials)


@wp.kernel
def volume_gradient_only(
    inv_mass_rest: wp.array(dtype=float),
    face_offsets: wp.array(dtype=int),
    face_pair: wp.array(dtype=wp.vec2i),
    body: wp.array(dtype=Body),
    p: wp.array(dtype=wp.vec3),
    grad: wp.array(dtype=wp.vec3),
):
    """grad V alone (the shares volume_terms returns are dropped)."""
    i = wp.tid()
    g, share, weight = volume_terms(p, face_offsets, face_pair, inv_mass_rest, body[0].mass_scale, i)
    grad[i] = g


def launchers(sim):
    """{variant: fn launching it once} and {variant: its (2, blocks) block sums}."""
    n, dev = sim.n_vertices, sim.device
    w = block_width(dev)
    blocks = n_blocks(n, w)
    grad = wp.zeros_like(sim.x)
    part = {k: wp.zeros((2, blocks), dtype=wp.float64, device=dev) for k in ("partials", "two_sums")}
    model = [sim.d_inv_mass, sim.d_face_offsets, sim.d_face_pair]

    def launch(kernel, key):
        return lambda: wp.launch(kernel, (blocks, w), block_dim=w, device=dev, inputs=model + [w, sim.body, sim.x],
                                 outputs=[grad, part[key]])
    return {"partials": launch(volume_partials, "partials"), "two_sums": launch(volume_partials_two_sums, "two_sums"),
            "gradient": lambda: wp.launch(volume_gradient_only, n, device=dev, inputs=model + [sim.body, sim.x],
                                          outputs=[grad])}, part


def measure(mesh: str, device: str, rounds: int) -> dict:
    sim = stepped_scene(mesh, device, "jacobi")
    fns, part = launchers(sim)
    for f in fns.values():
        f()
    wp.synchronize_device(device)
    ref, one = part["two_sums"].numpy(), part["partials"].numpy()
    agree = float(np.abs(one - ref).max() / np.abs(ref).sum(axis=1).max())
    ms = alternating_medians(fns, device, rounds, REPS)
    row = {"mesh": mesh, "n_vertices": sim.n_vertices, "rounds": rounds} | {f"ms_{k}": v for k, v in ms.items()}
    row |= {f"{k}_over_two_sums": ms[k] / ms["two_sums"] for k in ("partials", "gradient")}
    row["partials_sums_vs_two_sums"] = agree
    log(f"{mesh} ({sim.n_vertices} vertices): ms a pass " + ", ".join(f"{k} {v:.4f}" for k, v in ms.items())
        + f"; block sums against two_sums' {agree:.1e}")
    return row


def main(argv=None) -> int:
    ap = bench_parser("volume_pass", __doc__, device="cuda", meshes=MESHES)
    ap.add_argument("--rounds", type=int, default=8)
    a = ap.parse_args(argv)
    wp.init()
    rows = [measure(m, a.device, a.rounds) for m in a.meshes.split(",")]
    print_table(rows, ["mesh", "n_vertices", "ms_two_sums", "ms_partials", "ms_gradient",
                       "partials_over_two_sums", "gradient_over_two_sums"], "the volume gather, ms (median of rounds)")
    tag = a.device.split(":")[0]
    meta = metadata(a.device, False)
    out = Path(a.out)
    write_csv(out, f"volume_pass_{tag}", meta, rows)
    write_json(out, f"volume_pass_{tag}", meta, {"rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
