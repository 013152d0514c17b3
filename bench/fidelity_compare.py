"""Where `rigid` is not enough: the same release from an offset outlet, shell vs rigid, on shapes
whose deformation matters (balloon dog, spiky star) and on the round balloon for contrast.
    python -m bench.fidelity_compare [--device cpu] [--out bench/results]
"""
import json
import time
from pathlib import Path

import numpy as np

from solver import SimConfig, make_simulator

from .common import bench_parser

MESHES = Path(__file__).resolve().parents[1] / "meshes"
SCENES = {"round": "round_640.obj", "dog": "dog_940.obj", "star": "star_640.obj"}


def run(mesh: str, fidelity: str, device: str, seconds: float = 6.0):
    cfg = SimConfig.from_dict({"mesh": {"path": str(MESHES / mesh), "size": 0.3},
                               "gas": {"initial_excess_pressure": 0.0},
                               "solver": {"device": device, "fidelity": fidelity}})
    sim = make_simulator(cfg)
    x = sim.vertices()
    c = x.mean(0)
    # offset outlet: the vertex farthest out along +x, jet straight down in the body frame
    sim.set_outlet_vertex(int(np.argmax(x[:, 0] - c[0])))
    sim.set_jet_direction([0.0, 0.0, -1.0])
    sim.inflate(0.1)  # 2 s of helium (0.2 mol), then the release
    rows, t0 = [], time.perf_counter()
    while sim.time < seconds:
        if len(rows) == 120:
            sim.inflate(0.0)
            sim.open_outlet(1.0)
        sim.step()
        st = sim.state()
        rows.append([st.time, *st.com, float(np.linalg.norm(st.angular_velocity)), st.volume])
    return np.array(rows), time.perf_counter() - t0


def main(argv=None):
    ap = bench_parser("fidelity_compare", __doc__, device="cpu")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, curves = {}, {}
    for name, mesh in SCENES.items():
        shell, ts = run(mesh, "shell", args.device)
        rigid, tr = run(mesh, "rigid", args.device)
        n = min(len(shell), len(rigid))
        gap = np.linalg.norm(shell[:n, 1:4] - rigid[:n, 1:4], axis=1)
        results[name] = {"max_com_gap_m": float(gap.max()), "final_com_gap_m": float(gap[-1]),
                         "max_spin_shell": float(shell[:, 4].max()), "max_spin_rigid": float(rigid[:, 4].max()),
                         "wall_shell_s": ts, "wall_rigid_s": tr, "cost_ratio": ts / tr}
        curves[name] = (shell, rigid)
        print(f"{name:6s} CoM gap max {gap.max():.2f} m (final {gap[-1]:.2f} m); max spin shell "
              f"{shell[:, 4].max():.1f} vs rigid {rigid[:, 4].max():.1f} rad/s; cost {ts / tr:.0f}x", flush=True)
    (out / f"fidelity_compare_{args.device}.json").write_text(json.dumps(results, indent=2))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for k, (name, (shell, rigid)) in enumerate(curves.items()):
        axes[0, k].plot(shell[:, 0], shell[:, 3], label="shell")
        axes[0, k].plot(rigid[:, 0], rigid[:, 3], "--", label="rigid")
        axes[0, k].set_title(f"{name}: height (m)")
        axes[1, k].plot(shell[:, 0], shell[:, 4], label="shell")
        axes[1, k].plot(rigid[:, 0], rigid[:, 4], "--", label="rigid")
        axes[1, k].set_title(f"{name}: spin (rad/s)")
        axes[1, k].set_xlabel("time (s)")
        for ax in axes[:, k]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend()
    fig.suptitle("inflate 2 s, then release from an offset outlet (jet down): when the shell matters")
    fig.tight_layout()
    fig.savefig(out / f"fidelity_compare_{args.device}.png", dpi=110)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
