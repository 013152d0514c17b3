#!/usr/bin/env python3
"""Generate the balloon meshes in ``meshes/`` (deterministic, no downloads).

Shapes (all sizes in metres, +z up, origin at the volume centroid of each
mesh, outward winding, one closed genus-0 body per file):

* ``round``     11-inch party balloon: mildly teardrop surface of revolution,
                0.28 m wide, ~0.31 m tall, rounded point (the neck / outlet)
                at -z.  Radially deformed geodesic icosphere.
* ``ellipsoid`` semi-axes 0.15 x 0.15 x 0.20 m.  Deformed geodesic icosphere.
* ``sausage``   260-style modelling balloon: capsule 0.05 m diameter x 0.60 m
                long along z (nozzle end at -z).  Octahedral hemispherical
                caps + staggered (near equilateral) cylinder band.
* ``heart``     puffy foil-style heart, 0.30 m across (x), 0.28 m tall (z),
                ~0.10 m thick (y).  manifold3d level set of a smooth union of
                two flattened round cones.
* ``dog``       balloon dog made of 0.05 m tubes: capsules (body, neck, head,
                snout, 2 ears, 4 legs, tail) smooth-unioned (5 mm fillet) and
                meshed with manifold3d's level set.  Faces +x, feet at -z.
* ``star``      spiky star: 12 sharp conical spikes along the icosahedron
                vertex directions, 0.30 m tip to tip (one spike tip at -z).

Every mesh is post-processed with edge flips (Delaunay-like, only across
nearly flat edges) and tangential Laplacian relaxation with re-projection
onto the exact implicit surface, so triangles are well shaped; the sharp
star tips are pinned.

Three resolutions per shape: ``coarse`` (~640 vertices), ``default``
(~2.5k) and ``fine`` (~8-9k, limited so that all files stay < 5 MB).
File names carry the actual vertex count rounded to two significant
digits: ``round_640.obj``, ``round_2k6.obj``, ``round_9k.obj`` ...

Usage:  python scripts/make_meshes.py [--out DIR] [--no-write]
Each shape is also available in memory: ``make_<shape>(level)`` returns a
``trimesh.Trimesh`` (``level`` in ``LEVELS``); ``build(shape, level)`` too.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time

import numpy as np
import scipy.sparse as sp
import trimesh
from trimesh.exchange.obj import export_obj

LEVELS = ("coarse", "default", "fine")
DIGITS = 6  # decimals written to OBJ (1 micrometre)
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MESH_DIR = os.path.join(REPO, "meshes")


# ----------------------------------------------------------------------------
# small helpers working on both python floats and numpy arrays
# ----------------------------------------------------------------------------
def _clip(x, lo, hi):
    if isinstance(x, np.ndarray):
        return np.clip(x, lo, hi)
    return min(max(x, lo), hi)


def _sqrt(x):
    if isinstance(x, np.ndarray):
        return np.sqrt(np.maximum(x, 0.0))
    return math.sqrt(x) if x > 0.0 else 0.0


def _where(c, a, b):
    if isinstance(c, np.ndarray):
        return np.where(c, a, b)
    return a if c else b


def _smin(a, b, k):
    """Polynomial smooth minimum (blend radius k)."""
    h = _clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def _capsule(x, y, z, a, b, r):
    """Signed distance to the capsule with axis a-b and radius r."""
    bax, bay, baz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    pax, pay, paz = x - a[0], y - a[1], z - a[2]
    h = _clip((pax * bax + pay * bay + paz * baz) / (bax * bax + bay * bay + baz * baz), 0.0, 1.0)
    dx, dy, dz = pax - bax * h, pay - bay * h, paz - baz * h
    return _sqrt(dx * dx + dy * dy + dz * dz) - r


def _round_cone(x, y, z, a, b, r1, r2):
    """Signed distance to a round cone (sphere r1 at a, sphere r2 at b, hull)."""
    bax, bay, baz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    l2 = bax * bax + bay * bay + baz * baz
    rr = r1 - r2
    a2 = l2 - rr * rr
    il2 = 1.0 / l2
    pax, pay, paz = x - a[0], y - a[1], z - a[2]
    yy = pax * bax + pay * bay + paz * baz
    zz = yy - l2
    qx, qy, qz = pax * l2 - bax * yy, pay * l2 - bay * yy, paz * l2 - baz * yy
    x2 = qx * qx + qy * qy + qz * qz
    y2 = yy * yy * l2
    z2 = zz * zz * l2
    k = math.copysign(1.0, rr) * rr * rr * x2
    d_top = _sqrt(x2 + z2) * il2 - r2
    d_bot = _sqrt(x2 + y2) * il2 - r1
    d_mid = (_sqrt(x2 * a2 * il2) + yy * rr) * il2 - r1
    szz = _where(zz > 0, 1.0, -1.0)
    syy = _where(yy > 0, 1.0, -1.0)
    return _where(szz * a2 * z2 > k, d_top, _where(syy * a2 * y2 < k, d_bot, d_mid))


def _unit(v):
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# ----------------------------------------------------------------------------
# mesh utilities
# ----------------------------------------------------------------------------
def geodesic_sphere(freq):
    """Class-I geodesic icosphere of unit radius, 10*freq^2+2 vertices.

    The icosahedron is oriented with vertices at the poles (0,0,+-1); the 12
    icosahedron corners are vertices 0..11.  Shared edge points are indexed
    by a canonical key, so the construction is exact and deterministic.
    """
    zr, rr = 1.0 / math.sqrt(5.0), 2.0 / math.sqrt(5.0)
    corners = [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0)]
    for off, zk in ((0.0, zr), (0.5, -zr)):  # upper ring, then the staggered lower ring
        for k in range(5):
            a = 2 * math.pi * (k + off) / 5
            corners.append((rr * math.cos(a), rr * math.sin(a), zk))
    C = np.array(corners)
    U = [2 + k for k in range(5)]
    L = [7 + k for k in range(5)]
    faces = []
    for k in range(5):
        k1 = (k + 1) % 5
        faces += [(0, U[k], U[k1]), (1, L[k1], L[k]), (U[k], L[k], U[k1]), (U[k1], L[k], L[k1])]
    fixed = []
    for a, b, c in faces:  # orient outward (convex, so centroid test is exact)
        n = np.cross(C[b] - C[a], C[c] - C[a])
        fixed.append((a, b, c) if n @ (C[a] + C[b] + C[c]) > 0 else (a, c, b))
    index = {}
    verts = []

    def vid(weights):
        key = tuple(sorted((ci, w) for ci, w in weights if w))
        if key not in index:
            p = sum(w * C[ci] for ci, w in key) / freq
            index[key] = len(verts)
            verts.append(p / np.linalg.norm(p))
        return index[key]

    for ci in range(12):
        vid([(ci, freq)])
    tris = []
    for a, b, c in fixed:
        g = {}
        for i in range(freq + 1):
            for j in range(freq + 1 - i):
                g[i, j] = vid([(a, freq - i - j), (b, i), (c, j)])
        for i in range(freq):
            for j in range(freq - i):
                tris.append((g[i, j], g[i + 1, j], g[i, j + 1]))
                if i + j < freq - 1:
                    tris.append((g[i + 1, j], g[i + 1, j + 1], g[i, j + 1]))
    return np.array(verts), np.array(tris, dtype=np.int64)


def octa_capsule(n, radius, length):
    """Capsule along z: octasphere caps (freq n) + staggered cylinder band."""
    ids = {}
    verts = []

    def vid(key):
        if key not in ids:
            ids[key] = len(verts)
            verts.append(key)
        return ids[key]

    tris = []
    for sx in (1, -1):
        for sy in (1, -1):
            for sz in (1, -1):
                corner = {}
                for i in range(n + 1):
                    for j in range(n + 1 - i):
                        k = n - i - j
                        corner[i, j] = vid((sx * i, sy * j, sz * k))
                for i in range(n):
                    for j in range(n - i):
                        t = [(corner[i, j], corner[i + 1, j], corner[i, j + 1])]
                        if i + j < n - 1:
                            t.append((corner[i + 1, j], corner[i + 1, j + 1], corner[i, j + 1]))
                        for a, b, c in t:
                            tris.append((a, b, c) if sx * sy * sz > 0 else (a, c, b))
    g = np.array(verts, dtype=float) / n
    p = np.sin(0.5 * np.pi * np.abs(g)) * np.sign(g)  # equal angles along edges
    p = _unit(p)
    z = np.array([k for (_, _, k) in verts])
    half = 0.5 * length - radius
    m = 4 * n  # vertices on the equator ring
    d_ring = radius * math.sqrt(3.0) / 2.0 * (2.0 * math.pi / m)
    steps = max(2, int(round(2.0 * half / d_ring / 2.0)) * 2)  # even
    eq = np.nonzero(z == 0)[0]
    phi = np.arctan2(p[eq, 1], p[eq, 0]) % (2 * np.pi)
    eq = eq[np.argsort(phi)]
    eq_phi = np.sort(phi)
    pos = []
    remap_top = {}
    remap_bot = {}
    nv = 0
    for v in range(len(verts)):  # top cap copy (z >= 0) and bottom copy (z <= 0)
        if z[v] >= 0:
            remap_top[v] = nv
            pos.append(p[v] * radius + (0, 0, half))
            nv += 1
    for v in range(len(verts)):
        if z[v] <= 0:
            remap_bot[v] = nv
            pos.append(p[v] * radius - (0, 0, half))
            nv += 1
    faces = []
    for a, b, c in tris:
        if z[a] >= 0 and z[b] >= 0 and z[c] >= 0:
            faces.append((remap_top[a], remap_top[b], remap_top[c]))
        else:
            faces.append((remap_bot[a], remap_bot[b], remap_bot[c]))
    # band rings: ring 0 = top equator, ring `steps` = bottom equator
    rings = [[remap_top[v] for v in eq]]
    for s in range(1, steps):
        zs = half - 2.0 * half * s / steps
        ang = eq_phi + s * np.pi / m  # half-step stagger per ring
        ring = []
        for a in ang:
            pos.append((radius * math.cos(a), radius * math.sin(a), zs))
            ring.append(nv)
            nv += 1
        rings.append(ring)
    shift = steps // 2  # bottom ring is rotated by `shift` full steps
    rings.append([remap_bot[eq[(j + shift) % m]] for j in range(m)])
    for s in range(steps):
        A, B = rings[s], rings[s + 1]
        for j in range(m):
            j1 = (j + 1) % m
            faces.append((A[j], B[j], A[j1]))
            faces.append((A[j1], B[j], B[j1]))
    return np.array(pos, dtype=float), np.array(faces, dtype=np.int64)


def ray_cast(F, centre, dirs, tmax, iters=60):
    """Surface points centre + t*dir of a star-shaped implicit (bisection)."""
    lo = np.zeros(len(dirs))
    hi = np.full(len(dirs), float(tmax))
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        inside = F(centre + mid[:, None] * dirs) < 0
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    return centre + (0.5 * (lo + hi))[:, None] * dirs


def edges_of(f):
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


def gradient(F, p, eps=1e-6):
    g = np.empty_like(p)
    for k in range(3):
        d = np.zeros(3)
        d[k] = eps
        g[:, k] = (F(p + d) - F(p - d)) / (2 * eps)
    return g


def project(F, p, iters=4):
    """Newton projection of points onto the zero set of the implicit F."""
    for _ in range(iters):
        val = F(p)
        g = gradient(F, p)
        p = p - (val / np.maximum((g * g).sum(1), 1e-30))[:, None] * g
    return p


def relax(v, f, F, iters=20, step=0.5, pinned=None):
    """Tangential uniform-Laplacian smoothing, re-projected onto F = 0."""
    n = len(v)
    e = edges_of(f)
    rows, cols = np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]]
    A = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    deg = np.asarray(A.sum(1)).ravel()
    keep = v[pinned].copy() if pinned is not None else None
    for _ in range(iters):
        nrm = _unit(gradient(F, v))
        d = A @ v / deg[:, None] - v
        d -= (d * nrm).sum(1, keepdims=True) * nrm
        v = v + step * d
        v = project(F, v, iters=2)
        if pinned is not None:
            v[pinned] = keep
    return v


def flip_edges(v, f, max_passes=30, max_dihedral_deg=25.0):
    """Delaunay-style edge flips (only across nearly flat edges)."""
    f = f.copy()
    cos_lim = math.cos(math.radians(max_dihedral_deg))
    for _ in range(max_passes):
        nf = len(f)
        he = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        opp = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
        fid = np.tile(np.arange(nf), 3)
        key = np.minimum(he[:, 0], he[:, 1]) * len(v) + np.maximum(he[:, 0], he[:, 1])
        order = np.lexsort((he[:, 0] > he[:, 1], key))
        key_s = key[order]
        assert np.all(key_s[0::2] == key_s[1::2]), "mesh is not closed 2-manifold"
        h1, h2 = order[0::2], order[1::2]
        a, b = he[h1, 0], he[h1, 1]
        c, d = opp[h1], opp[h2]
        f1, f2 = fid[h1], fid[h2]

        def ang(p, q, r):  # angle at p in triangle p,q,r
            u, w = v[q] - v[p], v[r] - v[p]
            return np.arctan2(np.linalg.norm(np.cross(u, w), axis=1), (u * w).sum(1))

        score = ang(c, a, b) + ang(d, a, b) - np.pi
        n1 = _unit(np.cross(v[b] - v[a], v[c] - v[a]))
        n2 = _unit(np.cross(v[a] - v[b], v[d] - v[b]))
        m1 = np.cross(v[a] - v[c], v[d] - v[c])  # new faces (c,a,d), (d,b,c)
        m2 = np.cross(v[b] - v[d], v[c] - v[d])
        nsum = n1 + n2
        ok = (score > 1e-3) & ((n1 * n2).sum(1) > cos_lim)
        ok &= ((m1 * nsum).sum(1) > 0) & ((m2 * nsum).sum(1) > 0)
        cand = np.nonzero(ok)[0]
        if len(cand) == 0:
            break
        cand = cand[np.argsort(-score[cand], kind="stable")]
        valence = np.bincount(np.r_[he[:, 0]], minlength=len(v))
        existing = set(key.tolist())
        used = np.zeros(nf, dtype=bool)
        nflip = 0
        for i in cand.tolist():
            fa, fb = f1[i], f2[i]
            if used[fa] or used[fb]:
                continue
            ai, bi, ci, di = int(a[i]), int(b[i]), int(c[i]), int(d[i])
            if ci == di or valence[ai] <= 4 or valence[bi] <= 4:
                continue
            k = min(ci, di) * len(v) + max(ci, di)
            if k in existing:
                continue
            existing.add(k)
            used[fa] = used[fb] = True
            valence[ai] -= 1
            valence[bi] -= 1
            valence[ci] += 1
            valence[di] += 1
            f[fa] = (ci, ai, di)
            f[fb] = (di, bi, ci)
            nflip += 1
        if nflip == 0:
            break
    return f


def improve(v, f, F, rounds=3, iters=15, pinned=None, flips=True):
    for _ in range(rounds):
        if flips:
            f = flip_edges(v, f)
        v = relax(v, f, F, iters=iters, pinned=pinned)
    return v, f


def canonical(v, f):
    """Order vertices lexicographically and faces canonically (determinism)."""
    order = np.lexsort((v[:, 2], v[:, 1], v[:, 0]))
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    v, f = v[order], inv[f]
    r = np.argmin(f, axis=1)
    f = np.stack([f[np.arange(len(f)), (r + k) % 3] for k in range(3)], axis=1)
    f = f[np.lexsort((f[:, 2], f[:, 1], f[:, 0]))]
    return v, f


def level_set_mesh(scalar_sdf, bounds, edge):
    """manifold3d level set of an SDF (negative inside) -> canonical (v, f)."""
    import manifold3d

    M = manifold3d.Manifold.level_set(lambda x, y, z: -scalar_sdf(x, y, z), bounds, edge)
    if M.status() != manifold3d.Error.NoError or M.num_vert() == 0:
        raise RuntimeError("level set failed: %s" % M.status())
    mm = M.to_mesh64()
    v = np.asarray(mm.vert_properties, dtype=float)[:, :3]
    f = np.asarray(mm.tri_verts, dtype=np.int64)
    return canonical(v, f)


def finish(v, f, F=None):
    """Centre on the volume centroid and wrap as a trimesh.Trimesh."""
    mesh = trimesh.Trimesh(v, f, process=False)
    if mesh.volume < 0:
        mesh.invert()
    c = mesh.center_mass
    # round to the written precision (and drop negative zeros) so that the
    # in-memory mesh equals what is written to the OBJ file
    mesh = trimesh.Trimesh(np.round(mesh.vertices - c, DIGITS) + 0.0, mesh.faces, process=False)
    if F is not None:  # every face must be oriented like the implicit's gradient
        cen = mesh.triangles_center + c
        g = gradient(F, cen)
        bad = int(((g * mesh.face_normals).sum(1) <= 0).sum())
        if bad:
            raise RuntimeError("%d faces folded / inverted" % bad)
    return mesh


# ----------------------------------------------------------------------------
# shapes
# ----------------------------------------------------------------------------
ICO_FREQ = {"coarse": 8, "default": 16, "fine": 30}


def _check_level(level):
    if level not in LEVELS:
        raise ValueError("level must be one of %s" % (LEVELS,))


# --- round party balloon -----------------------------------------------------
ROUND_R = 0.14      # equatorial radius (11-inch balloon, 0.28 m wide)
ROUND_SZ = 1.04     # vertical stretch (slightly taller than wide)
ROUND_TIP = 0.14    # relative bulge towards the neck
ROUND_SIGMA = 0.42  # angular width (rad) of the neck bulge


def _round_r(u):
    phi = np.arccos(np.clip(-u[:, 2], -1.0, 1.0))  # angle from the -z pole
    return ROUND_R * (1.0 + ROUND_TIP * np.exp(-0.5 * (phi / ROUND_SIGMA) ** 2))


def _round_F(p):
    q = p * (1.0, 1.0, 1.0 / ROUND_SZ)
    nq = np.linalg.norm(q, axis=1)
    return (nq - _round_r(q / nq[:, None])) * ROUND_SZ


def make_round(level="default"):
    _check_level(level)
    u, f = geodesic_sphere(ICO_FREQ[level])
    v = u * _round_r(u)[:, None] * (1.0, 1.0, ROUND_SZ)
    v = relax(v, f, _round_F, iters=30)
    return finish(v, f, _round_F)


# --- ellipsoid -----------------------------------------------------------------
ELL_AXES = np.array([0.15, 0.15, 0.20])


def _ell_F(p):
    return (np.linalg.norm(p / ELL_AXES, axis=1) - 1.0) * ELL_AXES.min()


def make_ellipsoid(level="default"):
    _check_level(level)
    u, f = geodesic_sphere(ICO_FREQ[level])
    v = relax(u * ELL_AXES, f, _ell_F, iters=30)
    return finish(v, f, _ell_F)


# --- sausage (modelling balloon) ----------------------------------------------
SAUSAGE_R = 0.025
SAUSAGE_L = 0.60
SAUSAGE_N = {"coarse": 3, "default": 6, "fine": 11}


def _sausage_F(p):
    h = 0.5 * SAUSAGE_L - SAUSAGE_R
    return _capsule(p[:, 0], p[:, 1], p[:, 2], (0.0, 0.0, -h), (0.0, 0.0, h), SAUSAGE_R)


def make_sausage(level="default"):
    _check_level(level)
    v, f = octa_capsule(SAUSAGE_N[level], SAUSAGE_R, SAUSAGE_L)
    v, f = improve(v, f, _sausage_F, rounds=2, iters=20)
    return finish(v, f, _sausage_F)


# --- heart (foil-style) --------------------------------------------------------
HEART_TIP = (0.0, 0.0, -0.15)      # bottom point (sphere centre)
HEART_LOBE = 0.065                  # |x| of the lobe centres
HEART_LOBE_Z = 0.03
HEART_R_LOBE = 0.085
HEART_R_TIP = 0.012
HEART_FLAT = 1.75                   # y squash: half thickness = r / HEART_FLAT
HEART_BLEND = 0.03
HEART_CENTRE = np.array([0.0, 0.0, -0.03])


def _heart_sdf(x, y, z):
    ys = y * HEART_FLAT
    d1, d2 = (_round_cone(x, ys, z, HEART_TIP, (sx * HEART_LOBE, 0.0, HEART_LOBE_Z),
                          HEART_R_TIP, HEART_R_LOBE) for sx in (1.0, -1.0))
    return _smin(d1, d2, HEART_BLEND)


def _heart_F(p):
    return _heart_sdf(p[:, 0], p[:, 1], p[:, 2])


def make_heart(level="default"):
    _check_level(level)
    # the heart is star-shaped about HEART_CENTRE: cast the icosphere's rays
    # onto it (icosphere pole 1 hits the bottom point, which is pinned)
    u, f = geodesic_sphere(ICO_FREQ[level])
    v = ray_cast(_heart_F, HEART_CENTRE, u, 0.3)
    v, f = improve(v, f, _heart_F, rounds=3, iters=20, pinned=np.array([1]))
    return finish(v, f, _heart_F)


# --- balloon dog ---------------------------------------------------------------
DOG_R = 0.025
_CHEST = (0.05, 0.0, 0.15)
_HIP = (-0.06, 0.0, 0.15)
_NECK_TOP = (0.10, 0.0, 0.265)
_HEAD = (0.125, 0.0, 0.275)
DOG_PARTS = [  # (name, a, b, radius)
    ("body", _CHEST, _HIP, DOG_R),
    ("neck", _CHEST, _NECK_TOP, DOG_R),
    ("head", _NECK_TOP, _HEAD, 0.029),
    ("snout", _HEAD, (0.215, 0.0, 0.262), DOG_R),
    ("ear_l", _NECK_TOP, (0.075, 0.045, 0.33), DOG_R),
    ("ear_r", _NECK_TOP, (0.075, -0.045, 0.33), DOG_R),
    ("leg_fl", _CHEST, (0.07, 0.05, DOG_R), DOG_R),
    ("leg_fr", _CHEST, (0.07, -0.05, DOG_R), DOG_R),
    ("leg_bl", _HIP, (-0.08, 0.05, DOG_R), DOG_R),
    ("leg_br", _HIP, (-0.08, -0.05, DOG_R), DOG_R),
    ("tail", _HIP, (-0.13, 0.0, 0.25), 0.02),
]
DOG_BLEND = 0.005
DOG_EDGE = {"coarse": 0.022, "default": 0.0133, "fine": 0.0074}


def _dog_sdf(x, y, z):
    d = None
    for _, a, b, r in DOG_PARTS:
        di = _capsule(x, y, z, a, b, r)
        d = di if d is None else _smin(d, di, DOG_BLEND)
    return d


def _dog_F(p):
    return _dog_sdf(p[:, 0], p[:, 1], p[:, 2])


def make_dog(level="default"):
    _check_level(level)
    pts = np.array([q for _, a, b, _ in DOG_PARTS for q in (a, b)])
    lo, hi = pts.min(0) - 0.04, pts.max(0) + 0.04
    v, f = level_set_mesh(_dog_sdf, list(lo) + list(hi), DOG_EDGE[level])
    v = project(_dog_F, v)
    v, f = improve(v, f, _dog_F)
    return finish(v, f, _dog_F)


# --- spiky star ------------------------------------------------------------------
STAR_R0 = 0.06       # core radius
STAR_TIP = 0.15      # tip radius (0.30 m tip to tip)
STAR_THETA = 0.5536  # angular half-width of a spike (half the icosahedron edge angle)
STAR_P = 1.5         # >1: concave flanks, smooth base


def _star_dirs():
    u, _ = geodesic_sphere(1)
    return u[:12]


def _star_r(u):
    cosang = np.clip(u @ _star_dirs().T, -1.0, 1.0)
    t = np.clip(1.0 - np.arccos(cosang) / STAR_THETA, 0.0, None).max(1)
    return STAR_R0 + (STAR_TIP - STAR_R0) * t ** STAR_P


def _star_F(p):
    n = np.linalg.norm(p, axis=1)
    return n - _star_r(p / n[:, None])


def make_star(level="default"):
    _check_level(level)
    u, f = geodesic_sphere(ICO_FREQ[level])
    v = u * _star_r(u)[:, None]
    v, f = improve(v, f, _star_F, rounds=3, iters=20, pinned=np.arange(12))
    return finish(v, f, _star_F)


SHAPES = {
    "round": make_round,
    "ellipsoid": make_ellipsoid,
    "sausage": make_sausage,
    "heart": make_heart,
    "dog": make_dog,
    "star": make_star,
}


def build(shape, level="default"):
    return SHAPES[shape](level)


# ----------------------------------------------------------------------------
# output
# ----------------------------------------------------------------------------
def count_tag(n):
    """Vertex count rounded to two significant digits: 642->'640', 2562->'2k6', 9002->'9k'."""
    if n < 1000:
        return str(int(round(n, -1 if n >= 100 else 0)))
    k = float("%.2g" % (n / 1000.0))
    if k >= 10:
        return "%dk" % int(round(k))
    whole, frac = divmod(int(round(k * 10)), 10)
    return "%dk%d" % (whole, frac) if frac else "%dk" % whole


def file_name(shape, mesh):
    return "%s_%s.obj" % (shape, count_tag(len(mesh.vertices)))


def obj_text(mesh):
    return export_obj(mesh, include_normals=False, include_color=False, include_texture=False,
                      write_texture=False, digits=DIGITS, header=None)


def quality(mesh):
    """(min angle, 1st percentile of per-face min angle, max aspect) in degrees."""
    t = mesh.triangles
    L = np.stack([np.linalg.norm(t[:, (i + 1) % 3] - t[:, (i + 2) % 3], axis=1)
                  for i in range(3)], axis=1)
    ang = []
    for i in range(3):
        a, b, c = L[:, i], L[:, (i + 1) % 3], L[:, (i + 2) % 3]
        ang.append(np.arccos(np.clip((b * b + c * c - a * a) / (2 * b * c), -1, 1)))
    mn = np.degrees(np.min(ang, axis=0))
    r_in = 2.0 * mesh.area_faces / L.sum(1)
    aspect = L.max(1) / (2.0 * np.sqrt(3.0) * r_in)  # 1 for equilateral
    return float(mn.min()), float(np.percentile(mn, 1)), float(aspect.max())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=MESH_DIR)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    t0 = time.time()
    rows = []
    written = []
    for shape in SHAPES:
        for level in LEVELS:
            t1 = time.time()
            mesh = build(shape, level)
            dt = time.time() - t1
            name = file_name(shape, mesh)
            size = 0
            if not args.no_write:
                os.makedirs(args.out, exist_ok=True)
                text = obj_text(mesh)
                with open(os.path.join(args.out, name), "w", newline="\n") as fh:
                    fh.write(text)
                size = len(text.encode())
                written.append(name)
            mn, p1, asp = quality(mesh)
            ext = mesh.extents
            rows.append((name, level, len(mesh.vertices), len(mesh.faces), mesh.is_watertight,
                         mesh.is_winding_consistent, mesh.euler_number, mesh.volume, mesh.area,
                         mn, p1, asp, "%.3fx%.3fx%.3f" % tuple(ext), size, dt))
    if not args.no_write:  # drop stale outputs of earlier runs (other vertex counts)
        pat = re.compile(r"^(%s)_[0-9k]+\.obj$" % "|".join(SHAPES))
        for fn in sorted(os.listdir(args.out)):
            if pat.match(fn) and fn not in written:
                os.remove(os.path.join(args.out, fn))
                print("removed stale", fn)
    hdr = ("file", "level", "verts", "faces", "watertight", "wind_ok", "euler", "volume_m3",
           "area_m2", "min_ang", "p1_ang", "max_asp", "extents_m", "bytes", "s")
    fmt = "%-18s %-7s %6s %6s %-10s %-7s %5s %10s %9s %7s %6s %7s %-19s %8s %5s"
    print(fmt % hdr)
    for r in rows:
        print(fmt % (r[0], r[1], r[2], r[3], r[4], r[5], r[6], "%.6f" % r[7], "%.5f" % r[8],
                     "%.1f" % r[9], "%.1f" % r[10], "%.2f" % r[11], r[12], r[13], "%.1f" % r[14]))
    print("total %d bytes, %.1f s" % (sum(r[13] for r in rows), time.time() - t0))
    bad = [r[0] for r in rows if not (r[4] and r[5] and r[6] == 2 and r[7] > 0)]
    if bad:
        print("INVALID:", bad, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
