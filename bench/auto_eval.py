"""Does `fidelity: auto` meet its tolerance on a scene it was not measured on? (issue: fidelity)

    python -m bench.auto_eval [--device cpu] [--out bench/results]

The table auto reads (bench/results/speed_accuracy_<device>.csv) is measured on accuracy.py's
scene. The held-out scene changes what that scene fixes: the outlet sits 50 degrees up from the
bottom pole instead of 30, the jet's tangential share is 0.6 instead of 0.25 (a harder spin), the
inflow is 0.3 mol/s for 0.4 s instead of 0.4 mol/s for 0.3 s. Its reference is computed the same
way (the table's reference setting, Jacobi, on the held-out scene), then every setting of the
table is run on the held-out scene and scored with accuracy.metrics (same error: max of the CoM,
orientation, volume, pressure and spin errors).

For each (tolerance, frame budget) auto's choice from the table is compared with the held-out
truth: did it meet the tolerance there, and how does its cost compare with the cheapest setting
that meets the tolerance on the held-out scene (the oracle)? Writes auto_eval_<device>.json/.csv.
"""
from __future__ import annotations

import contextlib
import json
import math
import sys
from pathlib import Path

import numpy as np

from . import accuracy
from .common import REPO, RESULTS, bench_parser, log, metadata, print_table, write_csv, write_json

# (error tolerance, frame budget ms, shape needed: shell only)
CASES = [(0.1, 16.0, False), (0.3, 16.0, False), (0.3, 5.0, False), (0.5, 2.0, False),
         (1.0, 16.0, True), (1.5, 16.0, True), (1.5, 5.0, True), (2.0, 5.0, True)]
MARGINS = (1.0, 2.0)  # solver.auto_margin: 1 = trust the table as measured; 2 = the default


@contextlib.contextmanager
def held_out_scene():
    saved = (accuracy.OUTLET_DIR, accuracy.TANGENT, accuracy.INFLOW, accuracy.INFLATE_FRAMES)
    a = math.radians(50)
    accuracy.OUTLET_DIR = np.array([math.sin(a), 0.0, -math.cos(a)])
    accuracy.TANGENT = np.array([0.0, 2.4, 0.0])  # run_scene adds 0.25 * TANGENT: a 0.6 share
    accuracy.INFLOW = 0.3
    accuracy.INFLATE_FRAMES = 24
    try:
        yield
    finally:
        accuracy.OUTLET_DIR, accuracy.TANGENT, accuracy.INFLOW, accuracy.INFLATE_FRAMES = saved


def main(argv=None) -> int:
    from solver.auto import choose, load_table

    ap = bench_parser("auto_eval", __doc__, device="cpu")
    args = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    wp.init()
    out = Path(args.out)
    meta = metadata(args.device, False)
    table_path = RESULTS / f"speed_accuracy_{meta['device_tag']}.csv"
    rows, table_meta = load_table(table_path)
    ref_cfg = json.loads((RESULTS / f"accuracy_{meta['device_tag']}.json").read_text())["reference"]
    log(f"auto held-out evaluation on {meta['device_name']}: {len(rows)} table settings, reference "
        f"icosphere:{ref_cfg['subdiv']} {ref_cfg['method']} {ref_cfg['substeps']} x {ref_cfg['iterations']}")
    with held_out_scene():
        ref = accuracy.run_scene(args.device, ref_cfg["subdiv"], ref_cfg["iterations"], ref_cfg["substeps"],
                                 ref_cfg["method"])
        finer = accuracy.run_scene(args.device, ref_cfg["subdiv"], ref_cfg["iterations"], 2 * ref_cfg["substeps"],
                                   ref_cfg["method"])
        uncertainty = accuracy.metrics(finer, ref)["error"]
        log(f"held-out reference: finite={ref['finite']}, halving its step changes it by {uncertainty:.3g}")
        scored = []
        for r in rows:
            shell = r["fidelity"] == "shell"  # rigid rows carry '-' for the shell-only settings
            run = accuracy.run_scene(args.device, r["subdiv"], r["iterations"] if shell else 1, r["substeps"],
                                     r["method"] if shell else "gauss_seidel",
                                     r["reaction"], fidelity=r["fidelity"], pbd=r.get("pbd", False),
                                     predicted_volume=r.get("predicted_volume", False))
            m = accuracy.metrics(run, ref)
            scored.append({**r, "table_error": r["error"], "heldout_error": m["error"],
                           "heldout_ms": run["ms_frame"], "heldout_finite": bool(run["finite"])})
            log(f"  {r['fidelity']:>5} icosphere:{r['subdiv']} {r['method']:>12} {r['substeps']:>2} x "
                f"{r['iterations']:>2}: table error {r['error']:.3g}, held-out {m['error']:.3g} at {run['ms_frame']:.3g} ms")
    results = []
    for (tol, budget, shape), margin in [(c, m) for m in MARGINS for c in CASES]:
        pick, why = choose(rows, tol / margin, budget, shape)
        mine = next(s for s in scored if all(s[k] == pick[k] for k in ("fidelity", "subdiv", "method", "iterations",
                                                                          "substeps", "reaction", "pbd",
                                                                          "predicted_volume")))
        ok = [s for s in scored if s["heldout_error"] <= tol and s["ms"] <= budget
              and not (shape and s["fidelity"] == "rigid")]
        oracle = min(ok, key=lambda s: s["ms"]) if ok else None
        results.append({
            "tolerance": tol, "margin": margin, "budget_ms": budget, "shape_needed": shape, "why": why,
            "auto": accuracy.label(pick), "auto_ms_table": pick["ms"], "auto_error_table": pick["error"],
            "auto_error_heldout": mine["heldout_error"], "met_on_heldout": mine["heldout_error"] <= tol,
            "oracle": accuracy.label(oracle) if oracle else "none meets it",
            "oracle_ms_table": oracle["ms"] if oracle else math.nan,
            "auto_cost_over_oracle": pick["ms"] / oracle["ms"] if oracle else math.nan,
        })
    print_table(results, ["tolerance", "margin", "budget_ms", "shape_needed", "auto", "auto_error_table", "auto_error_heldout",
                          "met_on_heldout", "oracle", "auto_cost_over_oracle"], "auto on the held-out scene:")
    for m in MARGINS:
        mine = [r for r in results if r["margin"] == m]
        met = [r for r in mine if r["met_on_heldout"]]
        ratios = [r["auto_cost_over_oracle"] for r in met if math.isfinite(r["auto_cost_over_oracle"])]
        log(f"margin {m:g}: tolerance met on the held-out scene in {len(met)} of {len(mine)} cases; "
            f"cost / cheapest that meets it where met: " + ", ".join(f"{x:.2f}" for x in ratios))
    payload = {"table": str(table_path.relative_to(REPO)), "table_meta": table_meta,
               "scene": "held-out: outlet 50 deg up, tangential jet share 0.6, inflow 0.3 mol/s for 0.4 s",
               "reference": ref_cfg, "reference_uncertainty": uncertainty, "cases": results, "settings": scored}
    write_json(out, "auto_eval", meta, payload)
    write_csv(out, "auto_eval", meta, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
