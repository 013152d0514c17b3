"""Parts 3 and 4: accuracy against a converged reference, physics checks, and the speed/accuracy
sweep with its Pareto front and a recommendation.

Scene ("inflate, then release from an offset outlet with a tangential jet"): a slack helium
balloon (0.28 m, 3 g shell, rubber holding 3000 Pa) is inflated at 0.4 mol/s with the outlet shut
for 0.3 s, then the inflow stops and the outlet (default 2e-5 m^2) opens fully until t = 1.5 s
(90 frames of 1/60 s). The outlet is the vertex 30 degrees up from the bottom pole towards +x
(the same point on every icosphere level: the levels are nested); the jet leaves along
normalize(n + 0.25 t) in the body frame, n the outward normal there and t = +y (tangential), so
the thrust both lifts and spins the balloon. Full model: gravity, buoyancy, drag, geodesic
reaction, rigid rotation. solver.guards off (fixed settings; see scenes.py).

Reference ("truth"): the same scene at substeps 16, iterations 50, on the finest icosphere of
the sweep, with the Jacobi spring solver; its convergence is checked by halving the step
(substeps 32) and, on full runs, by doubling the iterations (100). Why Jacobi: the Gauss-Seidel
sweep injects angular momentum into a taut (pre-strained) shell, a spurious spin that grows with
substeps x iterations (physics.py "spin without torque"), so a Gauss-Seidel run does not converge
as the step shrinks and cannot serve as the reference.
Error metrics of a run against the truth, over the 90 frames:
  com       RMS |c - c*| / 0.28 m (balloon size)
  orient    RMS rotation angle between q and q*, rad
  volume    RMS |V - V*| / V*
  pressure  RMS |dP - dP*| / max dP*   (excess pressure: the decay as gas leaves)
  omega     RMS |w - w*| / max |w*|   (angular-velocity profile)
  error     max of the five: the chart's y axis.
ms/frame of a sweep point: median over its frames (after the first) of the frame time with a
device synchronisation before and after (the state read-back of each frame is not timed).
"""
from __future__ import annotations

import math
import time

import numpy as np

from solver.config import PBD_LIMIT

from . import physics
from .common import log, make_sim, positions_finite, print_table, set_guards, solver_has, write_csv, write_json
from .perf import sync

SIZE = 0.28
FRAMES = 90
DT = 1.0 / 60.0
INFLATE_FRAMES = 18  # 0.3 s
INFLOW = 0.4  # mol/s
OUTLET_DIR = np.array([math.sin(math.radians(30)), 0.0, -math.cos(math.radians(30))])
TANGENT = np.array([0.0, 1.0, 0.0])
REF_SUBSTEPS, REF_ITERATIONS, REF_METHOD = 16, 50, "jacobi"
BUDGETS_MS = (1.0, 5.0, 16.0)


def scene_cfg(device: str, subdiv: int, iterations: int, substeps: int, method: str = "gauss_seidel",
              reaction: str = "geodesic", fidelity: str = "shell", pbd: bool = False,
              predicted_volume: bool = False, volume_every: int = 1) -> dict:
    from .common import geodesic_method

    n = 10 * 4 ** subdiv + 2
    cfg = set_guards({
        "mesh": {"path": f"icosphere:{subdiv}", "size": SIZE},
        "gas": {"species": "helium", "initial_excess_pressure": 0.0},
        "forces": {"reaction_distribution": reaction, "geodesic_method": geodesic_method(n)},
        "solver": {"device": device, "dt": DT, "iterations": iterations, "substeps": substeps, "method": method},
    }, False)
    if fidelity != "shell":
        cfg["solver"]["fidelity"] = fidelity
    if pbd:  # the PBD limit of the same solver
        cfg["shell"] = dict(PBD_LIMIT)
    # GPU Jacobi: each spring pass forms the next volume step (solver.predicted_volume_max_vertices),
    # on at any size for the predicted series, off for the others (the exact volume sequence)
    if solver_has("predicted_volume_max_vertices"):
        from solver.config import PREDICTED_VOLUME_ALWAYS

        cfg["solver"]["predicted_volume_max_vertices"] = PREDICTED_VOLUME_ALWAYS if predicted_volume else 0
    if solver_has("volume_every"):  # a volume step after every k-th spring pass; set even at 1, since
        cfg["solver"]["volume_every"] = volume_every  # the solver's own default for Jacobi is 2
    return cfg


def run_scene(device: str, subdiv: int, iterations: int, substeps: int, method: str = "gauss_seidel",
              reaction: str = "geodesic", frames: int = FRAMES, fidelity: str = "shell", pbd: bool = False,
              predicted_volume: bool = False, volume_every: int = 1) -> dict:
    sim = make_sim(scene_cfg(device, subdiv, iterations, substeps, method, reaction, fidelity, pbd, predicted_volume,
                             volume_every))
    x = sim.mesh.vertices
    target = OUTLET_DIR * 0.5 * SIZE
    outlet = int(np.argmin(np.linalg.norm(x - target, axis=1)))
    sim.set_outlet_vertex(outlet)
    n = x[outlet] / np.linalg.norm(x[outlet])
    sim.set_jet_direction(n + 0.25 * TANGENT)
    sim.inflate(INFLOW)
    rec = {k: [] for k in ("t", "com", "q", "volume", "dp", "omega", "residual")}
    times = []
    finite = True
    for k in range(frames):
        if k == INFLATE_FRAMES:
            sim.inflate(0.0)
            sim.open_outlet(1.0)
        sync(device)
        t0 = time.perf_counter()
        try:
            sim.step()
            sync(device)
        except Exception:  # a guard or a non-finite command; counts as unstable
            finite = False
            break
        times.append(time.perf_counter() - t0)
        st = sim.state()
        vals = [st.com, st.orientation, [st.volume, st.excess_pressure], st.angular_velocity]
        if not all(np.all(np.isfinite(v)) for v in vals):
            finite = False
            break
        rec["t"].append(st.time)
        rec["com"].append(st.com)
        rec["q"].append(st.orientation)
        rec["volume"].append(st.volume)
        rec["dp"].append(st.excess_pressure)
        rec["omega"].append(st.angular_velocity)
        rec["residual"].append(st.spring_residual)
    out = {k: np.asarray(v, dtype=np.float64) for k, v in rec.items()}
    out["finite"] = finite and len(rec["t"]) == frames and positions_finite(sim)
    out["ms_frame"] = 1e3 * float(np.median(times[1:])) if len(times) > 1 else math.nan
    out["n_vertices"] = sim.n_vertices
    out["outlet_vertex"] = outlet
    return out


def metrics(run: dict, ref: dict) -> dict:
    if not run["finite"]:
        return {k: math.inf for k in ("com", "orient", "volume", "pressure", "omega", "error")}
    dc = np.linalg.norm(run["com"] - ref["com"], axis=1)
    dots = np.clip(np.abs(np.einsum("ij,ij->i", run["q"], ref["q"])), 0.0, 1.0)
    ang = 2.0 * np.arccos(dots)
    m = {
        "com": float(np.sqrt(np.mean(dc ** 2)) / SIZE),
        "orient": float(np.sqrt(np.mean(ang ** 2))),
        "volume": float(np.sqrt(np.mean(((run["volume"] - ref["volume"]) / ref["volume"]) ** 2))),
        "pressure": float(np.sqrt(np.mean((run["dp"] - ref["dp"]) ** 2)) / max(np.abs(ref["dp"]).max(), 1e-9)),
        "omega": float(np.sqrt(np.mean(np.sum((run["omega"] - ref["omega"]) ** 2, axis=1)))
                       / max(np.linalg.norm(ref["omega"], axis=1).max(), 1e-9)),
    }
    m["error"] = max(m.values())
    m["com_over_travel"] = float(np.sqrt(np.mean(dc ** 2)) / max(np.linalg.norm(ref["com"] - ref["com"][0], axis=1).max(), 1e-9))
    return m


def pareto(points: list[dict]) -> None:
    """Marks points no other point beats in both ms/frame and error (stable points only)."""
    ok = [p for p in points if math.isfinite(p.get("error", math.inf)) and math.isfinite(p.get("ms_frame", math.nan))]
    for p in points:
        p["pareto"] = False
    for p in ok:
        p["pareto"] = not any((q["ms_frame"] <= p["ms_frame"] and q["error"] <= p["error"])
                              and (q["ms_frame"] < p["ms_frame"] or q["error"] < p["error"]) for q in ok)


def label(p: dict) -> str:
    if p.get("fidelity", "shell") != "shell":
        return f"{p['fidelity']} body (no shell) icosphere:{p['subdiv']} substeps {p['substeps']}"
    return (f"{'GS' if p['method'] == 'gauss_seidel' else 'Jacobi'}{' PBD' if p.get('pbd') else ''}"
            f"{' predicted-volume' if p.get('predicted_volume') else ''} {p['reaction']} "
            f"icosphere:{p['subdiv']} substeps {p['substeps']} x iterations {p['iterations']}")


def recommend(points: list[dict], device_name: str) -> str:
    """Sentence 1: the most accurate shell setting on the shell-only Pareto front per budget.
    Sentence 2: what the data say about spending the budget (substeps vs iterations, GS vs
    Jacobi) and how the rigid-body fidelity compares."""
    shell = [dict(p) for p in points if p.get("fidelity", "shell") == "shell"]
    pareto(shell)
    ok = [p for p in shell if p.get("pareto")]
    parts = []
    for b in BUDGETS_MS:
        fit = [p for p in ok if p["ms_frame"] <= b]
        if fit:
            best = min(fit, key=lambda p: p["error"])
            verdict = "" if best["error"] < 0.3 else (", still far off" if best["error"] < 1 else ", unusable")
            parts.append(f"within {b:g} ms use {label(best)} (error {best['error']:.2g}{verdict} at "
                         f"{best['ms_frame']:.2g} ms)")
        else:
            fastest = min(ok, key=lambda p: p["ms_frame"]) if ok else None
            parts.append(f"nothing stable fits {b:g} ms" + (f" (fastest stable: {fastest['ms_frame']:.2g} ms)" if fastest else ""))
    s1 = f"On {device_name} (shell model), " + "; ".join(parts) + "."
    # Sentence 2: at equal work (iterations x substeps), do substeps or iterations buy more accuracy?
    base = [p for p in points if p["series"] == "base" and math.isfinite(p["error"])]
    wins_sub, wins_it, ratios = 0, 0, []
    for work in sorted({p["iterations"] * p["substeps"] for p in base}):
        same = [p for p in base if p["iterations"] * p["substeps"] == work]
        if len(same) < 2:
            continue
        most_sub = max(same, key=lambda p: p["substeps"])
        most_it = max(same, key=lambda p: p["iterations"])
        if most_sub["error"] < most_it["error"]:
            wins_sub += 1
        else:
            wins_it += 1
        ratios.append(most_it["error"] / max(most_sub["error"], 1e-300))
    gs = {(p["iterations"], p["substeps"]): p for p in base}
    jac = {(p["iterations"], p["substeps"]): p for p in points if p["series"] == "jacobi"}
    common = [k for k in gs if k in jac]
    jac_unstable = sum(1 for k in common if not math.isfinite(jac[k]["error"]))
    gs_better = sum(1 for k in common if math.isfinite(jac[k]["error"]) and gs[k]["error"] < jac[k]["error"])
    s2 = ""
    if ratios:
        pref = "substeps" if wins_sub >= wins_it else "iterations"
        s2 = (f"At equal work (iterations x substeps) spending it on {pref} gave the lower error in "
              f"{max(wins_sub, wins_it)} of {wins_sub + wins_it} cases (median error ratio "
              f"{np.median(ratios):.2g}x)")
        if common:
            s2 += (f", Gauss-Seidel beat Jacobi at the same settings in {gs_better} of {len(common)} cases"
                   f" ({jac_unstable} Jacobi runs went unstable)")
        rigid = [p for p in points if p.get("fidelity") == "rigid" and math.isfinite(p.get("error", math.inf))]
        if rigid:
            best_r = min(rigid, key=lambda p: p["error"])
            s2 += (f", and the rigid-body fidelity reached error {best_r['error']:.2g} at {best_r['ms_frame']:.2g} ms "
                   f"(substeps {best_r['substeps']}) where no shell deformation matters")
        # Jacobi variants against plain Jacobi at the same settings: solver.predicted_volume_max_vertices
        # (the predicted volume step) and solver.volume_every = 2
        for series, what in (("jacobi_predicted", "the predicted volume step"),
                             ("jacobi_volume2", "a volume step every 2nd pass")):
            var = {(p["iterations"], p["substeps"]): p for p in points if p["series"] == series}
            both = [k for k in var if k in jac and math.isfinite(jac[k]["error"]) and math.isfinite(var[k]["error"])]
            if both:
                err = [var[k]["error"] / max(jac[k]["error"], 1e-300) for k in both]
                ms = [var[k]["ms_frame"] / jac[k]["ms_frame"] for k in both]
                s2 += (f"; Jacobi with {what} gave {np.median(err):.3g}x plain Jacobi's error "
                       f"(median; {min(err):.3g}-{max(err):.3g}x) at {np.median(ms):.3g}x its frame time "
                       f"(median of {len(both)} settings)")
        s2 += "."
    return (s1 + " " + s2).strip()


def sweep_plan(ctx, base_sub: int, resolutions: list[int]) -> list[dict]:
    its_all, subs_all = [1, 2, 3, 5, 10, 20], [1, 2, 4, 8, 16]
    plan = []
    full = ctx.is_cuda or not ctx.quick
    its_small, subs_small = ([1, 3, 10, 20], [1, 4, 16]) if not full else (its_all, subs_all)
    for i in its_all:
        for s in subs_all:
            plan.append(dict(series="base", subdiv=base_sub, method="gauss_seidel", reaction="geodesic",
                             iterations=i, substeps=s))
    for i in its_small:
        for s in subs_small:
            plan.append(dict(series="jacobi", subdiv=base_sub, method="jacobi", reaction="geodesic",
                             iterations=i, substeps=s))
            plan.append(dict(series="uniform", subdiv=base_sub, method="gauss_seidel", reaction="uniform",
                             iterations=i, substeps=s))
            plan.append(dict(series="pbd", subdiv=base_sub, method="gauss_seidel", reaction="geodesic",
                             iterations=i, substeps=s, pbd=True))
            if ctx.is_cuda and solver_has("predicted_volume_max_vertices"):  # it acts on the GPU's fused Jacobi pass only
                plan.append(dict(series="jacobi_predicted", subdiv=base_sub, method="jacobi", reaction="geodesic",
                                 iterations=i, substeps=s, predicted_volume=True))
            if full and solver_has("volume_every") and i > 1:  # a volume step every 2nd pass (what blocking needs)
                plan.append(dict(series="jacobi_volume2", subdiv=base_sub, method="jacobi", reaction="geodesic",
                                 iterations=i, substeps=s, volume_every=2))
    if solver_has("fidelity"):  # the solver's rigid-body fidelity: no shell at all
        for s in subs_all:
            plan.append(dict(series="rigid", subdiv=base_sub, method="-", reaction="uniform", iterations=1,
                             substeps=s, fidelity="rigid"))
    for r in resolutions:
        if r == base_sub:
            continue
        for i in its_small:
            for s in subs_small:
                plan.append(dict(series=f"icosphere:{r}", subdiv=r, method="gauss_seidel", reaction="geodesic",
                                 iterations=i, substeps=s))
    # base grid first, then the other series, then other resolutions; cheap first within each, so
    # a tight budget drops the costliest points of the least central series
    prio = {"base": 0, "rigid": 1, "jacobi": 2, "uniform": 3, "pbd": 3, "jacobi_predicted": 3, "jacobi_volume2": 3}
    plan.sort(key=lambda p: (prio.get(p["series"], 4), p["iterations"] * p["substeps"] * 4 ** p["subdiv"]))
    return plan


def curves(run: dict) -> dict:
    return {"t": run["t"], "com": run["com"], "omega": run["omega"], "dp": run["dp"], "volume": run["volume"],
            "residual": run["residual"]}


def run(ctx) -> dict:
    dev = ctx.device
    if ctx.is_cuda:
        resolutions, base = [3, 4, 5], 4
    elif ctx.quick:
        resolutions, base = [2, 3], 3
    else:
        resolutions, base = [3, 4], 4
    truth_sub = max(resolutions)
    log(f"== accuracy on {ctx.meta['device_name']}: reference icosphere:{truth_sub} {REF_METHOD} substeps "
        f"{REF_SUBSTEPS} x iterations {REF_ITERATIONS}, sweep base icosphere:{base} ==")
    t0 = time.perf_counter()
    refs = {}
    for r in sorted(resolutions, reverse=True):
        refs[r] = run_scene(dev, r, REF_ITERATIONS, REF_SUBSTEPS, REF_METHOD)
        log(f"  reference icosphere:{r}: finite={refs[r]['finite']} {refs[r]['ms_frame']:.1f} ms/frame, "
            f"final |w| {np.linalg.norm(refs[r]['omega'][-1]) if refs[r]['finite'] else float('nan'):.2f} rad/s")
    truth = refs[truth_sub]
    t_ref = time.perf_counter() - t0
    conv = {"note": "skipped"}
    conv_iter = {"note": "skipped (quick CPU run)" if (ctx.quick and not ctx.is_cuda) else "skipped"}
    t_truth = t_ref * (4 ** truth_sub / sum(4 ** r for r in resolutions))
    if ctx.budget.allows(2.2 * t_truth, "reference convergence check (substeps 32)"):
        half = run_scene(dev, truth_sub, REF_ITERATIONS, 2 * REF_SUBSTEPS, REF_METHOD)
        conv = metrics(half, truth)
        conv.update(subdiv=truth_sub, substeps=f"{REF_SUBSTEPS}->{2 * REF_SUBSTEPS}", iterations=REF_ITERATIONS,
                    method=REF_METHOD, com_change_below_1e4=bool(conv["com"] < 1e-4),
                    note="halving the reference step: substeps 32 against substeps 16")
        log(f"  convergence (substeps 16 -> 32): CoM change {conv['com']:.2e} of the size, "
            f"{conv['com_over_travel']:.2e} of the travel; orient {conv['orient']:.2e} rad; omega {conv['omega']:.2e}; "
            f"pressure {conv['pressure']:.2e} -> {'< 1e-4' if conv['com'] < 1e-4 else 'NOT < 1e-4'}")
    if not (ctx.quick and not ctx.is_cuda) and ctx.budget.allows(2.2 * t_truth, "reference iteration check (100)"):
        more = run_scene(dev, truth_sub, 2 * REF_ITERATIONS, REF_SUBSTEPS, REF_METHOD)
        conv_iter = metrics(more, truth)
        conv_iter.update(subdiv=truth_sub, substeps=REF_SUBSTEPS, iterations=f"{REF_ITERATIONS}->{2 * REF_ITERATIONS}",
                         method=REF_METHOD, note="doubling the reference iterations")
        log(f"  convergence (iterations 50 -> 100): CoM change {conv_iter['com']:.2e} of the size, "
            f"orient {conv_iter['orient']:.2e} rad, omega {conv_iter['omega']:.2e}")
    discretisation = []
    for r, ref in refs.items():
        if r != truth_sub:
            m = metrics(ref, truth)
            discretisation.append({"subdiv": r, "n_vertices": ref["n_vertices"], **m})
    log("physics checks (METHOD.md section 8)")
    phys = physics.run_all(dev)
    print_table(phys, ["check", "value", "reference", "rel_error", "note"], "physics checks:")

    log("speed/accuracy sweep")
    plan = sweep_plan(ctx, base, resolutions)
    points = []
    default_run = None
    ref_ms = truth["ms_frame"] / (REF_ITERATIONS * REF_SUBSTEPS) / 4 ** truth_sub
    for k, p in enumerate(plan):
        est = 1.3 * FRAMES * 1e-3 * ref_ms * p["iterations"] * p["substeps"] * 4 ** p["subdiv"] + 0.3
        if not ctx.budget.allows(est, f"sweep point {label(p)}"):
            continue
        try:
            out = run_scene(dev, p["subdiv"], p["iterations"], p["substeps"],
                            p["method"] if p["method"] != "-" else "gauss_seidel", p["reaction"],
                            fidelity=p.get("fidelity", "shell"), pbd=p.get("pbd", False),
                            predicted_volume=p.get("predicted_volume", False),
                            volume_every=p.get("volume_every", 1))
        except Exception as exc:  # keep the sweep going; the point is reported as failed
            log(f"  {label(p)} failed: {type(exc).__name__}: {exc}")
            points.append({**p, "stable": False, "error": math.inf, "failure": f"{type(exc).__name__}: {exc}"[:200]})
            continue
        m = metrics(out, truth)
        if p["series"] == "base" and p["iterations"] == 10 and p["substeps"] == 4:
            default_run = out
        pt = {**p, "n_vertices": out["n_vertices"], "ms_frame": out["ms_frame"], "stable": out["finite"], **m}
        points.append(pt)
        if k % 10 == 0 or not out["finite"]:
            log(f"  [{k + 1}/{len(plan)}] {label(p)}: {out['ms_frame']:.3g} ms/frame, error {m['error']:.3g}"
                + ("" if out["finite"] else " (UNSTABLE)"))
    pareto(points)
    rec = recommend(points, ctx.meta["device_name"])
    front = sorted([p for p in points if p["pareto"]], key=lambda p: p["ms_frame"])
    print_table(front, ["series", "subdiv", "method", "reaction", "iterations", "substeps", "ms_frame", "error",
                        "com", "orient", "omega", "pressure", "volume"], "Pareto front (error vs ms/frame):")
    print("\nrecommendation: " + rec, flush=True)
    payload = {
        "scene": __doc__.split("Reference")[0].strip(),
        "reference": {"subdiv": truth_sub, "substeps": REF_SUBSTEPS, "iterations": REF_ITERATIONS,
                      "method": REF_METHOD,
                      "uncertainty": max((c["error"] for c in (conv, conv_iter) if "error" in c), default=None),
                      "n_vertices": truth["n_vertices"], "ms_frame": truth["ms_frame"], "finite": truth["finite"]},
        "convergence": conv, "convergence_iterations": conv_iter, "discretisation": discretisation, "physics": phys,
        "points": points, "recommendation": rec, "budgets_ms": BUDGETS_MS,
        "curves": {"reference": curves(truth), **({"default_10x4": curves(default_run)} if default_run and default_run["finite"] else {})},
        "metric_definitions": {"com": "RMS |c - c*| / 0.28 m", "orient": "RMS angle(q, q*) rad",
                               "volume": "RMS |V - V*| / V*", "pressure": "RMS |dP - dP*| / max dP*",
                               "omega": "RMS |w - w*| / max |w*|", "error": "max of the five"},
    }
    write_csv(ctx.out, "speed_accuracy", ctx.meta, points)
    write_csv(ctx.out, "physics", ctx.meta, phys + [{"check": "reference convergence (step halved)", **conv},
                                                    {"check": "reference convergence (iterations doubled)", **conv_iter}]
              + [{"check": f"discretisation icosphere:{d['subdiv']} vs icosphere:{truth_sub}", **d}
                 for d in discretisation])
    write_json(ctx.out, "accuracy", ctx.meta, payload)
    ctx.results["accuracy"] = payload
    return payload
