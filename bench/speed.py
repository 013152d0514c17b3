"""Part 2: baselines measured in the same run.

(a) the paper's "simple PBD": the same kernels with forces.reaction_distribution = uniform;
(b) a vectorised NumPy CPU implementation of the same step (numpy_reference.py): speed ratio,
    and a free-fall cross-check of both against 1/2 g t^2;
(c) roofline: bytes a frame must move (perf.traffic) / the device copy bandwidth of this run;
(d) the CEO's probes (.baselines/pbd_probe.py, newton_probe.py) as subprocesses on the same
    subdivisions (their own icospheres, trimesh's numbering), ours / probe;
(e) where newton is installed, Newton's XPBD on the very meshes and springs our solver loads
    (bench.newton_peer), rounds interleaved with ours: ours / Newton on one mesh.
"""
from __future__ import annotations

import re
import subprocess
import sys
import time

import numpy as np

from . import newton_peer, perf
from .common import ensure_baselines, log, make_sim, print_table, set_guards, still_air, write_csv, write_json
from .numpy_reference import NumpyBalloon
from .scaling import measure
from .scenes import SIZE, TIMING_ITERATIONS, TIMING_SUBSTEPS, scaling_meshes

G = 9.80665
_PROBE_RE = re.compile(r"^(?:variant=(?P<variant>\w+)|(?P<newton>newton-xpbd)) device=\S+ verts=(?P<verts>\d+)"
                       r".*?ms/frame plain=(?P<plain>[\w.]+) graph=(?P<graph>[\w.]+) finite=(?P<finite>\w+)")


def _ours(ctx, subdiv: int) -> dict:
    mesh = {"name": f"icosphere:{subdiv}", "path": f"icosphere:{subdiv}", "fill_holes": False}
    out = {}
    for method in ("gauss_seidel", "jacobi"):
        for reaction in ("geodesic", "uniform"):
            modes = None if reaction == "geodesic" else ([True] if ctx.is_cuda else [False])
            for r in measure(ctx, mesh, method, reaction, modes):
                # the unfused iteration, the first such row (then the multi-launch one): the GPU
                # default until session 5 and what the uniform ("simple PBD") rows time too; the
                # fused default is 2.5-11% faster (scaling's fused rows)
                if r.get("fused", "off") == "off":
                    out.setdefault((method, reaction, r["cuda_graph"]), r)
    return out


def simple_pbd(ctx, subs) -> list[dict]:
    rows = []
    g = "on" if ctx.is_cuda else "n/a"
    for s in subs:
        ours = _ours(ctx, s)
        for method in ("gauss_seidel", "jacobi"):
            geo, uni = ours[(method, "geodesic", g)], ours[(method, "uniform", g)]
            rows.append({"mesh": f"icosphere:{s}", "n_vertices": geo["n_vertices"], "method": method,
                         "cuda_graph": g, "ms_geodesic": geo["ms_mean"], "ms_uniform": uni["ms_mean"],
                         "uniform_over_geodesic_speed": geo["ms_mean"] / uni["ms_mean"]})
    return rows


def numpy_speed(ctx, subs) -> list[dict]:
    rows = []
    g = "on" if ctx.is_cuda else "n/a"
    for s in subs:
        from .common import load_mesh_cached

        mesh = load_mesh_cached(f"icosphere:{s}", SIZE)
        est = 0.05 * len(mesh.vertices) / 2562 * 6
        if not ctx.budget.allows(est, f"numpy reference icosphere:{s}"):
            break
        ref = NumpyBalloon(mesh.vertices, mesh.faces, iterations=TIMING_ITERATIONS, substeps=TIMING_SUBSTEPS)
        ref.step()
        per, t0 = [], time.perf_counter()
        while len(per) < 3 or (time.perf_counter() - t0 < (1.0 if ctx.quick else 3.0) and len(per) < 50):
            t1 = time.perf_counter()
            ref.step()
            per.append(time.perf_counter() - t1)
        frames = len(per)
        ms_np = 1e3 * float(np.median(per))  # median: robust to other load on the host
        ours = _ours(ctx, s)
        row = {"mesh": f"icosphere:{s}", "n_vertices": len(mesh.vertices), "numpy_frames": frames,
               "ms_numpy": ms_np, "ms_numpy_mean": 1e3 * float(np.mean(per)), "numpy_finite": bool(np.isfinite(ref.x).all())}
        for method in ("gauss_seidel", "jacobi"):
            r = ours[(method, "geodesic", g)]
            row[f"ms_ours_{method}"] = r["ms_mean"]
            row[f"numpy_over_ours_{method}"] = ms_np / r["ms_mean"]
        rows.append(row)
        log(f"  numpy reference icosphere:{s} N={len(mesh.vertices)}: {ms_np:.2f} ms/frame ({frames} frames); "
            f"ours GS {row['ms_ours_gauss_seidel']:.3f} ms -> x{row['numpy_over_ours_gauss_seidel']:.1f}, "
            f"Jacobi x{row['numpy_over_ours_jacobi']:.1f}")
    return rows


def free_fall(ctx, subdiv: int, frames: int = 60) -> dict:
    """Inflated balloon (3000 Pa, outlet closed), gravity only: CoM z against -1/2 g t (t + h)."""
    dt, sub = 1 / 60, TIMING_SUBSTEPS
    out = {"mesh": f"icosphere:{subdiv}", "frames": frames, "dt": dt, "substeps": sub,
           "iterations": TIMING_ITERATIONS}
    curves = {}
    for method in ("gauss_seidel", "jacobi"):
        sim = make_sim(set_guards({"mesh": {"path": f"icosphere:{subdiv}", "size": SIZE},
                        "gas": {"initial_excess_pressure": 3000.0},
                        "forces": still_air(gravity=[0.0, 0.0, -G], reaction_distribution="uniform"),
                        "solver": {"device": ctx.device, "dt": dt, "substeps": sub,
                                   "iterations": TIMING_ITERATIONS, "method": method}}, False))
        z0 = sim.state().com[2]
        z = []
        for _ in range(frames):
            sim.step()
            z.append(sim.state().com[2] - z0)
        curves[method] = np.array(z)
        out[f"spring_residual_end_{method}"] = sim.state().spring_residual
    from .common import load_mesh_cached

    mesh = load_mesh_cached(f"icosphere:{subdiv}", SIZE)
    ref = NumpyBalloon(mesh.vertices, mesh.faces, dt=dt, substeps=sub, iterations=TIMING_ITERATIONS)
    c0 = ref.com()[2]
    z = []
    for _ in range(frames):
        ref.step()
        z.append(ref.com()[2] - c0)
    curves["numpy"] = np.array(z)
    t = dt * np.arange(1, frames + 1)
    h = dt / sub
    exact = -0.5 * G * t * t
    discrete = -0.5 * G * t * (t + h)
    for k, zc in curves.items():
        out[f"rel_err_vs_half_g_t2_{k}"] = float(abs(zc[-1] - exact[-1]) / abs(exact[-1]))
        out[f"rel_err_vs_discrete_{k}"] = float(np.max(np.abs(zc - discrete)) / abs(exact[-1]))
    out["first_order_bias_h_over_t"] = h / t[-1]
    out["max_ours_gs_minus_numpy_rel"] = float(np.max(np.abs(curves["gauss_seidel"] - curves["numpy"])) / abs(exact[-1]))
    out["max_ours_jacobi_minus_numpy_rel"] = float(np.max(np.abs(curves["jacobi"] - curves["numpy"])) / abs(exact[-1]))
    out["z_end"] = {k: float(v[-1]) for k, v in curves.items()}
    out["z_exact_end"] = float(exact[-1])
    log(f"  free fall {frames} frames: ours GS vs 1/2gt^2 {out['rel_err_vs_half_g_t2_gauss_seidel']:.3e} "
        f"(h/t = {h / t[-1]:.3e}), vs discrete {out['rel_err_vs_discrete_gauss_seidel']:.1e}; numpy vs discrete "
        f"{out['rel_err_vs_discrete_numpy']:.1e}; |ours - numpy| {out['max_ours_gs_minus_numpy_rel']:.1e}")
    return out


def run_probe(ctx, script: str, subs, timeout: float) -> tuple[list[dict], str]:
    folder = ensure_baselines()
    if folder is None or not (folder / script).is_file():
        return [], f"{script} not found (copy ../shared/baselines to .baselines/)"
    if script == "newton_probe.py":
        chk = subprocess.run([sys.executable, "-c", "import newton"], capture_output=True, text=True)
        if chk.returncode != 0:
            return [], "newton not installed"
    dev = ctx.device
    cmd = [sys.executable, str(folder / script), dev, *[str(s) for s in subs]]
    log(f"  running {' '.join(c.split('/')[-1] for c in cmd)}")
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=folder)
    except subprocess.TimeoutExpired as exc:
        text = (exc.stdout or b"").decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        note = f"{script} timed out after {timeout:.0f} s"
    else:
        text = res.stdout
        note = "" if res.returncode == 0 else f"{script} exited {res.returncode}: {res.stderr.strip()[-300:]}"
    rows = []
    for line in text.splitlines():
        m = _PROBE_RE.search(line.strip())
        if m:
            rows.append({"probe": script.replace(".py", ""), "variant": m["variant"] or "newton-xpbd",
                         "n_vertices": int(m["verts"]), "ms_plain": float(m["plain"]),
                         "ms_graph": float(m["graph"]), "finite": m["finite"] == "True"})
    return rows, note


def probes(ctx, subs) -> tuple[list[dict], list[dict], list[str]]:
    notes = []
    timeout = 240 if ctx.is_cuda else 120
    all_rows = []
    for script in ("pbd_probe.py", "newton_probe.py"):
        if not ctx.budget.allows(30 if ctx.is_cuda else 10, script):
            notes.append(f"{script}: skipped (time budget)")
            continue
        rows, note = run_probe(ctx, script, subs, timeout)
        if note:
            notes.append(f"{script}: {note}")
            log(f"  {notes[-1]}")
        all_rows += rows
    g = "on" if ctx.is_cuda else "n/a"
    key = "ms_graph" if ctx.is_cuda else "ms_plain"
    comp = []
    for s in subs:
        ours = _ours(ctx, s)
        n = ours[("gauss_seidel", "geodesic", g)]["n_vertices"]
        mine = [r for r in all_rows if r["n_vertices"] == n]
        if not mine:
            continue
        row = {"mesh": f"icosphere:{s}", "n_vertices": n, "cuda_graph": g,
               "ms_ours_gauss_seidel": ours[("gauss_seidel", "geodesic", g)]["ms_mean"],
               "ms_ours_jacobi": ours[("jacobi", "geodesic", g)]["ms_mean"],
               "ms_ours_jacobi_uniform": ours[("jacobi", "uniform", g)]["ms_mean"]}
        for r in mine:
            row[f"ms_{r['variant']}"] = r[key]
        probe_ms = [r[key] for r in mine if r["probe"] == "pbd_probe" and np.isfinite(r[key])]
        if probe_ms:
            best = min(probe_ms)
            row["ms_probe_best"] = best
            row["ours_gs_over_probe_best"] = row["ms_ours_gauss_seidel"] / best
            row["ours_jacobi_over_probe_best"] = row["ms_ours_jacobi"] / best
        nw = [r[key] for r in mine if r["probe"] == "newton_probe"]
        if nw:
            row["ours_gs_over_newton"] = row["ms_ours_gauss_seidel"] / nw[0]
            row["ours_jacobi_over_newton"] = row["ms_ours_jacobi"] / nw[0]
        comp.append(row)
    return all_rows, comp, notes


def _peer_cost_s(mesh: str, is_cuda: bool) -> float:
    """Estimated seconds of one newton_peer mesh (both models built, 3 rounds): Newton's builder
    and our set-up grow with the mesh (~80 s at 1M vertices on this host's CPU)."""
    n = 10 * 4 ** int(mesh.split(":")[1]) + 2
    return (20 if is_cuda else 40) + 80 * n / 1e6


def run(ctx) -> dict:
    log(f"== speed baselines on {ctx.meta['device_name']} ==")
    bw = perf.copy_bandwidth(ctx.device)
    subs = [m["subdiv"] for m in scaling_meshes(ctx.is_cuda, ctx.quick) if m.get("subdiv") is not None]
    # The peers first: when the time budget runs short, ours / Newton and ours / probe are the
    # ratios most worth having (the GPU run of session 3 lost them at the end).
    log("(d) probes")
    probe_rows, probe_cmp, notes = probes(ctx, subs)
    print_table(probe_cmp, [k for k in ("mesh", "n_vertices", "ms_ours_gauss_seidel", "ms_ours_jacobi", "ms_atomic",
                                        "ms_reduce", "ms_gather", "ms_newton-xpbd", "ours_gs_over_probe_best",
                                        "ours_jacobi_over_probe_best", "ours_gs_over_newton", "ours_jacobi_over_newton")
                            if any(k in r for r in probe_cmp)], "(d) ours vs the probes (ms/frame)")
    log("(e) Newton's XPBD on our meshes")
    peer, peer_notes = newton_peer.peer_rows(
        [f"icosphere:{s}" for s in subs], ctx.device, 200 if ctx.is_cuda else 20,
        allows=lambda mesh: ctx.budget.allows(_peer_cost_s(mesh, ctx.is_cuda), f"newton_peer {mesh}"))
    notes += peer_notes
    if peer:
        print_table(peer, ["mesh", "n_vertices", "ms_newton_xpbd", "ms_ours_jacobi", "ms_ours_gauss_seidel",
                           "ours_jacobi_over_newton", "ours_gauss_seidel_over_newton"],
                    "(e) ours (full model) vs Newton's XPBD (springs only) on our meshes (ms/frame)")
    for n in notes:
        print("note:", n, flush=True)
    log("(a) simple PBD (uniform reaction) vs geodesic")
    spbd = simple_pbd(ctx, subs)
    print_table(spbd, ["mesh", "n_vertices", "method", "ms_geodesic", "ms_uniform", "uniform_over_geodesic_speed"],
                "(a) simple PBD: ms/frame geodesic vs uniform reaction")
    log("(b) NumPy reference")
    np_subs = [4, 5] if (ctx.quick and not ctx.is_cuda) else [4, 5, 6]
    nps = numpy_speed(ctx, np_subs)
    print_table(nps, ["mesh", "n_vertices", "ms_numpy", "ms_ours_gauss_seidel", "numpy_over_ours_gauss_seidel",
                      "ms_ours_jacobi", "numpy_over_ours_jacobi"], "(b) NumPy reference vs ours (ms/frame)")
    ff = free_fall(ctx, 3 if ctx.quick else 4)
    log("(c) roofline")
    roof = []
    g = "on" if ctx.is_cuda else "n/a"
    for s in subs:
        for method in ("gauss_seidel", "jacobi"):
            r = _ours(ctx, s)[(method, "geodesic", g)]
            if "pct_of_mem_limit_access" not in r:
                r.update(perf.roofline(r, r["ms_mean"], bw["bandwidth_GBps"]))
            roof.append({k: r[k] for k in ("mesh", "n_vertices", "method", "cuda_graph", "ms_mean",
                                           "bytes_iter_access", "bytes_iter_compulsory", "bytes_frame_access",
                                           "mem_limit_ms_access", "mem_limit_ms_compulsory",
                                           "pct_of_mem_limit_access", "pct_of_mem_limit_compulsory",
                                           "achieved_GBps_access")})
    print_table(roof, ["mesh", "n_vertices", "method", "ms_mean", "bytes_iter_access", "mem_limit_ms_access",
                       "pct_of_mem_limit_access", "pct_of_mem_limit_compulsory"],
                f"(c) roofline (copy bandwidth {bw['bandwidth_GBps']:.1f} GB/s)")
    rows = ([{"table": "simple_pbd", **r} for r in spbd] + [{"table": "numpy", **r} for r in nps]
            + [{"table": "roofline", **r} for r in roof] + [{"table": "probe_compare", **r} for r in probe_cmp]
            + [{"table": "probe_raw", **r} for r in probe_rows] + [{"table": "newton_peer", **r} for r in peer])
    payload = {"bandwidth": bw, "simple_pbd": spbd, "numpy": nps, "free_fall": ff, "roofline": roof,
               "probes_raw": probe_rows, "probes": probe_cmp, "newton_peer": peer, "notes": notes,
               "scene": "timing scene of scaling (iterations 10, substeps 1); probes: their own scenes "
                        "(plain Jacobi PBD, no forces/rotation/gas), 10 iterations"}
    write_csv(ctx.out, "speed", ctx.meta, rows)
    write_json(ctx.out, "speed", ctx.meta, payload)
    ctx.results["speed"] = payload
    return payload
