"""How many 32-byte memory sectors a GPU warp's gathers touch: a host-only count (no GPU), for
the orderings the solver chooses (solver/mesh.py).

A warp runs 32 consecutive vertices (rows of the CSR) in lockstep; each of its loads fetches whole
32-byte sectors, so the fewer distinct sectors its rows' gathers fall in, the less traffic each
load instruction makes through L1 / L2 (session 11: a layout that doubled the bytes of per-spring
data made the Jacobi pass 14-61% slower from 100k vertices, so that traffic is what the pass
pays for at scale). Counted per warp, averaged over the mesh:

  spring data  a 4-byte array indexed by spring (multiplier, rest length, scale): by the
               Gauss-Seidel colour order the springs are numbered in, and by the Jacobi slot order
               (mesh.Topology.jacobi_springs)
  positions    a 12-byte array indexed by the other end of each row entry (positions; inverse
               masses and grad V follow the same indices), in the solver's vertex numbering
               (mesh.locality_order) and in the one the mesh came in

    python -m bench.gather_locality [--meshes icosphere:4,icosphere:7,sphere:100000]
"""
from __future__ import annotations

import argparse

import numpy as np

WARP = 32
SECTOR = 32  # bytes


def sectors_per_warp(offsets: np.ndarray, index: np.ndarray, element_bytes: int, warp: int = WARP) -> float:
    """Mean number of distinct sectors of an array of `element_bytes` elements that the row
    entries of each `warp` consecutive rows index (CSR: rows offsets[i]:offsets[i + 1])."""
    n = len(offsets) - 1
    w = np.repeat(np.arange(n) // warp, np.diff(offsets)).astype(np.int64)
    sec = index.astype(np.int64) * element_bytes // SECTOR
    key = w * (int(sec.max()) + 1) + sec
    return len(np.unique(key)) / (int(w.max()) + 1)


def measure(topo, source_topo=None) -> dict:
    """`topo`: the solver's (vertices renumbered by mesh.locality_order); `source_topo`: the
    same mesh in its file's or generator's numbering, for the positions before renumbering."""
    r = {"spring_data_colour_order": sectors_per_warp(topo.spring_offsets, topo.spring_index, 4),
         "spring_data_jacobi_order": sectors_per_warp(topo.spring_offsets, topo.jacobi_index, 4),
         "positions": sectors_per_warp(topo.spring_offsets, topo.spring_other, 12)}
    if source_topo is not None:
        r["positions_source_numbering"] = sectors_per_warp(source_topo.spring_offsets, source_topo.spring_other, 12)
    return r


def main(argv=None) -> int:
    from solver.mesh import build_topology, load_source_mesh

    from .common import load_mesh_cached, log

    ap = argparse.ArgumentParser(prog="python -m bench.gather_locality", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", default="icosphere:4,icosphere:6,sphere:100000,icosphere:7,sphere:1000000")
    args = ap.parse_args(argv)
    for name in args.meshes.split(","):
        m = load_mesh_cached(name, 0.28, False)
        src = load_source_mesh(name, 0.28)
        r = measure(build_topology(np.asarray(m.faces), len(m.vertices)),
                    build_topology(np.asarray(src.faces), len(src.vertices)))
        log(f"{name} N={len(m.vertices)}: sectors a warp touches: " + ", ".join(f"{k} {v:.0f}" for k, v in r.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
