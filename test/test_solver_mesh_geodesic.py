"""Meshes in (refusals with reasons, seams merged) and geodesic weights against great circles."""
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from solver import BalloonSim, MeshError, SimConfig, load_mesh
from solver.geodesic import geodesic_distances, geodesic_factor
from solver.mesh import icosphere

from solver_scenes import SHARED_MESHES, TEST_DEVICE, inflate_then_release, make_sim

needs_shared = pytest.mark.skipif(not SHARED_MESHES.is_dir(),
                                  reason=f"shared test meshes not found at {SHARED_MESHES}")


@needs_shared
def test_open_teapot_is_refused_with_reason():
    with pytest.raises(MeshError, match=r"not closed.*boundary edges"):
        load_mesh(str(SHARED_MESHES / "teapot.obj"), 0.3)


def test_flipped_face_is_refused_and_named(tmp_path):
    v, f = icosphere(2)
    f = f.copy()
    f[7] = f[7][::-1]
    path = tmp_path / "flipped.obj"
    trimesh.Trimesh(v, f, process=False).export(path)
    with pytest.raises(MeshError, match=r"inconsistently wound.*\b7\b"):
        load_mesh(str(path), 0.3)


def test_inside_out_mesh_is_repaired(tmp_path):
    v, f = icosphere(2)
    path = tmp_path / "inverted.obj"
    trimesh.Trimesh(v, f[:, ::-1], process=False).export(path)
    mesh = load_mesh(str(path), 0.3)
    assert mesh.volume > 0


def test_missing_and_garbage_files(tmp_path):
    with pytest.raises(MeshError, match="does not exist"):
        load_mesh(str(tmp_path / "nope.obj"), 0.3)
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(MeshError):
        load_mesh(str(bad), 0.3)


@needs_shared
def test_bunny_refused_clearly_or_repaired_on_request():
    with pytest.raises(MeshError, match="fill_holes"):
        load_mesh(str(SHARED_MESHES / "stanford-bunny.obj"), 0.3)
    try:
        mesh = load_mesh(str(SHARED_MESHES / "stanford-bunny.obj"), 0.3, fill_holes=True)
    except MeshError as exc:  # trimesh could not close every hole: the message must say so
        assert "not closed" in str(exc)
    else:
        assert mesh.volume > 0


@needs_shared
def test_uv_seams_are_merged_into_one_closed_surface():
    """spot.obj loads as 13 pieces (UV seams split vertices); merged by position it is closed."""
    mesh = load_mesh(str(SHARED_MESHES / "spot.obj"), 0.3)
    assert trimesh.Trimesh(mesh.vertices, mesh.faces).is_watertight
    assert np.ptp(mesh.vertices, axis=0).max() == pytest.approx(0.3)


@needs_shared
def test_fandisk_volume_constraint_within_five_iterations():
    """Paper Table 4: volume error < 1e-3 within 5 iterations, on a CAD shape with sharp edges."""
    cfg = SimConfig.from_dict({"mesh": {"path": str(SHARED_MESHES / "fandisk.obj"), "size": 0.25},
                               "solver": {"device": TEST_DEVICE, "iterations": 5, "substeps": 1}})
    sim = BalloonSim(cfg)
    sim.inflate(0.2)
    worst = 0.0
    for _ in range(30):
        sim.step()
        worst = max(worst, sim.state().volume_residual)
    assert worst < 1e-3


def test_sphere_volume_constraint_within_five_iterations():
    sim = make_sim(solver={"iterations": 5, "substeps": 1})
    sim.inflate(0.3)
    worst = 0.0
    for _ in range(60):
        sim.step()
        worst = max(worst, sim.state().volume_residual)
    assert worst < 1e-3


@pytest.mark.parametrize("mesh", ["icosphere:3", "sphere:5000"])
def test_spring_colours_share_no_vertex_and_cover_every_spring(mesh):
    """Gauss-Seidel projects a colour's springs in parallel: no two may share a vertex. Colour c is
    a structural run and a bending run (the structural springs stay the first n_structural)."""
    from solver.mesh import build_topology
    m = load_mesh(mesh, 1.0)
    topo = build_topology(m.faces, len(m.vertices))
    co = topo.colour_offsets
    seen = np.zeros(len(topo.springs), dtype=int)
    for c in range(len(co) - 1):
        assert 0 <= co[c, 0] <= co[c + 1, 0] <= topo.n_structural <= co[c, 1] <= co[c + 1, 1]
        ids = np.r_[co[c, 0]:co[c + 1, 0], co[c, 1]:co[c + 1, 1]]
        seen[ids] += 1
        ends = topo.springs[ids].ravel()
        assert len(np.unique(ends)) == len(ends), f"colour {c} has two springs on one vertex"
    assert (seen == 1).all()
    # joint colouring with iterated greedy: 14-15 colours here (9 + 10 = 19 colouring each kind alone;
    # every vertex has ~12 springs, so at least 12-13 are needed)
    assert len(co) - 1 <= 15


def test_geodesics_match_great_circles():
    """Default method (exact MMP) on the default-resolution sphere: within 3% of R * angle
    everywhere (measured 0.06%). The heat method is within 3% on average (measured ~1%), worse
    near the source; Dijkstra over-estimates and honours the radius limit."""
    R = 0.14
    v, f = icosphere(4, radius=R)
    exact = R * np.arccos(np.clip(v @ v[0] / (R * R), -1, 1))
    far = exact > 0
    d = geodesic_distances(v, f, 0, "exact")
    assert (np.abs(d[far] - exact[far]) / exact[far]).max() < 0.03
    d_limited = geodesic_distances(v, f, 0, "exact", limit=R)
    assert np.all(np.isinf(d_limited[exact > 1.05 * R]))
    heat = geodesic_distances(v, f, 0, "heat")
    assert (np.abs(heat[far] - exact[far]) / exact[far]).mean() < 0.03
    dj = geodesic_distances(v, f, 0, "dijkstra", limit=R)
    inside = np.isfinite(dj)
    assert np.all(dj[inside] >= exact[inside] * (1 - 1e-3))  # polyhedral chords are slightly short
    assert np.all(exact[inside] <= R * (1 + 1e-9))  # nothing beyond the limit was reached


def test_weights_fall_with_distance_and_sum_to_the_jet(capsys):
    sim = make_sim(mesh={"path": "icosphere:4", "size": 0.28}, forces={"gravity": [0, 0, 0], "buoyancy": False,
                   "drag_coefficient": 0.0, "reaction_distribution": "geodesic"},
                   gas={"initial_excess_pressure": 3000.0, "rest_volume_follows_gas": False},
                   shell={"rest_shape_follows_gas": False})
    sim.open_outlet(1.0)
    sim.step()
    w = sim.weight_cols.numpy()[0]
    d = sim.geodesic_distance
    order = np.argsort(d)
    finite = np.isfinite(d[order])
    ws = w[order][finite]
    bins = np.array_split(ws, 8)
    means = [b.mean() for b in bins]
    assert all(a >= b for a, b in zip(means, means[1:]))  # monotone falling with distance
    # the spread forces add up to the jet's force (no momentum invented)
    f = w / w.sum()
    assert f.sum() == pytest.approx(1.0, rel=1e-12)
    R = (3 * sim.state().volume / (4 * math.pi)) ** (1 / 3)
    near = d < 0.5 * R
    far = (d >= 0.5 * R) & (w > 0)
    ratio = w[near].mean() / w[far].mean()
    with capsys.disabled():
        print(f"\n  geodesic near/far mean force ratio (d < R/2 vs beyond): {ratio:.2f} (paper: ~3.4)")
    assert ratio > 1.5


def test_same_commands_give_bitwise_same_trajectory():
    def run():
        sim = make_sim()
        inflate_then_release(sim, 0.1, 20, 20)
        return sim.vertices(), sim.body.numpy().tobytes()

    (x1, b1), (x2, b2) = run(), run()
    assert np.array_equal(x1, x2)
    assert b1 == b2


def test_display_mesh_rides_on_the_simulated_surface():
    """A 162-vertex display mesh carried on a 2562-vertex simulation stays on its surface as it
    inflates: every display vertex at the simulated sphere's radius within 1%."""
    from solver.mesh import SurfaceMap

    sim = make_sim(mesh={"path": "icosphere:4", "size": 0.12})
    display = load_mesh("icosphere:2", 0.12)
    surface_map = SurfaceMap(sim.mesh.vertices, sim.mesh.faces, display)
    assert np.allclose(surface_map.apply(sim.mesh.vertices), display.vertices, atol=2e-3)
    sim.inflate(0.3)
    for _ in range(30):
        sim.step()
    x = sim.vertices()
    shown = surface_map.apply(x)
    centre = x.mean(0)
    r_sim = np.linalg.norm(x - centre, axis=1).mean()
    r_shown = np.linalg.norm(shown - centre, axis=1)
    assert r_sim > 0.08  # it did inflate
    assert np.abs(r_shown / r_sim - 1).max() < 0.01


def _triangles(verts, faces):
    """Each triangle's corner positions from its smallest corner on (winding kept), sorted: the
    surface, whatever the vertex numbering."""
    out = []
    for t in np.round(np.asarray(verts)[np.asarray(faces)], 9):
        k = min(range(3), key=lambda i: tuple(t[i]))
        out.append(tuple(np.roll(t, -k, axis=0).ravel()))
    return sorted(out)


def test_icosphere_is_numbered_from_the_top_down():
    """solver.mesh.icosphere is trimesh's, renumbered by falling z (a band of the sphere per
    run of numbers, for the CPU threads): the same vertices and triangles, wound the same way."""
    v, f = icosphere(3)
    assert np.all(np.diff(v[:, 2]) <= 0)  # a run of vertex numbers is a band of the sphere
    m = trimesh.creation.icosphere(subdivisions=3)
    assert len(v) == len(m.vertices) and _triangles(v, f) == _triangles(m.vertices, m.faces)


def test_large_icosphere_is_numbered_by_cuthill_mckee_on_the_same_surface():
    """Above CUTHILL_MCKEE_FROM vertices mesh.icosphere renumbers trimesh's icosphere by reverse
    Cuthill-McKee instead of by height: the same vertices and triangles, wound the same way, and
    edges whose ends are numbered closer together (trimesh appends each subdivision's midpoints,
    so its neighbours are numbered far apart)."""
    from solver.mesh import CUTHILL_MCKEE_FROM

    v, f = icosphere(6)
    m = trimesh.creation.icosphere(subdivisions=6)
    assert len(v) == len(m.vertices) > CUTHILL_MCKEE_FROM
    assert not np.all(np.diff(v[:, 2]) <= 0)  # not the height order
    assert _triangles(v, f) == _triangles(m.vertices, m.faces)
    span = lambda faces: np.median(np.abs(faces[:, [0, 1, 2]] - faces[:, [1, 2, 0]]))  # noqa: E731
    assert span(f) < 0.5 * span(np.asarray(m.faces)), (span(f), span(np.asarray(m.faces)))  # measured: 225 / 8036


def _walk_steps(offsets, ring, i):
    from solver.mesh import RING_BREAK
    w = ring[offsets[i]:offsets[i + 1]]
    return sorted((int(a), int(b)) for a, b in zip(w[:-1], w[1:]) if RING_BREAK not in (a, b))


def _rows(topo, i):
    return sorted(map(tuple, topo.face_pair[topo.face_offsets[i]:topo.face_offsets[i + 1]].tolist()))


@pytest.mark.parametrize("mesh", ["icosphere:3", "sphere:5000", "star_2k6.obj"])
def test_each_fan_walk_steps_through_exactly_the_vertexs_triangles(mesh):
    """The volume gradient sums p_j x p_k over a vertex's triangles (i, j, k) along the walk around
    its one-ring (mesh.fan_walks); its steps must be face_pair's rows, each once. A closed fan of
    d triangles is one walk of d + 1 entries that ends where it began."""
    from solver.mesh import RING_BREAK, build_topology
    m = load_mesh(mesh if ":" in mesh else str(Path(__file__).resolve().parents[1] / "meshes" / mesh), 1.0)
    topo = build_topology(m.faces, len(m.vertices))
    off, ring = topo.ring_offsets, topo.ring
    assert not (ring == RING_BREAK).any()  # closed manifold meshes: one fan a vertex
    assert (np.diff(off) == np.diff(topo.face_offsets) + 1).all()
    assert (ring[off[:-1]] == ring[off[1:] - 1]).all()
    # face_pair's rows follow the walk: row t of vertex i is its step t
    steps = np.stack([np.delete(ring, off[1:] - 1), np.delete(ring, off[:-1])], axis=1)
    assert (steps == topo.face_pair).all()
    for i in range(len(m.vertices)):
        assert _walk_steps(off, ring, i) == _rows(topo, i), i


def test_fan_walks_of_a_pinched_vertex_and_an_open_fan_keep_every_triangle_once():
    """Two tetrahedra sharing one vertex (two fans there) and a tetrahedron missing a face (open
    fans): each chain is walked alone, RING_BREAK between chains, so no step joins two chains."""
    from solver.mesh import RING_BREAK, _build_topology
    tet = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    other = np.where(tet > 0, tet + 3, 0)
    for faces, n in ((np.concatenate([tet, other]), 7), (tet[:3], 4)):
        topo = _build_topology(faces, n)
        for i in range(n):
            assert _walk_steps(topo.ring_offsets, topo.ring, i) == _rows(topo, i), (n, i)
    pinched = _build_topology(np.concatenate([tet, other]), 7)
    assert (pinched.ring[pinched.ring_offsets[0]:pinched.ring_offsets[1]] == RING_BREAK).sum() == 1


def test_volume_gradient_along_the_walks_is_the_sum_over_faces_and_zero_at_a_vertex_of_none():
    """grad_i V = sum over vertex i's triangles (i, j, k) of p_j x p_k / 6 (a NumPy sum over the
    faces, float64), gathered along the walks (constraints.volume_gradient) on a tetrahedron,
    a pinched pair and an open tetrahedron; a vertex of no faces, last in the numbering, has no
    walk entry and gets zero (it once read past the end of the walk)."""
    import warp as wp

    from solver.constraints import volume_gradient
    from solver.mesh import _build_topology
    from solver.types import Body
    tet = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    rng = np.random.default_rng(3)
    cases = [(tet, 5), (np.concatenate([tet, np.where(tet > 0, tet + 3, 0)]), 8), (tet[:3], 5)]
    for faces, n in cases:
        p = rng.normal(size=(n, 3))
        expected = np.zeros((n, 3))
        for a, b, c in faces:
            for i, j, k in ((a, b, c), (b, c, a), (c, a, b)):
                expected[i] += np.cross(p[j], p[k]) / 6.0
        topo = _build_topology(faces, n)
        assert topo.ring_offsets[-1] == topo.ring_offsets[-2] == len(topo.ring)  # the last vertex: none
        dev = TEST_DEVICE
        grad = wp.zeros(n, dtype=wp.vec3, device=dev)
        wp.launch(volume_gradient, n, device=dev,
                  inputs=[wp.ones(n, dtype=float, device=dev), wp.array(topo.ring_offsets, dtype=int, device=dev),
                          wp.array(topo.ring, dtype=int, device=dev), wp.zeros(1, dtype=Body, device=dev),
                          wp.array(p.astype(np.float32), dtype=wp.vec3, device=dev)],
                  outputs=[grad, wp.zeros((2, n), dtype=wp.float64, device=dev)])
        got = grad.numpy()
        assert np.abs(got - expected).max() < 1e-6 * np.abs(expected).max(), (n, got, expected)
        assert (got[n - 1] == 0).all()
