"""A straightforward vectorised NumPy implementation of the same PBD step, on the host CPU.

What it does per substep h (the solver's model without gas flow, drag, buoyancy or rotation):
  v += h g;  p = x + h v
  repeat `iterations` times (Jacobi, like solver.method = "jacobi"):
    springs (structural + bending, same topology, rest lengths and XPBD compliances):
      C = |p_a - p_b| - L0,  dlam = (-C - alpha~ lam) / (w_a + w_b + alpha~) * relaxation / max(deg)
      both ends move by w dlam n, accumulated with np.add.at, applied together
    volume (one global XPBD constraint, compliance 0): grad_i V by np.add.at over triangles,
      dlam = -(V - V0) / sum w |grad V|^2, p += w dlam grad V
  v = (p - x) / h;  x = p
Used for (1) a CPU speed ratio against the Warp solver on the same mesh and settings, and
(2) a cross-check of the solver's free fall: the corrections are momentum conserving, so both
centres of mass must follow the symplectic-Euler free fall z = -1/2 g t (t + h) (= 1/2 g t^2 to
first order in h).
"""
from __future__ import annotations

import numpy as np

from solver.mesh import build_topology, lumped_masses


class NumpyBalloon:
    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, shell_mass: float = 0.003,
                 gas_mass: float = 0.0, gravity=(0.0, 0.0, -9.80665), dt: float = 1 / 60, substeps: int = 1,
                 iterations: int = 10, structural_compliance: float = 1e-4, bending_compliance: float = 1e-2,
                 relaxation: float = 1.5, topology=None, dtype=np.float64):
        self.dtype = dtype
        self.x = np.array(vertices, dtype=dtype)
        self.v = np.zeros_like(self.x)
        self.faces = np.asarray(faces, dtype=np.int64)
        topo = topology or build_topology(faces, len(vertices))
        self.a = topo.springs[:, 0].astype(np.int64)
        self.b = topo.springs[:, 1].astype(np.int64)
        self.rest = np.linalg.norm(vertices[self.a] - vertices[self.b], axis=1).astype(dtype)
        self.alpha = np.where(np.arange(len(self.a)) < topo.n_structural, structural_compliance,
                              bending_compliance).astype(dtype)
        self.scale = (relaxation * topo.jacobi_scale).astype(dtype)
        mass = lumped_masses(vertices, faces, shell_mass) * (1.0 + gas_mass / shell_mass)
        self.mass = mass.astype(dtype)
        self.w = (1.0 / mass).astype(dtype)
        self.g = np.asarray(gravity, dtype=dtype)
        self.dt, self.substeps, self.iterations = dt, substeps, iterations
        self.rest_volume = self.volume(self.x)
        self.time = 0.0

    def volume(self, p):
        f = self.faces
        return float(np.einsum("ij,ij->i", p[f[:, 0]], np.cross(p[f[:, 1]], p[f[:, 2]])).sum() / 6.0)

    def com(self) -> np.ndarray:
        return (self.mass[:, None] * self.x).sum(0) / self.mass.sum()

    def step(self):
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            self._substep(h)
        self.time += self.dt

    def _substep(self, h):
        a, b, w, f = self.a, self.b, self.w, self.faces
        self.v += h * self.g
        p = self.x + h * self.v
        lam = np.zeros_like(self.rest)
        alpha_t = self.alpha / (h * h)
        wa, wb = w[a], w[b]
        denom = wa + wb + alpha_t
        for _ in range(self.iterations):
            d = p[a] - p[b]
            length = np.linalg.norm(d, axis=1)
            c = length - self.rest
            dlam = (-c - alpha_t * lam) / denom * self.scale
            lam += dlam
            n = d / np.maximum(length, 1e-12)[:, None]
            dp = np.zeros_like(p)
            np.add.at(dp, a, (wa * dlam)[:, None] * n)
            np.add.at(dp, b, -(wb * dlam)[:, None] * n)
            p += dp
            # volume
            grad = np.zeros_like(p)
            p0, p1, p2 = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
            np.add.at(grad, f[:, 0], np.cross(p1, p2))
            np.add.at(grad, f[:, 1], np.cross(p2, p0))
            np.add.at(grad, f[:, 2], np.cross(p0, p1))
            grad /= 6.0
            vol = float(np.einsum("ij,ij->", p, grad)) / 3.0
            s = float((w * np.einsum("ij,ij->i", grad, grad)).sum())
            if s > 0:
                p += (-(vol - self.rest_volume) / s) * w[:, None] * grad
        self.v = (p - self.x) / h
        self.x = p
