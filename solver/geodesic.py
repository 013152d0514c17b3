"""Geodesic distances from the outlet and the weights of METHOD.md §6 (host side, cached).

Three methods, all from maintained libraries:
- "exact": Mitchell-Mount-Papadimitriou exact polyhedral geodesics (pygeodesic); measured on a
  sphere of 2562 vertices: 0.06% from great circles, 30 ms; stops at the radius limit.
- "heat": heat method (Crane et al. 2013, potpourri3d): ~1% mean but up to 10% within a few
  rings of the source (the heat kernel's smoothing); fastest on very large meshes.
- "dijkstra": the paper's cheap option on the edge graph (scipy): over-estimates (paths follow
  edges, 8% mean on the same sphere) but honours the radius natively.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph


def geodesic_distances(vertices: np.ndarray, faces: np.ndarray, source: int,
                       method: str = "heat", limit: float = np.inf) -> np.ndarray:
    """Surface distance (m) from vertex `source` to every vertex; np.inf beyond `limit`."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if method == "exact":
        import pygeodesic.geodesic as pygeodesic

        algo = pygeodesic.PyGeodesicAlgorithmExact(vertices, faces.astype(np.int32))
        # pygeodesic 0.1.11 overflows on vertices a max_distance leaves unreached, so the whole
        # surface is propagated and the limit applied below (0.3 s at 10k vertices).
        d, _ = algo.geodesicDistances(np.array([int(source)]), None)
        d = np.asarray(d, dtype=np.float64)
    elif method == "heat":
        import potpourri3d as pp3d

        d = pp3d.compute_distance(vertices, faces, int(source))
        d = np.asarray(d, dtype=np.float64)
    elif method == "dijkstra":
        e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        e = np.unique(np.sort(e, axis=1), axis=0)
        w = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
        n = len(vertices)
        graph = scipy.sparse.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
        d = scipy.sparse.csgraph.dijkstra(graph, directed=False, indices=int(source), limit=limit)
    else:
        raise ValueError(f"unknown geodesic method {method!r} (use 'exact', 'heat' or 'dijkstra')")
    d = np.where(d <= limit, d, np.inf)
    return d


def geodesic_factor(distances: np.ndarray, sigma: float, power: float) -> np.ndarray:
    """exp(-(d / sigma)^p): 1 at the outlet, falling with distance, 0 where d is infinite."""
    with np.errstate(over="ignore", invalid="ignore"):
        f = np.exp(-np.power(distances / sigma, power))
    return np.where(np.isfinite(distances), f, 0.0)


def equivalent_radius(volume: float) -> float:
    return float((3.0 * abs(volume) / (4.0 * np.pi)) ** (1.0 / 3.0))
