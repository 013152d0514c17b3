"""The `rigid` fidelity level: no shell, one 6-DOF rigid body whose size follows the gas.

Same gas (the very gas_step kernel of gas.py, one CPU thread), buoyancy, drag and thrust as the
shell model; the shape is the rest mesh scaled uniformly by (V/V_rest)^(1/3), so volume, area and
inertia follow the inflation analytically. Drag is summed face by face on the scaled, rotated mesh
as the shell does it (projected area of each face meeting the flow, skin friction, face velocity
including spin), so the two agree wherever the shell keeps its shape; a mesh of more than
DRAG_PATCHES faces sums it over that many patches of faces instead (drag_patches: the drag of a
translating balloon within ~3e-4 of the face sum's, the spin's skin-friction damping ~1% low,
an end-on sausage 4-7% low). NumPy on the host, and nothing in a step is per vertex: 0.11 ms a
frame at 642 vertices, 0.15 ms at 2562 and 0.14 ms at 10242 (1 substep, a 2-core host; 0.37,
1.0 and 4.5 ms summing every face), after ~0.1 s at start to build 10242 vertices' patches.
"""
from __future__ import annotations

import math

import numpy as np
import warp as wp
from scipy.spatial import cKDTree
from scipy.special import ndtr

from . import gas
from .config import GASES, R_GAS, SimConfig
from .mesh import ShellMesh, load_mesh, lumped_masses
from .commands import CommandError, Commands, finite as _finite
from .sim import BalloonState, make_params
from .types import Body, Control

# Meshes with more faces than this sum their drag over at most this many patches of faces
# (drag_patches): _drag's cost grows with its terms (~45 us a substep for 1280 faces, ~65 us for
# 1280 patches), and 1280 keeps icosphere:3 (642 vertices) face by face, exactly, while patches
# on the fine meshes stay within ~3e-4 of the face sum's drag without spin, ~2e-3 with fast spin
# (the friction torque of pure spin ~1% low: |v_t| v_t is quadratic over a patch), and an end-on
# slender body's 4-7% (test_solver_rigid).
DRAG_PATCHES = 1280


def _quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def _quat_matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _skew(w):
    """The matrix of w x ."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _sum_by(label, rows, n=0):
    """Each of `rows` (d, F) summed by label: (d, max(n, max label + 1))."""
    return np.array([np.bincount(label, row, n) for row in rows])


_PAIRS = np.triu_indices(6)  # the 21 (i <= j) entries of a symmetric 6x6 matrix
_INV_SQRT_2PI = 0.3989422804014327


def drag_patches(centres, area_vectors, k, iterations=10, seed=0):
    """The drag sum's terms for faces with these centres c and area vectors a (F, 3), as columns
    (centres (3, n), g = (a, c x a) (6, n), areas (n,), spread (21, n)): the faces themselves
    (spread None) if there are at most k, else n <= k patches of faces, with the sums of their g
    and areas, the area-weighted mean of their c, and the scatter of a.v over their faces.

    Patches are area-weighted k-means clusters of (c / l, 8 n), l the side of a patch of mean
    area: faces near in place and in direction (~7 degrees count as l), so a patch is a near-flat
    piece and the two sides of a thin part never share one. Deterministic (seeded).

    A face meets the flow by a.v = g.u, u = (v, omega): linear, so a patch's sum of g gives its
    faces' total a.v exactly, and `spread` (the area-weighted covariance of g / |a|, its 21
    i <= j entries with the off-diagonal ones doubled: u^T C u = spread . u_i u_j) their scatter
    about that. _drag takes a patch's sum of max(a.v, 0) as if a.v / |a| were normal with that
    mean and scatter: exact for a patch wholly facing the flow or wholly behind it (or flat);
    approximated across the silhouette, where the true scatter is not normal (the end-on
    sausage's cylinder faces zig-zag about the grazing flow: 4% less drag than the face sum).
    Also approximated: the force and its arm use the patch's centre and the velocity there (with
    spin, ~pi/k of the spin's share of the drag), and skin friction's v_t the patch's normal (pure
    spin: |v_t| v_t is quadratic over a patch, so its friction torque comes out ~4 pi/k, ~1%, low)."""
    c, a = np.ascontiguousarray(centres.T), np.ascontiguousarray(area_vectors.T)
    area = np.sqrt((a * a).sum(0))
    g = np.vstack([a, np.cross(c, a, axis=0)])
    if len(area) <= k:
        return c, g, area, None
    safe = np.maximum(area, 1e-300)  # (a degenerate face: no direction, no scatter)
    x = np.vstack([c / np.sqrt(area.sum() / k), 8.0 * a / safe])
    rng = np.random.default_rng(seed)
    fit = rng.permutation(len(area))[:32 * k]  # enough faces to place the clusters; all are labelled
    xf, wf = x[:, fit], area[fit]
    k = min(k, int(np.count_nonzero(wf)))  # (seeds among the faces that have an area)
    means = xf[:, rng.choice(len(wf), k, replace=False, p=wf / wf.sum())]
    for _ in range(iterations):  # Lloyd's
        label = cKDTree(means.T).query(xf.T)[1]
        w = np.bincount(label, wf, len(means.T))
        means = (_sum_by(label, wf * xf, len(w)) / np.maximum(w, 1e-300))[:, w > 0]
    label = np.unique(cKDTree(means.T).query(x.T)[1], return_inverse=True)[1]  # no empty patches
    area_p = np.bincount(label, area)
    g_p = _sum_by(label, g)
    h = g / np.sqrt(safe)  # h_i h_j = g_i g_j / |a|
    i, j = _PAIRS
    mean = g_p / area_p
    spread = _sum_by(label, (h[p] * h[q] for p, q in zip(i, j))) / area_p - mean[i] * mean[j]
    spread[i != j] *= 2.0
    return _sum_by(label, area * c) / area_p, g_p, area_p, spread


class RigidBalloon(Commands):
    """Drop-in for BalloonSim (same commands, state and vertices) at the `rigid` fidelity."""

    fidelity = "rigid"

    def __init__(self, cfg: SimConfig, mesh: ShellMesh | None = None):
        cfg.validate()
        self.cfg = cfg
        self.device = "cpu"
        self.mesh = mesh or load_mesh(cfg.mesh.path, cfg.mesh.size, cfg.mesh.fill_holes)
        v, f = self.mesh.vertices, self.mesh.faces
        self.n_vertices, self.n_faces = len(v), len(f)
        self.mass_rest = lumped_masses(v, f, cfg.shell.mass)
        self.rest_volume0 = self.mesh.volume
        self.com_rest = (self.mass_rest[:, None] * v).sum(0) / self.mass_rest.sum()
        self.r_rest = v - self.com_rest
        r = self.r_rest
        m = self.mass_rest
        self.inertia_rest = np.einsum("i,ij->", m, r * r) * np.eye(3) - np.einsum("i,ij,ik->jk", m, r, r)
        self._inertia_rest_inv = np.linalg.inv(self.inertia_rest)
        self.normals_rest = self._vertex_normals(v, f)
        # The drag's terms in the body frame of the rest shape (CoM-relative), as columns: centres
        # with a row of ones (one product gives the face velocities, one the force and torque),
        # (a, c x a) (one product gives a.v), unit normals, areas. Faces, or patches of them.
        c, self._drag_g, self._drag_area, self._drag_spread = drag_patches(
            (r[f[:, 0]] + r[f[:, 1]] + r[f[:, 2]]) / 3.0,
            0.5 * np.cross(r[f[:, 1]] - r[f[:, 0]], r[f[:, 2]] - r[f[:, 0]]), DRAG_PATCHES)
        self.n_drag_terms = len(self._drag_area)
        self._drag_c1 = np.vstack([c, np.ones(self.n_drag_terms)])
        a = self._drag_g[:3]
        self._drag_n = a / np.maximum(np.sqrt((a * a).sum(0)), 1e-300)
        self.gas_preset = GASES[cfg.gas.species]
        wp.init()
        self.params = make_params(cfg, self.rest_volume0, 0)
        # One-element CPU arrays for the shared gas kernel; .numpy() views them without copies.
        self._body = wp.zeros(1, dtype=Body, device="cpu")
        self._control_array = wp.zeros(1, dtype=Control, device="cpu")
        self._outlet = wp.zeros(2, dtype=wp.vec3d, device="cpu")
        self._weights = wp.zeros(1, dtype=wp.float64, device="cpu")
        self._b, self._c, self._o = self._body.numpy(), self._control_array.numpy(), self._outlet.numpy()
        self.rejections, self.last_rejection = 0, ""
        self.substeps_used = cfg.solver.substeps
        self.reset()

    @staticmethod
    def _vertex_normals(v, f):
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        n = np.zeros_like(v)
        for k in range(3):
            np.add.at(n, f[:, k], fn)
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    # ---- state ------------------------------------------------------------------------------
    def reset(self):
        cfg = self.cfg
        rt = R_GAS * cfg.gas.temperature
        self.time = 0.0
        self.moles = (cfg.gas.ambient_pressure + cfg.gas.initial_excess_pressure) * self.rest_volume0 / rt
        self.volume = self.rest_volume0
        self.rest_volume = self._rest_volume(self.moles)
        self.volume = self.rest_volume
        self.pressure = self.moles * rt / self.volume
        self.com = self.com_rest.copy()
        self.vel = np.zeros(3)
        self.q = np.array([0.0, 0.0, 0.0, 1.0])
        self.L = np.zeros(3)
        self.thrust = np.zeros(3)
        self.torque = np.zeros(3)
        self.mass_flow = 0.0
        self.jet_speed = 0.0
        self.omega = np.zeros(3)
        self.inertia = self.inertia_rest.copy()
        for stale in ("outlet_position", "outlet_normal"):  # the last step's; state() derives them until the next
            self.__dict__.pop(stale, None)
        idx = cfg.outlet.vertex
        self._control = {"inflow": 0.0, "opening": 0.0, "wind": tuple(cfg.forces.wind), "hold_pressure": None,
                         "jet_direction": (0.0, 0.0, 0.0),
                         "outlet_vertex": int(np.argmin(self.mesh.vertices[:, 2])) if idx < 0 else idx}

    @property
    def outlet_vertex(self) -> int:
        return self._control["outlet_vertex"]

    def _rest_volume(self, n):
        g = self.cfg.gas
        if not g.rest_volume_follows_gas:
            return self.rest_volume0
        return max(self.rest_volume0, n * R_GAS * g.temperature / (g.ambient_pressure + g.excess_pressure))

    # ---- commands: validated in commands.Commands --------------------------------------------
    def _set(self, **values):
        self._control.update(values)

    # ---- stepping ---------------------------------------------------------------------------
    def step(self, dt=None):
        dt = self.cfg.solver.dt if dt is None else _finite(dt, "dt")
        if not dt > 0:
            raise CommandError(f"dt must be > 0, got {dt}")
        h = dt / self.cfg.solver.substeps
        for _ in range(self.cfg.solver.substeps):
            self._substep(h)
        self.time += dt

    def _scale(self):
        return (self.volume / self.rest_volume0) ** (1.0 / 3.0)

    def _substep(self, h):
        cfg, pre = self.cfg, self.gas_preset
        rt = R_GAS * cfg.gas.temperature
        s = self._scale()
        R = _quat_matrix(self.q)
        # Outlet frame on the scaled, rotated rest shape.
        r_o, self._o[1] = self._outlet_frame(R, s)
        self._o[0] = self.com + r_o
        # Gas: the shell model's own gas_step kernel (moles in/out, V0, thrust vector).
        b, c = self._b[0], self._c[0]
        b["moles"], b["volume"], b["pressure"] = self.moles, self.volume, self.pressure
        b["orientation"], b["com"] = self.q, self.com
        ctl = self._control
        c["inflow"], c["opening"], c["jet_direction"] = ctl["inflow"], ctl["opening"], ctl["jet_direction"]
        c["hold_pressure"] = int(ctl["hold_pressure"] is not None)
        c["target_excess_pressure"] = ctl["hold_pressure"] or 0.0
        wp.launch(gas.gas_step, 1, device="cpu",
                  inputs=[self.params, h, self._control_array, self._outlet, self._body, self._weights])
        n = float(b["moles"])
        self.mass_flow, self.jet_speed = float(b["mass_flow"]), float(b["jet_speed"])
        self.thrust = np.array(b["thrust"])
        self.outlet_position = np.array(b["outlet_position"])
        self.outlet_normal = np.array(b["outlet_normal"])
        self.moles = n
        self.rest_volume = float(b["rest_volume"])
        mass = cfg.shell.mass + n * pre.molar_mass

        # Forces and torques about the CoM.
        g = np.array(cfg.forces.gravity)
        f = mass * g
        if cfg.forces.buoyancy:
            f -= cfg.gas.ambient_density * self.volume * g
        k = s * s * (mass / cfg.shell.mass)  # inertia = R (k I_rest) R^T
        inv_inertia = R @ ((1.0 / k) * self._inertia_rest_inv) @ R.T
        omega = inv_inertia @ self.L
        fd, td = self._drag(R, s, omega)
        self.torque = _skew(r_o) @ self.thrust  # r_o x thrust (np.cross costs ~10 us on 3-vectors)
        self.vel = self.vel + h * (f + fd + self.thrust) / mass
        self.L = self.L + h * (self.torque + td)
        omega = inv_inertia @ self.L
        self.com = self.com + h * self.vel
        rate = math.sqrt(omega @ omega)
        if rate * h > 0:
            half = 0.5 * rate * h
            dq = np.append((math.sin(half) / rate) * omega, math.cos(half))
            self.q = _quat_mul(dq, self.q)
            self.q /= math.sqrt(self.q @ self.q)
        # The shape follows the gas at once (no shell dynamics): V = V0.
        self.volume = self.rest_volume
        self.pressure = self.moles * rt / self.volume
        self.omega, self.mass = omega, mass
        self.inertia = R @ (k * self.inertia_rest) @ R.T

    def _outlet_frame(self, R, s):
        """The outlet's offset from the CoM and its normal on the scaled, rotated rest shape."""
        i = self.outlet_vertex
        return R @ (s * self.r_rest[i]), R @ self.normals_rest[i]

    def _drag(self, R, s, omega):
        """Drag face by face (patch by patch on a fine mesh, drag_patches) as the shell's kernel
        does it, on the rest shape scaled by s and rotated by R: force and torque about the CoM."""
        cd, cf = self.cfg.forces.drag_coefficient, self.cfg.forces.skin_friction
        if cd == 0 and cf == 0:
            return np.zeros(3), np.zeros(3)
        rho = self.cfg.gas.ambient_density
        # Body frame at rest size: rotate the flow, not the faces; centres scale by s, areas by s^2.
        vb = R.T @ (self.vel - np.asarray(self._control["wind"]))
        u = np.append(vb, s * (R.T @ omega))
        vf = np.hstack([_skew(u[3:]), vb[:, None]]) @ self._drag_c1  # v + omega x c
        # Pressure, on faces meeting the flow: 0.5 rho Cd max(a.v^, 0) |v| v = 0.5 rho Cd max(a.v, 0) v.
        av = u @ self._drag_g  # a.v = a.v_com + (c x a).omega
        w = np.maximum(av, 0.0)
        if self._drag_spread is not None:  # patches: E max(X, 0) over their faces, X ~ normal(av, sd)
            sd = self._drag_area * np.sqrt(np.maximum((u[_PAIRS[0]] * u[_PAIRS[1]]) @ self._drag_spread, 0.0))
            # |mean| >= 8 sd: E max(X, 0) = max(mean, 0) to ~1e-15 under the normal model
            near = np.flatnonzero(np.abs(av) < 8.0 * sd)
            z = av[near] / sd[near]
            w[near] = av[near] * ndtr(z) + sd[near] * (_INV_SQRT_2PI * np.exp(-0.5 * z * z))
        w *= 0.5 * rho * cd
        # Skin friction: 0.5 rho Cf area |v_t| v_t, v_t = v - (v.n) n.
        n = self._drag_n
        vn = np.einsum("ij,ij->j", n, vf)
        vt = np.sqrt(np.maximum(np.einsum("ij,ij->j", vf, vf) - vn * vn, 0.0))
        kf = (0.5 * rho * cf) * self._drag_area * vt
        forces = n * (kf * vn) - vf * (w + kf)  # per face, at rest size (x s^2)
        # Rows 0-2 of sum(c1 f^T) are sum(c f^T), whose antisymmetric part is sum(c x f); row 3 is sum(f).
        m = self._drag_c1 @ forces.T
        torque = np.array([m[1, 2] - m[2, 1], m[2, 0] - m[0, 2], m[0, 1] - m[1, 0]])
        return R @ ((s * s) * m[3]), R @ ((s * s * s) * torque)

    # ---- output -----------------------------------------------------------------------------
    def state(self) -> BalloonState:
        omega = self.omega
        rest = self.rest_volume
        if hasattr(self, "outlet_position"):  # as the last substep's gas step left them
            position, normal = self.outlet_position, self.outlet_normal
        else:
            r_o, normal = self._outlet_frame(_quat_matrix(self.q), self._scale())
            position = self.com + r_o
        return BalloonState(
            time=self.time, com=self.com.copy(), orientation=self.q.copy(), linear_velocity=self.vel.copy(),
            angular_velocity=omega.copy(), angular_momentum=self.L.copy(),
            inertia=self.inertia.copy(),
            mass=self.cfg.shell.mass + self.moles * self.gas_preset.molar_mass, moles=self.moles,
            volume=self.volume, rest_volume=rest, pressure=self.pressure,
            excess_pressure=self.pressure - self.cfg.gas.ambient_pressure, thrust=self.thrust.copy(),
            torque=self.torque.copy(), mass_flow=self.mass_flow, jet_speed=self.jet_speed,
            outlet_vertex=self.outlet_vertex, outlet_position=position, outlet_normal=normal,
            spring_residual=0.0, volume_residual=0.0)

    def vertices(self) -> np.ndarray:
        return self.r_rest @ (self._scale() * _quat_matrix(self.q).T) + self.com

    def velocities(self) -> np.ndarray:
        return self.r_rest @ (self._scale() * _skew(self.omega) @ _quat_matrix(self.q)).T + self.vel

    def inertia_now(self) -> np.ndarray:
        return self.state().inertia
