"""Switch a running balloon to another mesh of the same shape (another resolution) and keep
its gas, pose and momentum (issue: fidelity levels).

Each vertex of the new rest mesh is located on the old rest mesh (nearest old vertex, then the
incident triangle that contains its projection: barycentric coordinates), and the same
barycentric combination of the old *current* positions and velocities gives its position and
velocity now, so dents and wrinkles carry over. Then the exact invariants are restored:
  - centre of mass: the new vertices are shifted so the mass-weighted centre is the old one (m);
  - linear momentum: a uniform velocity correction makes sum m v equal the old one (kg m/s);
  - angular momentum about the CoM: the body's L is kept; the inertia is recomputed from the
    new vertices and omega = I^-1 L;
  - gas: moles, rest volume and rest-length scale are copied; P = n R T / V follows from the new
    shell's volume (the same to discretisation, ~1e-3 between icosphere levels).
Controls (inflow, outlet opening, wind, regulator, jet direction) carry over; the outlet moves to
the new vertex nearest the old outlet in the body frame.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from .config import R_GAS
from .mesh import ShellMesh
from .types import Body


def locate(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(face index, barycentric (3,)) of each point on the closed mesh (vertices, faces).

    Candidate faces are those around the point's nearest vertex; the one whose plane projection
    has the largest smallest barycentric coordinate wins, and negative coordinates are clipped
    (points between candidates land on the nearest edge)."""
    from scipy.spatial import cKDTree

    nearest = cKDTree(vertices).query(points)[1]
    order = np.argsort(faces.ravel(), kind="stable")
    incident = order // 3  # face of each (vertex, corner) entry, grouped by vertex
    counts = np.bincount(faces.ravel(), minlength=len(vertices))
    offsets = np.concatenate([[0], np.cumsum(counts)])
    width = int(counts.max())
    cand = np.full((len(points), width), -1, dtype=np.int64)
    for k in range(width):
        has = counts[nearest] > k
        cand[has, k] = incident[offsets[nearest[has]] + k]
    tri = vertices[faces[np.maximum(cand, 0)]]  # (P, W, 3 corners, 3)
    e0, e1 = tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0]
    d = points[:, None, :] - tri[:, :, 0]
    d00, d01, d11 = (e0 * e0).sum(-1), (e0 * e1).sum(-1), (e1 * e1).sum(-1)
    d20, d21 = (d * e0).sum(-1), (d * e1).sum(-1)
    den = np.where(np.abs(d00 * d11 - d01 * d01) > 0, d00 * d11 - d01 * d01, 1.0)
    b1 = (d11 * d20 - d01 * d21) / den
    b2 = (d00 * d21 - d01 * d20) / den
    bary = np.stack([1.0 - b1 - b2, b1, b2], axis=-1)
    score = np.where(cand >= 0, bary.min(-1), -np.inf)
    best = score.argmax(1)
    rows = np.arange(len(points))
    b = np.clip(bary[rows, best], 0.0, None)
    b /= b.sum(1, keepdims=True)
    return cand[rows, best], b


def transfer(old, new) -> None:
    """Put `new` (a BalloonSim built on the new mesh) into the state of `old`, in place."""
    rec = old.body.numpy()[0]  # positions are stored relative to rec["origin"]; it carries over
    x_old = old.x.numpy().astype(np.float64)
    v_old = old.v.numpy().astype(np.float64)
    face, bary = locate(new.mesh.vertices, old.mesh.vertices, old.mesh.faces)
    corners = old.mesh.faces[face]  # (N_new, 3)
    x = np.einsum("nk,nkd->nd", bary, x_old[corners])
    v = np.einsum("nk,nkd->nd", bary, v_old[corners])
    mass_scale = float(rec["mass_scale"])
    m_old, m_new = old.mass_rest * mass_scale, new.mass_rest * mass_scale
    com_old = (m_old[:, None] * x_old).sum(0) / m_old.sum()
    x += com_old - (m_new[:, None] * x).sum(0) / m_new.sum()
    p_old = (m_old[:, None] * v_old).sum(0)
    v += (p_old - (m_new[:, None] * v).sum(0)) / m_new.sum()
    new.x.assign(x.astype(np.float32))
    new.v.assign(v.astype(np.float32))

    from .sim import _body_from_numpy  # the sims' shared host <-> device record helper

    body = _body_from_numpy(rec)
    volume = abs(ShellMesh(x, new.mesh.faces, "").volume)
    body.volume = volume
    body.pressure = float(rec["moles"]) * R_GAS * new.cfg.gas.temperature / volume
    body.com = wp.vec3d(*com_old)
    r = x - com_old
    inertia = np.einsum("i,ij->", m_new, r * r) * np.eye(3) - np.einsum("i,ij,ik->jk", m_new, r, r)
    body.inertia = wp.mat33d(*inertia.ravel())
    body.omega = wp.vec3d(*np.linalg.solve(inertia, np.array(rec["angular_momentum"])))
    body.volume_lambda = 0.0
    wp.copy(new.body, wp.array([body], dtype=Body, device="cpu"))

    # controls, and the outlet at the nearest new vertex (body frame = rest frame of both meshes)
    control = dict(old._control)
    outlet_rest = old.mesh.vertices[old._control["outlet_vertex"]]
    control["outlet_vertex"] = int(np.argmin(np.linalg.norm(new.mesh.vertices - outlet_rest, axis=1)))
    new._control = control
    new._control_dirty = True
    new._geo_radius = None  # geodesics from the outlet on the new mesh
    new.time, new.frames = old.time, old.frames
    new._volume_sums(new.x)
    new._upload_control()
