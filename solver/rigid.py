"""The `rigid` fidelity level: no shell, one 6-DOF rigid body whose size follows the gas.

Same gas (the very gas_step kernel of gas.py, one CPU thread), buoyancy, drag and thrust as the
shell model; the
shape is the rest mesh scaled uniformly by (V/V_rest)^(1/3), so volume, area and inertia follow
the inflation analytically. Drag is summed over the scaled mesh's faces exactly as the shell
does (projected area of each face meeting the flow, face velocity including spin), so the two
agree wherever the shell keeps its shape. Everything is NumPy on the host: a few hundred
microseconds a frame whatever the mesh size.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from . import gas
from .config import GASES, R_GAS, SimConfig
from .mesh import ShellMesh, load_mesh, lumped_masses
from .commands import CommandError, Commands, finite as _finite
from .sim import BalloonState, make_params
from .types import Body, Control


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
        self.normals_rest = self._vertex_normals(v, f)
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
        r_o = R @ (s * self.r_rest[self.outlet_vertex])
        self._o[0] = self.com + r_o
        self._o[1] = R @ self.normals_rest[self.outlet_vertex]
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
        inertia = R @ (s * s * (mass / cfg.shell.mass) * self.inertia_rest) @ R.T
        omega = np.linalg.solve(inertia, self.L)
        fd, td = self._drag(R, s, omega)
        self.torque = np.cross(r_o, self.thrust)
        self.vel = self.vel + h * (f + fd + self.thrust) / mass
        self.L = self.L + h * (self.torque + td)
        omega = np.linalg.solve(inertia, self.L)
        self.com = self.com + h * self.vel
        angle = np.linalg.norm(omega) * h
        if angle > 0:
            axis = omega / np.linalg.norm(omega)
            dq = np.concatenate([np.sin(angle / 2) * axis, [np.cos(angle / 2)]])
            self.q = _quat_mul(dq, self.q)
            self.q /= np.linalg.norm(self.q)
        # The shape follows the gas at once (no shell dynamics): V = V0.
        self.volume = self.rest_volume
        self.pressure = self.moles * rt / self.volume
        self.omega, self.inertia, self.mass = omega, inertia, mass

    def _drag(self, R, s, omega):
        """Face-by-face drag exactly as the shell's kernel does it: force and torque."""
        cd, cf = self.cfg.forces.drag_coefficient, self.cfg.forces.skin_friction
        if cd == 0 and cf == 0:
            return np.zeros(3), np.zeros(3)
        if not hasattr(self, "_face_centres"):  # body-frame face data of the rest shape, once
            v, f = self.r_rest, self.mesh.faces
            self._face_centres = (v[f[:, 0]] + v[f[:, 1]] + v[f[:, 2]]) / 3.0
            self._face_area_normals = 0.5 * np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        # Work in the body frame: rotate the flow, not the mesh.
        vel_b = R.T @ (self.vel - np.asarray(self._control["wind"]))
        omega_b = R.T @ omega
        c = self._face_centres * s
        a = self._face_area_normals * (s * s)
        vf = vel_b + np.cross(omega_b, c)
        speed = np.sqrt((vf * vf).sum(1))
        facing = (a * vf).sum(1) / np.maximum(speed, 1e-30)
        k = (0.5 * self.cfg.gas.ambient_density * cd) * np.maximum(facing, 0.0) * speed
        forces = -k[:, None] * vf
        area = np.sqrt((a * a).sum(1))
        n = a / area[:, None]
        vt = vf - (vf * n).sum(1)[:, None] * n
        forces -= ((0.5 * self.cfg.gas.ambient_density * cf) * area * np.sqrt((vt * vt).sum(1)))[:, None] * vt
        return R @ forces.sum(0), R @ np.cross(c, forces).sum(0)

    # ---- output -----------------------------------------------------------------------------
    def state(self) -> BalloonState:
        omega = getattr(self, "omega", np.zeros(3))
        rest = self.rest_volume
        return BalloonState(
            time=self.time, com=self.com.copy(), orientation=self.q.copy(), linear_velocity=self.vel.copy(),
            angular_velocity=omega.copy(), angular_momentum=self.L.copy(),
            inertia=getattr(self, "inertia", self.inertia_rest).copy(),
            mass=self.cfg.shell.mass + self.moles * self.gas_preset.molar_mass, moles=self.moles,
            volume=self.volume, rest_volume=rest, pressure=self.pressure,
            excess_pressure=self.pressure - self.cfg.gas.ambient_pressure, thrust=self.thrust.copy(),
            torque=self.torque.copy(), mass_flow=self.mass_flow, jet_speed=self.jet_speed,
            outlet_vertex=self.outlet_vertex,
            outlet_position=getattr(self, "outlet_position", self.vertices()[self.outlet_vertex]),
            outlet_normal=getattr(self, "outlet_normal", self.normals_rest[self.outlet_vertex]),
            spring_residual=0.0, volume_residual=0.0)

    def vertices(self) -> np.ndarray:
        R = _quat_matrix(self.q)
        return self.com + (self._scale() * self.r_rest) @ R.T

    def velocities(self) -> np.ndarray:
        omega = getattr(self, "omega", np.zeros(3))
        return self.vel + np.cross(omega, self.vertices() - self.com)

    def inertia_now(self) -> np.ndarray:
        return self.state().inertia
