"""The balloon's commands, validated once for every fidelity (a rejected command changes nothing).

A simulator mixes this in and provides `_control` (a dict of the current inputs), `_set(**values)`,
`n_vertices`, `state()` and `vertices()`.
"""
from __future__ import annotations

import math

import numpy as np


class CommandError(ValueError):
    """A command value is not finite or out of its range; the state is unchanged."""


def finite(value, what: str) -> float:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise CommandError(f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(f):
        raise CommandError(f"{what} must be finite, got {f}")
    return f


def quat_rotate(q, v):
    """Rotate v by the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


class Commands:
    def inflate(self, rate: float):
        """Gas inflow in mol/s (0 stops). Negative values are refused: use the outlet to release."""
        rate = finite(rate, "inflate rate")
        if rate < 0 or rate > 100.0:
            raise CommandError(f"inflate rate must be in 0..100 mol/s, got {rate}")
        self._set(inflow=rate)

    def hold_pressure(self, excess: float | None):
        """Pressure-controlled inflation: a regulator keeps the gas `excess` Pa above ambient
        (adding or removing moles at once); None hands control back to inflate/outlet."""
        if excess is None:
            self._set(hold_pressure=None)
            return
        excess = finite(excess, "target excess pressure")
        if not 0.0 <= excess <= 1e6:
            raise CommandError(f"target excess pressure must be in 0..1e6 Pa, got {excess}")
        self._set(hold_pressure=excess)

    def open_outlet(self, fraction: float = 1.0):
        """Outlet opening as a fraction 0..1 of its area (0 closes)."""
        fraction = finite(fraction, "outlet opening")
        if not 0.0 <= fraction <= 1.0:
            raise CommandError(f"outlet opening must be in 0..1, got {fraction}")
        self._set(opening=fraction)

    def close_outlet(self):
        self._set(opening=0.0)

    def set_wind(self, wind):
        """Ambient air velocity, m/s, world frame."""
        self._set(wind=tuple(finite(c, "wind") for c in wind))

    def set_jet_direction(self, direction=None):
        """Jet direction in the body frame (unit vector), or None for the surface normal."""
        if direction is None:
            self._set(jet_direction=(0.0, 0.0, 0.0))
            return
        d = np.array([finite(c, "jet direction") for c in direction], dtype=np.float64)
        if np.linalg.norm(d) < 1e-9:
            raise CommandError("jet direction must be a non-zero vector")
        self._set(jet_direction=tuple(d / np.linalg.norm(d)))

    def set_outlet_vertex(self, index: int):
        if not 0 <= int(index) < self.n_vertices:
            raise CommandError(f"outlet vertex {index} is out of range 0..{self.n_vertices - 1}")
        self._set(outlet_vertex=int(index))

    def set_outlet_point(self, point_body, max_distance: float | None = None) -> int:
        """Snap a point given in the balloon's body frame (m, about the CoM) to the nearest vertex.
        Points farther than `max_distance` (default: a quarter of the balloon's size) are refused."""
        pt = np.array([finite(c, "outlet point") for c in point_body])
        st = self.state()
        world = st.com + quat_rotate(st.orientation, pt)
        x = self.vertices()
        d = np.linalg.norm(x - world, axis=1)
        idx = int(np.argmin(d))
        limit = max_distance if max_distance is not None else 0.25 * np.ptp(x, axis=0).max()
        if d[idx] > limit:
            raise CommandError(f"outlet point {pt.tolist()} is {d[idx]:.3f} m from the surface "
                               f"(limit {limit:.3f} m)")
        self.set_outlet_vertex(idx)
        return idx
