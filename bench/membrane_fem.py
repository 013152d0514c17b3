"""An independent FEM check of the rubber membrane: sfepy's hyperelastic balloon against Rivlin and ours.

sfepy ships `sfepy/examples/large_deformation/balloon.py`: a tetrahedral ball whose surface carries a
Mooney-Rivlin membrane (`dw_tl_membrane`, W = a1 (I1 - 3) + a2 (I2 - 3), plane stress, thickness h0)
around a very soft neo-Hookean "fluid" (`dw_tl_he_neohook`) kept at the prescribed volume by a
constant pressure p (a Lagrange multiplier, `dw_tl_bulk_pressure` + `dw_tl_volume`). The volume is
prescribed (V/V0 = lambda^3) and p is read, so it follows the unstable branch past the peak too.
The example is loaded as is (`define()`), and then changed only where our parameters differ:
  mesh       its unit_ball.mesh scaled by R0 = 0.06 m (radius 1 -> 0.06; BC regions recomputed)
  walls      a1 = mu / 2 = 1.5e5 Pa (our W = c1 (I1 - 3) + c2 (I2 - 3), mu = 2 c1), a2 = c2 = 0,
             h0 = H0 = 2e-4 m                       (the example: a1 = 3e5, a2 = 3e4, h0 = 1e-2, r0 = 1)
  solid      the inner soft solid's mu scaled with the membrane stiffness a1 h0 / r0, keeping the
             example's ratio (50 Pa against 3e5 * 1e-2 / 1)
  stepping   lambda = 1 + t for t in [0, lam_max - 1] (the example: t1 = 5, 11 steps), no files
             written (a step hook collects t, p and the deformed volume of the tetrahedra)
  solver     ls.scipy_direct instead of ls.auto_direct (which tries MUMPS first; same answer)
Both curves are compared with dP = (2 mu H0 / r0)(1/l - 1/l^7), each with its own mesh's r0 (from the
initial volume), and with each other (ours interpolated at the FEM's lambdas, lambda > 1.05).
    python -m bench.membrane_fem [--subdivisions 2 3] [--lam-max 4] [--fem-steps 61] [--out bench/results]
Needs sfepy (pip install sfepy==2026.3); ~10 s for the FEM, ~30 s / ~65 s for icosphere 2 / 3 on CPU.
"""
from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import bench_parser, log, meta_line, metadata, write_json
from .membrane_curve import H0, MU, R0, inflation_curve, rivlin, summarise

EXAMPLE_SOLID_MU, EXAMPLE_MEMBRANE_STIFFNESS = 50.0, 3e5 * 1e-2 / 1.0  # balloon.py: solid mu, a1 h0 / r0


def _tet_volume(x, conn):
    a, b, c, d = (x[conn[:, i]] for i in range(4))
    return float(np.abs(np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)).sum() / 6.0)


def fem_curve(lam_max: float = 4.0, n_step: int = 61, r_scale: float = R0, mu: float = MU, h0: float = H0,
              c2: float = 0.0, solid_mu: float | None = None, verbose: bool = False):
    """Run sfepy's balloon example with our parameters. Returns (rows, info): rows = (lambda_prescribed,
    lambda_from_deformed_volume, p) per converged step, info = mesh/parameter/timing facts.
    sfepy's own output (and its 'install jax' notice) is swallowed unless verbose; on failure its tail
    is in the exception."""
    buf = io.StringIO()
    try:
        with tempfile.TemporaryDirectory(prefix="membrane_fem_") as tmp, \
                (contextlib.redirect_stdout(buf) if not verbose else contextlib.nullcontext()), \
                (contextlib.redirect_stderr(buf) if not verbose else contextlib.nullcontext()):
            return _fem_curve(lam_max, n_step, r_scale, mu, h0, c2, solid_mu, verbose, buf, tmp)
    except Exception as e:
        if not verbose and not isinstance(e, ImportError):
            print(buf.getvalue()[-3000:])
        raise


def _fem_curve(lam_max, n_step, r_scale, mu, h0, c2, solid_mu, verbose, buf, tmp):
    import sfepy
    from sfepy import data_dir
    from sfepy.applications import solve_pde
    from sfepy.base.base import IndexedStruct, goptions
    from sfepy.base.conf import ProblemConf, get_standard_keywords
    from sfepy.discrete.fem import Mesh
    import sfepy.examples.large_deformation.balloon as balloon

    src = Mesh.from_file(data_dir + "/meshes/3d/unit_ball.mesh")
    radius_src = float(src.coors[:, 0].max())
    coors = src.coors * (r_scale / radius_src)
    conn = src.get_conn("3_4")
    mesh = Mesh.from_data("ball", coors, src.cmesh.vertex_groups, [conn], [src.cmesh.cell_groups], ["3_4"])
    mesh_path = os.path.join(tmp, "ball.mesh")
    mesh.write(mesh_path, io="auto")
    v0 = _tet_volume(coors, conn)
    r0 = (3 * v0 / (4 * np.pi)) ** (1 / 3)

    a1 = mu / 2.0
    if solid_mu is None:
        solid_mu = EXAMPLE_SOLID_MU * (a1 * h0 / r0) / EXAMPLE_MEMBRANE_STIFFNESS
    conf = balloon.define()
    radius, eps = r_scale, 1e-8 * 2 * r_scale  # as define() derives them from the bounding box
    conf["filename_mesh"] = mesh_path
    conf["functions"] = {
        "get_ax1": (lambda coors, domain: balloon.get_nodes(coors, radius, eps, "ax1"),),
        "get_ax2": (lambda coors, domain: balloon.get_nodes(coors, radius, eps, "ax2"),),
        "get_equator": (lambda coors, domain: balloon.get_nodes(coors, radius, eps, "equator"),),
        "get_volume": (balloon.get_volume,),  # omega = (1 + t)^3
    }
    conf["materials"] = {"solid": ({"mu": solid_mu, "kappa": 0.0},),
                         "walls": ({"mu": a1, "kappa": c2, "h0": h0},)}
    conf["solvers"]["ls"] = ("ls.scipy_direct", {})
    conf["solvers"]["ts"][1].update(t0=0.0, t1=lam_max - 1.0, n_step=n_step)
    rows, facts = [], {}

    def step_hook(pb, ts, variables):
        u = variables["u"]
        x = u.field.get_coor() + u().reshape(-1, 3)
        p = variables["p"]()
        rows.append((1.0 + ts.time, (_tet_volume(x, u.field.econn) / v0) ** (1 / 3), float(p.mean()),
                     float(np.ptp(p))))
        if not facts:
            surf = pb.domain.regions["Surface"]
            facts.update(surface_vertices=int(len(surf.vertices)), surface_triangles=int(len(surf.facets)))

    conf["step_hook"] = step_hook
    conf["options"].update(step_hook="step_hook", save_results=False, output_dir=tmp)
    required, other = get_standard_keywords()
    pconf = ProblemConf.from_dict(conf, balloon, required=required, other=other)
    status = IndexedStruct()
    verbose0 = goptions["verbose"]
    goptions["verbose"] = verbose
    t0 = time.perf_counter()
    try:
        solve_pde(pconf, status=status, save_results=False, output_dir=tmp)
    finally:
        goptions["verbose"] = verbose0
    wall = time.perf_counter() - t0
    rows = np.array(rows)
    # sfepy's stepper stops once t >= t1; round-off can leave t a hair below t1 and add a step past it
    rows = rows[rows[:, 0] <= lam_max + 1e-6]
    if len(rows) < 2 or rows[-1, 0] < lam_max - 1e-6:
        raise RuntimeError(f"sfepy balloon stopped at lambda {rows[-1, 0] if len(rows) else 1:.3f} "
                           f"(< {lam_max}); solver output tail:\n{buf.getvalue()[-2000:]}")
    info = dict(sfepy=sfepy.__version__, example="sfepy/examples/large_deformation/balloon.py",
                mesh="sfepy meshes/3d/unit_ball.mesh scaled to radius %g m" % r_scale,
                mesh_vertices=int(len(coors)), tetrahedra=int(len(conn)), **facts,
                r0_from_volume=r0, v0=v0, membrane_a1=a1, membrane_a2=c2, h0=h0, solid_mu=solid_mu,
                steps=int(len(rows) - 1), wall_s=wall,
                pressure_spread_max=float(rows[:, 3].max()),
                volume_lambda_mismatch_max=float(np.max(np.abs(rows[:, 1] - rows[:, 0]))))
    return rows[:, :3], info


def _peak(lam, dp):
    """Peak of a sampled curve, refined by a parabola through the top three samples."""
    i = int(np.argmax(dp))
    if 0 < i < len(dp) - 1:
        x, y = lam[i - 1:i + 2], dp[i - 1:i + 2]
        a, b, c = np.polyfit(x, y, 2)
        if a < 0:
            xp = -b / (2 * a)
            return float(xp), float(np.polyval([a, b, c], xp))
    return float(lam[i]), float(dp[i])


def _monotone(lam, dp):
    """Samples with strictly increasing lambda (for np.interp)."""
    order = np.argsort(lam, kind="stable")
    lam, dp = lam[order], dp[order]
    keep = np.concatenate([[True], np.diff(lam) > 0])
    return lam[keep], dp[keep]


def compare(fem_lam, fem_dp, r0_fem, ours: dict):
    """Max relative errors on lambda > 1.05: FEM vs Rivlin (at the FEM's points), ours vs FEM (ours
    interpolated at the FEM's lambdas on the common range), raw and with each dP scaled by its r0."""
    use = fem_lam > 1.05
    ref = rivlin(fem_lam, r0_fem)
    rel = np.abs(fem_dp[use] - ref[use]) / ref[use]
    out = {"fem_vs_rivlin": {"max_rel_error": float(rel.max()), "mean_rel_error": float(rel.mean()),
                             "at_lambda": float(fem_lam[use][np.argmax(rel)]), "points": int(use.sum())}}
    for key, (rows, r0) in ours.items():
        lam, dp = _monotone(rows[:, 1], rows[:, 2])
        common = use & (fem_lam >= lam[0]) & (fem_lam <= lam[-1])
        x, f = fem_lam[common], fem_dp[common]
        o = np.interp(x, lam, dp)
        raw = np.abs(o - f) / f
        norm = np.abs(o * r0 / r0_fem - f) / f  # dP r0 / (2 mu H0): the meshes' r0 differ by <1 %
        out[f"ours_{key}_vs_fem"] = {
            "max_rel_error": float(raw.max()), "mean_rel_error": float(raw.mean()),
            "at_lambda": float(x[np.argmax(raw)]),
            "max_rel_error_r0_scaled": float(norm.max()), "mean_rel_error_r0_scaled": float(norm.mean()),
            "lambda_range": [float(x.min()), float(x.max())], "points": int(common.sum()),
            "r0_ours": float(r0), "r0_fem": float(r0_fem)}
    return out


def main(argv=None):
    ap = bench_parser("membrane_fem", __doc__, device="cpu", device_help="device for our solver (the FEM runs on the CPU)")
    ap.add_argument("--subdivisions", type=int, nargs="*", default=[2, 3], help="our icospheres (none: FEM only)")
    ap.add_argument("--lam-max", type=float, default=4.0)
    ap.add_argument("--rate", type=float, default=0.4, help="our inflow, fraction of the moles per second")
    ap.add_argument("--fem-steps", type=int, default=61, help="FEM steps from lambda 1 to lam-max")
    ap.add_argument("--verbose", action="store_true", help="show sfepy's own output")
    args = ap.parse_args(argv)
    out = Path(args.out)
    meta = metadata(args.device, False)
    meta["command"] = "python -m bench.membrane_fem " + " ".join(argv if argv is not None else sys.argv[1:])

    try:
        fem, info = fem_curve(args.lam_max, args.fem_steps, verbose=args.verbose)
    except ImportError as e:
        print(f"sfepy is not importable ({e}); pip install sfepy==2026.3")
        return 2
    fem_lam, fem_vlam, fem_dp = fem[:, 0], fem[:, 1], fem[:, 2]
    r0_fem = info["r0_from_volume"]
    pk = _peak(fem_lam, fem_dp)
    info.update(peak_lambda=pk[0], peak_dp=pk[1], peak_lambda_ref=7 ** (1 / 6), peak_dp_ref=1.2395 * MU * H0 / r0_fem)
    log(f"sfepy {info['sfepy']} balloon: {info['mesh_vertices']} vertices, {info['tetrahedra']} tets, "
        f"{info['surface_triangles']} surface triangles, r0 {r0_fem * 1e3:.3f} mm, {info['steps']} steps, "
        f"{info['wall_s']:.1f} s; peak lambda {pk[0]:.3f} (Rivlin {7 ** (1 / 6):.3f}), "
        f"dP {pk[1]:.1f} Pa (Rivlin {info['peak_dp_ref']:.1f})")

    ours, ours_info = {}, {}
    for sub in args.subdivisions:
        rows, r0, sim, wall = inflation_curve(sub, args.device, lam_max=args.lam_max, rate=args.rate)
        s = summarise(rows, r0)
        s.update(vertices=sim.n_vertices, substeps=sim.substeps_floor, frames=len(rows), wall_s=wall, r0=r0)
        key = f"icosphere:{sub}"
        ours[key], ours_info[key] = (rows, r0), s
        log(f"ours {key} ({sim.n_vertices} vertices): vs Rivlin max {100 * s['max_rel_error']:.2f} %, "
            f"peak lambda {s['peak_lambda']:.3f}, {wall:.0f} s")

    errs = compare(fem_lam, fem_dp, r0_fem, ours)
    e = errs["fem_vs_rivlin"]
    print(f"FEM (sfepy) vs Rivlin: max {100 * e['max_rel_error']:.3f} % (mean {100 * e['mean_rel_error']:.3f} %, "
          f"worst at lambda {e['at_lambda']:.2f}), {e['points']} points on 1.05 < lambda <= {fem_lam.max():.2f}")
    for key in ours:
        e = errs[f"ours_{key}_vs_fem"]
        print(f"ours {key} vs FEM: max {100 * e['max_rel_error']:.3f} % (mean {100 * e['mean_rel_error']:.3f} %, "
              f"worst at lambda {e['at_lambda']:.2f}); with each dP scaled by its r0: max "
              f"{100 * e['max_rel_error_r0_scaled']:.3f} %; "
              f"lambda {e['lambda_range'][0]:.2f}..{e['lambda_range'][1]:.2f}")
        print(f"ours {key} vs Rivlin: max {100 * ours_info[key]['max_rel_error']:.3f} %")

    def thin(rows, n=200):
        idx = np.unique(np.linspace(0, len(rows) - 1, min(n, len(rows))).astype(int))
        return {"lambda": rows[idx, 1], "dp": rows[idx, 2]}

    write_json(out, "membrane_fem", meta, {
        "parameters": {"mu": MU, "c1": MU / 2, "c2": 0.0, "H0": H0, "R0": R0, "lam_max": args.lam_max,
                       "rate": args.rate, "material": "neo-Hookean membrane"},
        "fem": info, "ours": ours_info, "errors": errs,
        "curves": {"fem": {"lambda": fem_lam, "lambda_from_volume": fem_vlam, "dp": fem_dp,
                           "rivlin": rivlin(fem_lam, r0_fem)},
                   **{k: thin(v[0]) for k, v in ours.items()}}})
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return 0
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(6.8, 6.6), sharex=True, gridspec_kw={"height_ratios": [2.2, 1]})
    lam = np.linspace(1, args.lam_max, 400)
    ax.plot(lam, rivlin(lam, r0_fem), "k-", lw=2.5, label=f"Rivlin (analytic, r0 = {r0_fem * 1e3:.2f} mm)")
    ax.plot(fem_lam, fem_dp, "o", ms=4.5, mfc="none", color="C3",
            label=f"sfepy {info['sfepy']} balloon.py FEM ({info['surface_triangles']} membrane tris)")
    bx.plot(fem_lam[1:], 100 * (fem_dp[1:] / rivlin(fem_lam[1:], r0_fem) - 1), "o", ms=3.5, mfc="none",
            color="C3", label="sfepy vs Rivlin")
    for i, (key, (rows, r0)) in enumerate(ours.items()):
        col = f"C{i}"
        ax.plot(rows[:, 1], rows[:, 2], "--", color=col, label=f"ours, {key} ({ours_info[key]['vertices']} v)")
        l_o, d_o = _monotone(rows[:, 1], rows[:, 2])
        m = (fem_lam > 1.05) & (fem_lam >= l_o[0]) & (fem_lam <= l_o[-1])
        o = np.interp(fem_lam[m], l_o, d_o)
        bx.plot(fem_lam[m], 100 * (o / fem_dp[m] - 1), "-", color=col, label=f"ours {key} vs sfepy")
        bx.plot(fem_lam[m], 100 * (o * r0 / r0_fem / fem_dp[m] - 1), ":", color=col,
                label=f"ours {key} vs sfepy, ΔP·r0 (r0 {r0 * 1e3:.2f} mm)")
    ax.set_ylabel("excess pressure ΔP (Pa)")
    ax.set_title(f"neo-Hookean membrane, μ = {MU / 1e6:.1f} MPa, H0 = {H0 * 1e3:.1f} mm, R0 = {R0 * 100:.0f} cm",
                 fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    bx.axhline(0, color="k", lw=0.8)
    bx.set_xlabel("stretch λ = (V / V0)^(1/3)")
    bx.set_ylabel("deviation (%)")
    bx.legend(fontsize=6.5, ncol=2, loc="center right", framealpha=0.9)
    bx.grid(alpha=0.3)
    fig.text(0.01, 0.005, meta_line(meta), fontsize=6, color="0.4")
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    path = out / f"membrane_fem_{meta['device_tag']}.png"
    fig.savefig(path, dpi=120)
    log(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
