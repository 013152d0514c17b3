"""What the whole-body shape spring (shell.shape_frequency) buys, against the converged springs.

Scene: the 2.6k-vertex (icosphere:4) 28 cm helium balloon at 3 kPa rising from rest in still air
for 1 s (drag on its upper half only). Reference: the paper's springs alone, converged (32
substeps x 40 iterations; from 16 x 40 it changes the speed by 0.18%). Swept: the
shape spring's frequency at the default 4 x 10, and 40 Hz at the reference's 32 x 40 (where the
springs already hold the shape, the spring should change nothing). Reported: rise speed and
height against the reference, the dent (1 - min |x - c| / mean), the largest edge strain, and
the cost per frame. test/test_solver_shape.py asserts on the same measurement (rise()).
    python -m bench.shape_spring [--device cpu] [--out bench/results]
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .common import bench_parser, log, make_sim, metadata, write_csv, write_json

G = 9.80665
FREQUENCIES = (0.0, 10.0, 20.0, 40.0, 80.0)


def rise(device: str, shape_frequency: float, substeps: int = 4, iterations: int = 10) -> dict:
    sim = make_sim({"mesh": {"path": "icosphere:4", "size": 0.28}, "gas": {"initial_excess_pressure": 3000.0},
                    "forces": {"gravity": [0.0, 0.0, -G], "buoyancy": True},
                    "shell": {"shape_frequency": shape_frequency},
                    "solver": {"device": device, "guards": False, "substeps": substeps, "iterations": iterations}})
    e = sim.topology.springs[:sim.topology.n_structural]
    x0 = sim.vertices()
    rest = np.linalg.norm(x0[e[:, 0]] - x0[e[:, 1]], axis=1)
    z0 = sim.state().com[2]
    sim.step()  # compile / warm
    t0 = time.perf_counter()
    for _ in range(59):
        sim.step()
    ms = 1e3 * (time.perf_counter() - t0) / 59
    x = sim.vertices()
    r = np.linalg.norm(x - x.mean(0), axis=1)
    scale = float(sim.body.numpy()[0]["rest_scale"])
    st = sim.state()
    return {"shape_frequency_hz": shape_frequency, "substeps": substeps, "iterations": iterations,
            "rise_speed": st.linear_velocity[2], "rise_height": st.com[2] - z0, "dent": 1.0 - r.min() / r.mean(),
            "bulge": r.max() / r.mean() - 1.0,
            "edge_strain_max": float(np.abs(np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1) / (rest * scale) - 1).max()),
            "ms_per_frame": ms}


def main(argv=None) -> int:
    ap = bench_parser("shape_spring", __doc__, device="cpu")
    args = ap.parse_args(argv)
    meta = metadata(args.device, False)
    ref = rise(args.device, 0.0, 32, 40)
    half = rise(args.device, 0.0, 16, 40)
    rows = [dict(ref, case="reference: springs alone, 32 x 40"), dict(half, case="springs alone, 16 x 40")]
    rows += [dict(rise(args.device, f), case=f"{f:g} Hz, 4 x 10") for f in FREQUENCIES]
    rows.append(dict(rise(args.device, 40.0, 32, 40), case="40 Hz, 32 x 40"))
    for r in rows:
        r["speed_error"] = r["rise_speed"] / ref["rise_speed"] - 1
        r["height_error"] = r["rise_height"] / ref["rise_height"] - 1
        log(f"{r['case']:>34}: speed {r['rise_speed']:.4f} m/s ({100 * r['speed_error']:+.2f}%), height "
            f"{100 * r['height_error']:+.2f}%, dent {100 * r['dent']:.2f}%, strain {r['edge_strain_max']:.4f}, "
            f"{r['ms_per_frame']:.1f} ms/frame")
    out = Path(args.out)
    write_csv(out, "shape_spring", meta, rows)
    write_json(out, "shape_spring", meta, {"rows": rows, "scene": __doc__})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
