"""Meshes in: load, check that they can hold gas, scale; and the topology the solver needs.

Everything here is NumPy on the host and runs once per mesh.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh


class MeshError(ValueError):
    """A mesh cannot be used as a closed balloon shell; the message says what and where."""


@dataclass
class ShellMesh:
    vertices: np.ndarray  # (N,3) float64, m
    faces: np.ndarray  # (F,3) int32, outward (counter-clockwise seen from outside)
    source: str

    @property
    def volume(self) -> float:
        v = self.vertices[self.faces]
        return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


CUTHILL_MCKEE_FROM = 20_000  # icospheres of more vertices than this are numbered by reverse Cuthill-McKee


def icosphere(subdivisions: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """trimesh's icosphere, renumbered: subdivision appends each level's midpoints, so
    neighbours were numbered far apart.

    Up to CUTHILL_MCKEE_FROM vertices from the top down (by falling z, like the Fibonacci
    sphere): a run of vertex numbers is a band of the sphere, which lets the CPU threads
    (block_loop.Team) work on disjoint memory (2 threads took 0.96x the one-thread frame at 10k
    vertices in trimesh's order, 1.69x in this one). Above, by reverse Cuthill-McKee on the edge
    graph (SciPy), whose level sets are bands too but whose neighbours lie closer in memory: on
    an H100 (session 11, bench/results/gpu/h100_run11d) Jacobi frames took 0.274 against 0.309 ms
    at 41k vertices, 0.530 / 0.707 at 164k and 1.93 / 2.82 at 655k, Gauss-Seidel 5-25% less;
    at 2.6k and 10k it was within -3% / +4.5% on the GPU and up to 8% slower on the CPU."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    v, f = np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces)
    order = _cuthill_mckee(f, len(v)) if len(v) > CUTHILL_MCKEE_FROM else np.argsort(-v[:, 2], kind="stable")
    new_index = np.empty_like(order)
    new_index[order] = np.arange(len(order))
    return v[order], new_index[f].astype(np.int32)


def _cuthill_mckee(faces: np.ndarray, n: int) -> np.ndarray:
    """Reverse Cuthill-McKee numbering of the mesh's edge graph, as new -> old."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]).astype(np.int64)
    g = coo_matrix((np.ones(len(e), dtype=np.int8), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return np.asarray(reverse_cuthill_mckee((g + g.T).tocsr(), symmetric_mode=True), dtype=np.int64)


def fibonacci_sphere(n: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A sphere of exactly n near-uniform vertices (Fibonacci lattice, convex-hull faces, wound
    outwards): sizes between the icosphere's factor-4 steps, e.g. 100k or 1M vertices."""
    from scipy.spatial import ConvexHull

    k = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    v = radius * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    f = ConvexHull(v).simplices.astype(np.int32)
    tri = v[f]
    outward = np.einsum("ij,ij->i", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), tri.sum(1)) > 0
    f[~outward] = f[~outward][:, ::-1]
    return v, f


def load_mesh(path: str, size: float, fill_holes: bool = False) -> ShellMesh:
    """Load a closed shell, merged by position, checked, centred and scaled so its largest
    extent is `size` metres. `path` may be "icosphere:SUBDIV" or "sphere:VERTICES"."""
    generated = {"sphere": (fibonacci_sphere, "VERTICES", 12, 4_000_000, 100000),
                 "icosphere": (icosphere, "SUBDIVISIONS", 0, 9, 4)}
    kind = path.split(":", 1)[0]
    if ":" in path and kind in generated:
        make, what, lo, hi, example = generated[kind]
        try:
            count = int(path.split(":", 1)[1])
        except ValueError:
            raise MeshError(f"'{path}': expected {kind}:{what}, e.g. {kind}:{example}") from None
        if not lo <= count <= hi:
            raise MeshError(f"'{path}': {what.lower()} must be in {lo}..{hi}")
        v, f = make(count, radius=0.5 * size)
        return ShellMesh(v, f, path)
    p = Path(path)
    if not p.is_file():
        raise MeshError(f"mesh file '{path}' does not exist")
    try:
        loaded = trimesh.load(str(p), force="mesh", process=True, merge_tex=True, merge_norm=True)
    except Exception as exc:  # trimesh raises many types; the user needs the file and the reason
        raise MeshError(f"mesh file '{path}' could not be read: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"mesh file '{path}' holds no triangles")
    mesh = loaded
    mesh.merge_vertices(merge_tex=True, merge_norm=True)  # UV seams split vertices; gas needs one surface
    check_shell(mesh, path, fill_holes)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int32)
    extent = float((v.max(0) - v.min(0)).max())
    if extent <= 0:
        raise MeshError(f"mesh file '{path}' has zero extent")
    v = (v - 0.5 * (v.max(0) + v.min(0))) * (size / extent)
    return ShellMesh(v, f, str(p))


def check_shell(mesh: trimesh.Trimesh, name: str, fill_holes: bool) -> None:
    """Refuse meshes that cannot hold gas; repair only what is safe (winding, small holes)."""
    areas = mesh.area_faces
    bad = np.flatnonzero(areas <= 1e-12 * max(float(areas.max()), 1e-300))
    if len(bad):
        mesh.update_faces(areas > 1e-12 * float(areas.max()))
        mesh.remove_unreferenced_vertices()
    if not mesh.is_watertight and fill_holes:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight:
        edges = mesh.edges_sorted
        unique, counts = np.unique(edges, axis=0, return_counts=True)
        open_edges = unique[counts == 1]
        nonmanifold = unique[counts > 2]
        where = []
        if len(open_edges):
            pts = mesh.vertices[open_edges[:, 0]]
            where.append(f"{len(open_edges)} boundary edges (e.g. near {np.round(pts[0], 4).tolist()})")
        if len(nonmanifold):
            where.append(f"{len(nonmanifold)} non-manifold edges shared by > 2 faces")
        hint = "" if fill_holes else "; set fill_holes to try closing small holes"
        raise MeshError(f"mesh '{name}' is not closed, so it cannot hold gas: "
                        f"{', '.join(where) or 'not watertight'}{hint}")
    bodies = mesh.body_count
    if bodies != 1:
        raise MeshError(f"mesh '{name}' has {bodies} separate pieces; a balloon must be one closed surface")
    if not mesh.is_winding_consistent:
        flipped = find_flipped_faces(mesh.faces)
        raise MeshError(f"mesh '{name}' has inconsistently wound faces (some normals point inward): "
                        f"{len(flipped)} faces disagree with a neighbour, e.g. face(s) "
                        f"{flipped[:5].tolist()}; fix the winding in the source file")
    if mesh.volume < 0:
        mesh.invert()  # consistently inside-out: flipping every face is an exact repair


def find_flipped_faces(faces: np.ndarray) -> np.ndarray:
    """Faces that share an edge traversed in the same direction by a neighbour (winding breaks)."""
    faces = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    fid = np.tile(np.arange(len(faces)), 3)
    key = e[:, 0] * (int(faces.max()) + 1) + e[:, 1]
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    return np.unique(fid[counts[inv] > 1])


@dataclass
class Topology:
    """Connectivity the kernels gather over (CSR: row i lists what touches vertex i)."""
    springs: np.ndarray  # (S,2) int32 vertex pairs: structural edges first, then bending pairs
    n_structural: int
    spring_offsets: np.ndarray  # (N+1,) int32 CSR over vertices
    spring_other: np.ndarray  # (2S,) int32 the other vertex of each incident spring
    spring_index: np.ndarray  # (2S,) int32 which spring
    face_offsets: np.ndarray  # (N+1,) int32 CSR over vertices
    face_pair: np.ndarray  # (3F,2) int32 the other two vertices of an incident face, cyclic order; a
    #                        vertex's rows in walk order (fan_walks): a row's k is the next row's j
    face_index: np.ndarray  # (3F,) int32 which face
    ring_offsets: np.ndarray  # (N+1,) int32 CSR over vertices into ring
    ring: np.ndarray  # int32 vertex i's one-ring as a walk (fan_walks): sum cross(p[ring[s]], p[ring[s+1]])
    #                   over its steps is sum cross(p_j, p_k) over face_pair's rows, one gather a neighbour
    jacobi_scale: np.ndarray  # (S,) float32 1 / max(degree of the two ends): keeps Jacobi stable
    colour_offsets: np.ndarray  # (C+1, 2): colour c = springs[o[c,0]:o[c+1,0]] (structural) and
    #                             springs[o[c,1]:o[c+1,1]] (bending); no two springs of a colour share a vertex


_TOPOLOGIES: dict = {}  # (vertices, faces' shape, digest) -> Topology, newest last
_CACHED_SPRINGS = 2_000_000  # older topologies stay while all together hold fewer springs (host memory)


def build_topology(faces: np.ndarray, n_vertices: int) -> Topology:
    """The mesh's topology, memoised: a pure function of the faces, and colouring its springs is
    a Python loop (~10 s at 655k vertices), so simulators on one mesh (benchmarks, tests,
    remeshing back and forth) share one Topology, whose arrays are read-only."""
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    key = (int(n_vertices), faces.shape, hashlib.sha1(faces.tobytes()).hexdigest())
    topo = _TOPOLOGIES.pop(key, None) or _build_topology(faces, n_vertices)
    _TOPOLOGIES[key] = topo
    while len(_TOPOLOGIES) > 1 and sum(len(t.springs) for t in _TOPOLOGIES.values()) > _CACHED_SPRINGS:
        _TOPOLOGIES.pop(next(iter(_TOPOLOGIES)))
    return topo


def shell_springs(faces: np.ndarray) -> tuple[np.ndarray, int]:
    """(S, 2) int64 vertex pairs and how many of them are structural: the unique edges first, then
    the bending pairs, the two vertices opposite each shared edge (Fig 1); uncoloured."""
    faces = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    opp = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    ks, os_ = key[order], opp[order]
    structural = np.unique(ks, axis=0)
    same = np.all(ks[1:] == ks[:-1], axis=1)
    bending = np.stack([os_[:-1][same], os_[1:][same]], axis=1)
    bending = bending[bending[:, 0] != bending[:, 1]]
    return np.concatenate([structural, bending]).astype(np.int64), len(structural)


def _build_topology(faces: np.ndarray, n_vertices: int) -> Topology:
    springs, n_struct = shell_springs(faces)
    # Colour all springs together for Gauss-Seidel (one launch a colour on a GPU: 14 colours on an
    # icosphere, where colouring each kind on its own took 9 + 10 = 19), then sort each kind by colour:
    # the structural springs stay the first n_struct (the kernels pick the compliance by index)
    # and colour c is two contiguous runs, colour_offsets[c, 0]: and colour_offsets[c, 1]:.
    colours = colour_springs_iterated(springs, n_vertices)
    o_s = np.argsort(colours[:n_struct], kind="stable")
    o_b = n_struct + np.argsort(colours[n_struct:], kind="stable")
    springs = springs[np.concatenate([o_s, o_b])].astype(np.int64)
    n_colours = int(colours.max()) + 1 if len(colours) else 0
    colour_offsets = np.stack([
        np.concatenate([[0], np.cumsum(np.bincount(colours[o_s], minlength=n_colours))]),
        n_struct + np.concatenate([[0], np.cumsum(np.bincount(colours[o_b], minlength=n_colours))])], axis=1)
    s_ids = np.arange(len(springs))

    ends = np.concatenate([springs[:, 0], springs[:, 1]])
    others = np.concatenate([springs[:, 1], springs[:, 0]])
    sids = np.concatenate([s_ids, s_ids])
    order = np.lexsort((sids, ends))  # stable, deterministic gather order
    counts = np.bincount(ends, minlength=n_vertices)
    spring_offsets = np.concatenate([[0], np.cumsum(counts)])

    f_ids = np.arange(len(faces))
    corner = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    pair = np.concatenate([faces[:, [1, 2]], faces[:, [2, 0]], faces[:, [0, 1]]])
    fids = np.concatenate([f_ids, f_ids, f_ids])
    forder = np.lexsort((fids, corner))
    fcounts = np.bincount(corner, minlength=n_vertices)
    face_offsets = np.concatenate([[0], np.cumsum(fcounts)])

    # each vertex's rows in walk order around its fan (fan_walks), so every array per row (face_pair,
    # face_index, the sim's rest areas and corner matrices) follows the walk
    ring_offsets, ring, walked = fan_walks(face_offsets, pair[forder], n_vertices)
    forder = forder[walked]
    scale = 1.0 / np.maximum(counts[springs[:, 0]], counts[springs[:, 1]])
    topo = Topology(
        springs=springs.astype(np.int32), n_structural=n_struct,
        spring_offsets=spring_offsets.astype(np.int32), spring_other=others[order].astype(np.int32),
        spring_index=sids[order].astype(np.int32),
        face_offsets=face_offsets.astype(np.int32), face_pair=pair[forder].astype(np.int32),
        face_index=fids[forder].astype(np.int32), ring_offsets=ring_offsets, ring=ring,
        jacobi_scale=scale.astype(np.float32),
        colour_offsets=colour_offsets.astype(np.int64))
    for a in vars(topo).values():
        if isinstance(a, np.ndarray):
            a.flags.writeable = False  # shared by every simulator on this mesh
    return topo


SLICE_ROWS = 32  # rows a slice of the sliced spring layout: a warp


def spring_rows(spring_offsets: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Where each vertex's spring entries lie in a sliced layout (SELL-`width`): runs of `width`
    vertices are a slice, padded to its longest row, and entry k of the slice's row l lies at
    slice_start + width k + l, so a warp's threads, each at its entry k, load neighbouring words
    (bench.spring_layout: 0.81x the CSR pass at 1M vertices, H100). width 1 is the CSR layout.
    Returns (rows, pos, total): rows (N, 3) int32 (first entry, end, stride) a vertex, pos (2S,)
    the place of each CSR entry, total the entries with the padding (never read: a row ends)."""
    n = len(spring_offsets) - 1
    degree = np.diff(spring_offsets).astype(np.int64)
    slices = (n + width - 1) // width
    padded = np.zeros(slices * width, dtype=np.int64)
    padded[:n] = degree
    slice_start = np.concatenate([[0], np.cumsum(padded.reshape(slices, width).max(axis=1) * width)])
    vertex = np.arange(n)
    first = slice_start[vertex // width] + vertex % width
    rows = np.stack([first, first + width * degree, np.full(n, width)], axis=1).astype(np.int32)
    owner = np.repeat(vertex, degree)
    pos = first[owner] + width * (np.arange(spring_offsets[-1]) - spring_offsets[owner])
    if slice_start[-1] >= 2**31:  # (int32 entries: ~178M vertices of 12 springs)
        raise ValueError(f"{slice_start[-1]} spring entries do not fit int32 indices")
    return rows, pos, int(slice_start[-1])


RING_BREAK = -1  # in a fan walk: the next entry starts a new chain (no step into or out of it)
_WALKED_DEGREE = 32  # vertices of more faces (a UV sphere's poles) are walked in Python: a bounded table


def fan_walks(face_offsets: np.ndarray, face_pair: np.ndarray,
              n_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each vertex's incident faces as a walk around its one-ring: (offsets (N+1,), walk) int32,
    and `rows` (int64), the permutation of face_pair's rows that lists each vertex's in walk order.

    Vertex i's rows (j, k) of face_pair chain up, k of one row being j of the next, around a
    closed fan: the walk is j0 j1 ... j(d-1) j0 (d + 1 entries), and its steps (walk[s], walk[s+1])
    are exactly the rows. A sum of cross(p_j, p_k) over the rows (the volume gradient) then loads
    each neighbour once instead of twice, and so does a loop over the rows in walk order that
    keeps the last row's k for the next row's j. Where the rows do not make one closed fan (a
    vertex two fans touch at, an open edge), each chain of rows is walked on its own and chains
    are separated by RING_BREAK, so the steps are still exactly the rows. Vectorised: a walk step
    is one NumPy pass over all vertices; vertices of several chains or many faces are walked in
    Python (meshes have few)."""
    offs = np.asarray(face_offsets, dtype=np.int64)
    pair = np.asarray(face_pair, dtype=np.int64)
    deg = np.diff(offs)
    corner = np.repeat(np.arange(n_vertices, dtype=np.int64), deg)
    n = max(int(n_vertices), 1)
    key = corner * n + pair[:, 0]  # (corner, j) -> row: the row a walk at j takes next
    order = np.argsort(key, kind="stable")
    key = key[order]  # sorted
    succ = np.full(len(key), -1, dtype=np.int64)
    unique_key = np.ones(len(key), dtype=bool)
    if len(key):
        want = corner * n + pair[:, 1]
        pos = np.minimum(np.searchsorted(key, want), len(key) - 1)
        succ = np.where(key[pos] == want, order[pos], -1)
        del want, pos
        dup = key[1:] == key[:-1]
        unique_key[order[1:][dup]] = unique_key[order[:-1][dup]] = False
    del key, order
    # Walk every vertex from its first row, d steps; one closed fan: back at the first row after
    # exactly d steps, every row visited once. walked[i, t]: the row vertex i's walk takes at step t.
    first = offs[:-1]
    cur = first.copy()
    ok = (deg > 0) & (deg <= _WALKED_DEGREE)
    width = int(deg[ok].max(initial=0))
    walked = np.zeros((n_vertices, width), dtype=np.int32 if len(pair) < 2**31 else np.int64)
    visited = np.zeros(len(pair), dtype=np.int64)
    for t in range(width):
        live = np.flatnonzero(ok & (t < deg))
        rows = cur[live]
        walked[live, t] = rows
        visited[rows] += 1
        nxt = succ[rows]
        bad = (nxt < 0) | ~unique_key[rows]
        ok[live[bad]] = False
        cur[live[~bad]] = nxt[~bad]
    ok &= cur == first
    ok &= np.bincount(corner, weights=(visited == 1), minlength=n_vertices).astype(np.int64) == deg
    row_order = np.arange(len(pair), dtype=np.int64)
    simple = np.flatnonzero(ok)
    in_rows = np.arange(width)[None, :] < deg[simple, None]
    row_order[np.repeat(first[simple], deg[simple]) + (np.cumsum(in_rows, axis=1) - 1)[in_rows]] = \
        walked[simple][in_rows]
    del walked
    lengths = np.where(ok, deg + 1, 0)
    chains = {}
    for i in np.flatnonzero((deg > 0) & ~ok):  # several fans, open, or a hub: each chain walked alone
        w, taken = _chain_walk(pair[offs[i]:offs[i + 1]])
        chains[int(i)] = w
        row_order[offs[i]:offs[i + 1]] = offs[i] + np.asarray(taken, dtype=np.int64)
        lengths[i] = len(w)
    ring_offsets = np.concatenate([[0], np.cumsum(lengths)])
    # a closed fan's walk: its rows' j in walk order, then the first j again
    j_walked = pair[row_order, 0]
    ring = np.empty(int(ring_offsets[-1]), dtype=np.int64)
    in_simple = ok[corner]
    ring[(ring_offsets[:-1][corner] + np.arange(len(pair)) - offs[:-1][corner])[in_simple]] = j_walked[in_simple]
    ring[ring_offsets[simple] + deg[simple]] = j_walked[first[simple]]
    for i, w in chains.items():
        ring[ring_offsets[i]:ring_offsets[i + 1]] = w
    return ring_offsets.astype(np.int32), ring.astype(np.int32), row_order


def _chain_walk(rows: np.ndarray) -> tuple[list[int], list[int]]:
    """One vertex's rows (j, k) as chains j -> k -> ..., RING_BREAK between; and the rows' indices
    in the order walked. An open chain starts at a row whose j ends no row (its first row)."""
    left = list(range(len(rows)))
    walk: list[int] = []
    taken: list[int] = []
    while left:
        ends = {int(rows[q, 1]) for q in left}
        r = next((q for q in left if int(rows[q, 0]) not in ends), left[0])
        left.remove(r)
        if walk:
            walk.append(RING_BREAK)
        walk += [int(rows[r, 0]), int(rows[r, 1])]
        taken.append(r)
        while True:
            r = next((q for q in left if int(rows[q, 0]) == walk[-1]), None)
            if r is None:
                break
            left.remove(r)
            taken.append(r)
            walk.append(int(rows[r, 1]))
    return walk, taken


def colour_springs(pairs: np.ndarray, n_vertices: int) -> np.ndarray:
    """Greedy edge colouring: the smallest colour used by neither end (deterministic)."""
    used = [0] * n_vertices  # bit c set: vertex already has a spring of colour c
    out = np.empty(len(pairs), dtype=np.int64)
    for k, (a, b) in enumerate(pairs.tolist()):
        taken = used[a] | used[b]
        c = (~taken & (taken + 1)).bit_length() - 1  # lowest clear bit
        out[k] = c
        used[a] |= 1 << c
        used[b] |= 1 << c
    return out


def colour_springs_iterated(pairs: np.ndarray, n_vertices: int, work: int = 300_000) -> np.ndarray:
    """Greedy edge colouring, then Culberson's iterated greedy: recolour greedily taking the
    springs colour class by colour class (classes in reverse order, or largest first), which never
    needs more colours than the last pass; deterministic. Passes while their total work (springs x
    passes) stays under `work` (~0.2 s here). Colours (before: each kind coloured alone, 9 + 10):
    icospheres of 642 / 2.6k / 10k vertices and a 20k Fibonacci sphere 14; from ~150k springs on
    there is no time for a pass at start-up and the greedy colours stay (41k / 164k icospheres
    17, a 100k Fibonacci sphere 16)."""
    if len(pairs) == 0:
        return np.zeros(0, dtype=np.int64)
    best = colour_springs(pairs, n_vertices)
    c = best
    for k in range(max(0, work // max(len(pairs), 1) - 1)):
        m = int(c.max()) + 1
        sizes = np.bincount(c, minlength=m)
        classes = np.argsort(-sizes, kind="stable") if k % 2 else np.arange(m)[::-1]
        rank = np.empty(m, dtype=np.int64)
        rank[classes] = np.arange(m)
        order = np.argsort(rank[c], kind="stable")
        c = np.empty_like(c)
        c[order] = colour_springs(pairs[order], n_vertices)
        if c.max() < best.max():
            best = c
    return best


def lumped_masses(vertices: np.ndarray, faces: np.ndarray, total_mass: float) -> np.ndarray:
    """Per-vertex mass (kg): surface density x one third of each incident triangle's area."""
    v = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    lumped = np.zeros(len(vertices))
    for k in range(3):
        np.add.at(lumped, faces[:, k], area / 3.0)
    if np.any(lumped <= 0):
        raise MeshError(f"{int(np.sum(lumped <= 0))} vertices belong to no triangle of non-zero area")
    return lumped * (total_mass / area.sum())


class SurfaceMap:
    """Carries a (coarser) display mesh on the simulated surface: each display vertex is tied to
    the closest point of the simulated rest surface (triangle + barycentric weights), so a robot
    or viewer can be sent a few hundred triangles of a 100k-vertex simulation."""

    def __init__(self, sim_vertices: np.ndarray, sim_faces: np.ndarray, display: ShellMesh):
        from scipy.spatial import cKDTree

        v, f, p = np.asarray(sim_vertices), np.asarray(sim_faces), display.vertices
        # candidates: the triangles around the 4 nearest simulated vertices of each display vertex
        _, near = cKDTree(v).query(p, k=min(4, len(v)))
        incident = [[] for _ in range(len(v))]
        for t, (a, b, c) in enumerate(f.tolist()):
            incident[a].append(t)
            incident[b].append(t)
            incident[c].append(t)
        tri = np.empty(len(p), dtype=np.int64)
        points = np.empty_like(p)
        for m in range(len(p)):
            cand = np.unique(np.concatenate([incident[k] for k in np.atleast_1d(near[m])]))
            q = trimesh.triangles.closest_point(v[f[cand]], np.repeat(p[m][None], len(cand), 0))
            best = int(np.argmin(np.linalg.norm(q - p[m], axis=1)))
            tri[m], points[m] = cand[best], q[best]
        self.triangles = f[tri]  # (M,3) simulated vertex ids
        self.weights = trimesh.triangles.points_to_barycentric(
            np.asarray(sim_vertices)[self.triangles], points)  # (M,3)
        self.faces = display.faces
        self.rest_vertices = display.vertices

    def apply(self, sim_vertices_now: np.ndarray) -> np.ndarray:
        """(M,3) display vertex positions for the simulated vertices now."""
        return np.einsum("mk,mkj->mj", self.weights, sim_vertices_now[self.triangles])
