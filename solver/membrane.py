"""Rubber membrane: incompressible thin-sheet neo-Hookean / Mooney-Rivlin triangles (selectable
instead of the paper's structural springs), as exact elastic forces -dE/dx.

Per unit rest volume W = c1 (I1 - 3) + c2 (I2 - 3), mu = 2 c1, alpha = c2 / c1, with the sheet's
thickness stretch l3 = 1 / (l1 l2) (incompressible). Over a triangle of rest area A0 and
thickness H0 the energy splits into squares of four constraints, E = sum_k C_k^2 / (2 a_k):
    I1 = |F|^2 + (A0/A)^2         -> C_D = |F|_F,      C_J = A0 / A,          a = 1 / (2 c1 A0 H0)
    I2 = (A/A0)^2 + |F|^2 (A0/A)^2 -> C_A = A / A0,     C_B = |F| A0 / A,      a = 1 / (2 c2 A0 H0)
(F = Ds Dm^-1 is the 3x2 deformation gradient; A the current area). Projecting these "pull to
zero" constraints one by one (XPBD) collapses each triangle in turn when they are stiff, so the
membrane enters as forces instead: each vertex gathers -dE/dx over its own triangles (no
atomics), and the guards raise the substeps where the explicit step would be too large.
The gas then acts as a pressure force (P - P_atm) grad V on the vertices and the balloon finds
its own equilibrium: an inflated sphere follows dP = (2 mu H0 / R0)(1/l - 1/l^7)(1 + alpha l^2).
"""
from __future__ import annotations

import numpy as np
import warp as wp

from .types import Body, Params

# forward only: nothing differentiates through the solver (halves the kernels' compile time)
wp.set_module_options({"enable_backward": False})


def rest_frames(vertices: np.ndarray, faces: np.ndarray):
    """Dm^-1 (2x2, in each triangle's own rest frame) and rest area A0 (m^2) per face."""
    x0, x1, x2 = (vertices[faces[:, k]] for k in range(3))
    e1, e2 = x1 - x0, x2 - x0
    l1 = np.linalg.norm(e1, axis=1)
    u = e1 / l1[:, None]
    n = np.cross(e1, e2)
    area2 = np.linalg.norm(n, axis=1)
    v = np.cross(n / area2[:, None], u)
    dm = np.empty((len(faces), 2, 2))
    dm[:, 0, 0], dm[:, 1, 0] = l1, 0.0
    dm[:, 0, 1], dm[:, 1, 1] = np.einsum("ij,ij->i", e2, u), np.einsum("ij,ij->i", e2, v)
    return np.linalg.inv(dm), 0.5 * area2


@wp.func
def corner_force(params: Params, xi: wp.vec3, xj: wp.vec3, xk: wp.vec3, dm_inv: wp.mat22, area0: float):
    """-dE/dx_i of one triangle (i, j, k) on its corner i, N. E = A0 H0 W, W as in the module doc."""
    e1 = xj - xi
    e2 = xk - xi
    f0 = e1 * dm_inv[0, 0] + e2 * dm_inv[1, 0]
    f1 = e1 * dm_inv[0, 1] + e2 * dm_inv[1, 1]
    fn = wp.sqrt(wp.dot(f0, f0) + wp.dot(f1, f1))
    u = wp.cross(e1, e2)
    area = 0.5 * wp.length(u)
    force = wp.vec3(0.0)
    if area > 1.0e-20 and fn > 1.0e-12:
        nrm = u / (2.0 * area)
        da1 = 0.5 * wp.cross(e2, nrm)  # dA/de1
        da2 = 0.5 * wp.cross(nrm, e1)  # dA/de2
        df1 = (f0 * dm_inv[0, 0] + f1 * dm_inv[0, 1]) / fn  # d|F|/de1
        df2 = (f0 * dm_inv[1, 0] + f1 * dm_inv[1, 1]) / fn
        r = area0 / area
        c1 = params.membrane_c1
        c2 = params.membrane_c2
        # dW/dA and dW/d|F| of W = c1 (|F|^2 + r^2) + c2 ((A/A0)^2 + |F|^2 r^2)
        dw_df = 2.0 * c1 * fn + 2.0 * c2 * fn * r * r
        dw_da = -2.0 * c1 * r * r / area + 2.0 * c2 * (area / (area0 * area0)) - 2.0 * c2 * fn * fn * r * r / area
        g1 = dw_df * df1 + dw_da * da1
        g2 = dw_df * df2 + dw_da * da2
        force = (area0 * params.membrane_thickness) * (g1 + g2)  # -dE/dx_i = +dE/de1 + dE/de2
    return force
