"""The rubber membrane's inflation curve against Rivlin's closed form (issue: calibrated rubber).

A slack sphere of radius R0 is inflated quasi-statically by mole control (the inflow is a fixed
fraction of the moles per second, damping on) and dP is read against the stretch
lambda = (V / V0)^(1/3). Reference: dP = (2 mu H0 / R0)(1/l - 1/l^7)(1 + alpha l^2).
    python -m bench.membrane_curve [--device cpu] [--subdivisions 2 3] [--out bench/results]
"""
import json
import time
from pathlib import Path

import numpy as np

from solver import BalloonSim, SimConfig

from .common import bench_parser

MU, H0, R0 = 3.0e5, 2.0e-4, 0.06


def rivlin(lam, r0, alpha=0.0):
    return 2 * MU * H0 / r0 * (1 / lam - lam ** -7) * (1 + alpha * lam ** 2)


def inflation_curve(subdiv: int, device: str = "cpu", lam_max: float = 4.0, rate: float = 0.4,
                    material: str = "neo_hookean", alpha: float = 0.0):
    cfg = SimConfig.from_dict({
        "mesh": {"path": f"icosphere:{subdiv}", "size": 2 * R0},
        "shell": {"material": material, "shear_modulus": MU, "thickness": H0, "mooney_alpha": alpha},
        "forces": {"gravity": [0, 0, 0], "buoyancy": False, "drag_coefficient": 0.0, "skin_friction": 0.0,
                   "reaction_distribution": "uniform"},
        "gas": {"species": "air"}, "solver": {"device": device, "substeps": 1, "iterations": 1, "damping": 30.0}})
    sim = BalloonSim(cfg)
    v0 = sim.state().volume
    r0 = (3 * v0 / (4 * np.pi)) ** (1 / 3)
    rows = []
    t0 = time.perf_counter()
    while True:
        st = sim.state()
        lam = (st.volume / v0) ** (1 / 3)
        if lam > lam_max or st.time > 60:
            break
        sim.inflate(rate * st.moles)
        sim.step()
        st = sim.state()
        lam = (st.volume / v0) ** (1 / 3)
        rows.append((st.time, lam, st.excess_pressure, rivlin(lam, r0, alpha if material == "mooney_rivlin" else 0.0)))
    return np.array(rows), r0, sim, time.perf_counter() - t0


def summarise(rows, r0):
    lam, dp, ref = rows[:, 1], rows[:, 2], rows[:, 3]
    use = lam > 1.05
    peak = int(np.argmax(dp))
    return {"max_rel_error": float(np.max(np.abs(dp[use] - ref[use]) / ref[use])),
            "peak_lambda": float(lam[peak]), "peak_lambda_ref": 7 ** (1 / 6),
            "peak_dp": float(dp[peak]), "peak_dp_ref": 1.2395 * MU * H0 / r0}


def main(argv=None):
    ap = bench_parser("membrane_curve", __doc__, device="cpu")
    ap.add_argument("--subdivisions", type=int, nargs="+", default=[2, 3])
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    curves = {}
    for sub in args.subdivisions:
        rows, r0, sim, wall = inflation_curve(sub, args.device)
        s = summarise(rows, r0)
        s.update(vertices=sim.n_vertices, substeps=sim.substeps_floor, frames=len(rows), wall_s=wall)
        results[f"icosphere:{sub}"] = s
        curves[sub] = (rows, r0)
        print(f"icosphere:{sub} ({sim.n_vertices} vertices, {sim.substeps_floor} substeps): max error "
              f"{100 * s['max_rel_error']:.2f}% (lambda > 1.05), peak at lambda {s['peak_lambda']:.3f} "
              f"(Rivlin {s['peak_lambda_ref']:.3f}), {wall:.0f} s", flush=True)
    (out / f"membrane_curve_{args.device}.json").write_text(json.dumps(results, indent=2))
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return 0
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    lam = np.linspace(1, 4, 300)
    r0_any = next(iter(curves.values()))[1]
    ax.plot(lam, rivlin(lam, r0_any), "k-", lw=2.5, label="Rivlin (analytic)")
    for sub, (rows, r0) in curves.items():
        ax.plot(rows[:, 1], rows[:, 2], "--", label=f"ours, icosphere:{sub} ({results[f'icosphere:{sub}']['vertices']} v)")
    ax.set_xlabel("stretch λ = R / R0")
    ax.set_ylabel("excess pressure ΔP (Pa)")
    ax.set_title(f"neo-Hookean latex balloon, μ = {MU / 1e6:.1f} MPa, H0 = {H0 * 1e3:.1f} mm, R0 = {R0 * 100:.0f} cm")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / f"membrane_curve_{args.device}.png", dpi=120)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
