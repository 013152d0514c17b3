"""Quick frame timings on one device (a smoke check before the full bench): python scripts/gpu_smoke.py cuda"""
import sys
import time

import warp as wp

from solver import BalloonSim, SimConfig

dev = sys.argv[1] if len(sys.argv) > 1 else "cuda"
wp.init()
print("device:", wp.get_device(dev).name, "warp", wp.__version__, flush=True)
for sub in [int(s) for s in (sys.argv[2:] or ["4", "5", "6", "7"])]:
    for method in ("gauss_seidel", "jacobi"):
        for graph in (True, False):
            cfg = SimConfig.from_dict({"mesh": {"path": f"icosphere:{sub}", "size": 0.28},
                                       "gas": {"initial_excess_pressure": 3000.0},
                                       "solver": {"device": dev, "method": method, "iterations": 10,
                                                  "substeps": 1, "cuda_graph": graph}})
            sim = BalloonSim(cfg)
            sim.open_outlet(1.0)
            for _ in range(20):
                sim.step()
            wp.synchronize_device(dev)
            n = 200
            t = time.perf_counter()
            for _ in range(n):
                sim.step()
            wp.synchronize_device(dev)
            ms = (time.perf_counter() - t) / n * 1e3
            st = sim.state()
            print(f"icosphere:{sub} N={sim.n_vertices} {method:12s} graph={graph!s:5s} {ms:8.3f} ms/frame "
                  f"vol_res={st.volume_residual:.1e} finite={all(abs(c) < 1e6 for c in st.com)}", flush=True)
