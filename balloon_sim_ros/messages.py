"""BalloonState -> ROS messages: pure functions, no node, no solver device access.

Conventions (REP 103: SI units, z up):

* Every header stamp is the SIM time of the frame the state belongs to, in exact integer
  nanoseconds (``sim_time_ns(frames, dt)``: no float drift however long the run).
* PoseStamped ``pose``: position = centre of mass, orientation = body -> world quaternion;
  header.frame_id = the world frame (``frame_id`` parameter).
* TwistStamped ``twist``: linear = CoM velocity, angular = spin, BOTH expressed in the world
  frame (not the body frame); header.frame_id = the world frame.
* FluidPressure ``pressure``: fluid_pressure = ABSOLUTE gas pressure in Pa (not excess over
  ambient), variance 0; header.frame_id = the body frame (the gas is in the balloon).
* Float64 ``volume``: enclosed volume in m^3.
* MarkerArray ``markers`` (world frame, ns 'balloon'): id 0 outlet SPHERE, id 1 thrust ARROW
  from the outlet along the force on the balloon (length = |thrust| * thrust_scale m/N; DELETE
  while there is no thrust), id 2 CoM trail LINE_STRIP (DELETE while it has < 2 points);
  built straight to CDR bytes by ``marker_array_cdr``.
* Marker ``mesh`` (world frame, ns 'balloon_mesh', id 0): TRIANGLE_LIST, 3 points per face,
  built straight to CDR bytes by ``cdr.triangle_list_marker_cdr``.
* Clock ``/clock``: the sim time.
"""
from __future__ import annotations

from fractions import Fraction
from typing import Iterable

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Float64, Header
from visualization_msgs.msg import Marker, MarkerArray

from . import cdr

NS_PER_S = 1_000_000_000
MARKER_NS = 'balloon'
MESH_NS = 'balloon_mesh'
OUTLET_ID, THRUST_ID, TRAIL_ID = 0, 1, 2

TYPE_NAMES = {
    PoseStamped: 'geometry_msgs/msg/PoseStamped',
    TwistStamped: 'geometry_msgs/msg/TwistStamped',
    FluidPressure: 'sensor_msgs/msg/FluidPressure',
    Float64: 'std_msgs/msg/Float64',
    MarkerArray: 'visualization_msgs/msg/MarkerArray',
    Marker: 'visualization_msgs/msg/Marker',
    Clock: 'rosgraph_msgs/msg/Clock',
}


# ---- time ---------------------------------------------------------------------------------------
def ns_from_seconds(seconds: float) -> int:
    """Nearest integer nanosecond of a float number of seconds (exact: no 1e9 float product)."""
    return round(Fraction(seconds) * NS_PER_S)


def sim_time_ns(frames: int, dt: float) -> int:
    """Sim time after ``frames`` frames of ``dt`` s, nearest ns, computed without accumulation."""
    return round(frames * Fraction(dt) * NS_PER_S)


def stamp_parts(ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a sim time in ns, for a Time field or a CDR-built header."""
    if ns < 0:
        raise ValueError(f'sim time must be >= 0, got {ns} ns')
    return divmod(int(ns), NS_PER_S)


def stamp(ns: int) -> Time:
    sec, nanosec = stamp_parts(ns)
    return Time(sec=sec, nanosec=nanosec)


def stamp_ns(t: Time) -> int:
    return int(t.sec) * NS_PER_S + int(t.nanosec)


def header(ns: int, frame_id: str) -> Header:
    return Header(stamp=stamp(ns), frame_id=frame_id)


# ---- state --------------------------------------------------------------------------------------
def pose_stamped(state, ns: int, frame_id: str) -> PoseStamped:
    msg = PoseStamped(header=header(ns, frame_id))
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = (float(c) for c in state.com)
    q.x, q.y, q.z, q.w = (float(c) for c in state.orientation)
    return msg


def twist_stamped(state, ns: int, frame_id: str) -> TwistStamped:
    """linear = CoM velocity (m/s), angular = spin (rad/s), both in the world frame."""
    msg = TwistStamped(header=header(ns, frame_id))
    lin, ang = msg.twist.linear, msg.twist.angular
    lin.x, lin.y, lin.z = (float(c) for c in state.linear_velocity)
    ang.x, ang.y, ang.z = (float(c) for c in state.angular_velocity)
    return msg


def fluid_pressure(state, ns: int, frame_id: str) -> FluidPressure:
    """Absolute gas pressure (Pa); variance 0 (the solver's value is exact)."""
    return FluidPressure(header=header(ns, frame_id), fluid_pressure=float(state.pressure),
                         variance=0.0)


def volume(state) -> Float64:
    return Float64(data=float(state.volume))


def clock(ns: int) -> Clock:
    return Clock(clock=stamp(ns))


def marker_array_cdr(state, ns: int, frame_id: str, trail: Iterable = (), *,
                     thrust_scale: float = 1.0, outlet_diameter: float = 0.015) -> bytes:
    """CDR bytes of the MarkerArray (publish with ``publisher.publish(bytes)``): outlet sphere,
    thrust arrow (from the outlet, along the force on the balloon; length |thrust| *
    thrust_scale m/N) and the CoM trail (points in time order), all in the world frame.

    Built with numpy straight to bytes: from Point objects a 300-point trail cost ~1 ms to
    build and ~0.7 ms each to serialise for the topic and for the bag."""
    sec, nanosec = stamp_parts(ns)
    common = dict(stamp_sec=sec, stamp_nanosec=nanosec, frame_id=frame_id, ns=MARKER_NS)
    d = float(outlet_diameter)
    outlet_xyz = tuple(float(c) for c in state.outlet_position)
    outlet = dict(common, id=OUTLET_ID, type=Marker.SPHERE, pose=outlet_xyz + (0.0, 0.0, 0.0, 1.0),
                  scale=(d, d, d), color=(1.0, 0.85, 0.1, 1.0))

    arrow = dict(common, id=THRUST_ID, type=Marker.ARROW, color=(1.0, 0.2, 0.1, 1.0),
                 scale=(0.0, 0.0, 0.0))
    thrust = np.asarray(state.thrust, dtype=np.float64)
    length = float(np.linalg.norm(thrust)) * thrust_scale
    if length > 1e-6 and np.all(np.isfinite(thrust)):
        start = np.asarray(outlet_xyz)
        arrow['points'] = np.stack([start, start + thrust * thrust_scale])
        shaft = min(0.01, 0.1 * length)
        arrow['scale'] = (shaft, 2.0 * shaft, min(0.03, 0.3 * length))
    else:
        arrow['action'] = Marker.DELETE

    line = dict(common, id=TRAIL_ID, type=Marker.LINE_STRIP, color=(0.2, 0.9, 0.3, 1.0),
                scale=(0.0, 0.0, 0.0))
    points = np.array(list(trail), dtype=np.float64).reshape(-1, 3)
    if len(points) >= 2:
        line['points'] = points
        line['scale'] = (0.005, 0.0, 0.0)
    else:
        line['action'] = Marker.DELETE
    return cdr.marker_array_cdr([outlet, arrow, line])


# ---- mesh ---------------------------------------------------------------------------------------
def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Barycentric area per vertex (a third of each incident triangle), m^2."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    out = np.zeros(len(v))
    np.add.at(out, f.reshape(-1), np.repeat(area / 3.0, 3))
    return out


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (outward for a CCW-from-outside mesh)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0, length, 1.0)


def stretch_colors(vertices, faces, rest_areas, stretch_max: float = 6.0,
                   alpha: float = 0.85) -> np.ndarray:
    """(N,4) RGBA: areal stretch A/A_rest of the rubber, blue (1x) - white - red (stretch_max)."""
    s = vertex_areas(vertices, faces) / np.maximum(rest_areas, 1e-30)
    t = np.clip((s - 1.0) / max(stretch_max - 1.0, 1e-9), 0.0, 1.0)[:, None]
    blue, white, red = np.array([0.2, 0.4, 1.0]), np.array([1.0, 1.0, 1.0]), np.array([1.0, 0.15, 0.1])
    rgb = np.where(t < 0.5, blue + (white - blue) * (2 * t), white + (red - white) * (2 * t - 1))
    return np.hstack([rgb, np.full((len(rgb), 1), alpha)]).astype(np.float32)


def normal_colors(vertices, faces, alpha: float = 0.85) -> np.ndarray:
    """(N,4) RGBA = ((n + 1) / 2, alpha) of the vertex normals."""
    rgb = 0.5 * (vertex_normals(vertices, faces) + 1.0)
    return np.hstack([rgb, np.full((len(rgb), 1), alpha)]).astype(np.float32)


def mesh_marker_cdr(vertices, faces, ns: int, frame_id: str, colors=None) -> bytes:
    """CDR bytes of the TRIANGLE_LIST Marker (publish with ``publisher.publish(bytes)``)."""
    sec, nanosec = stamp_parts(ns)
    return cdr.triangle_list_marker_cdr(stamp_sec=sec, stamp_nanosec=nanosec, frame_id=frame_id,
                                    ns=MESH_NS, id=0, vertices=vertices, triangles=faces,
                                    colors=colors, color=(0.95, 0.35, 0.35, 0.85))


def quat_rotate(q, v) -> np.ndarray:
    """Rotate v by the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = (float(c) for c in q)
    u = np.array([x, y, z])
    v = np.asarray(v, dtype=np.float64)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def quat_rotate_inverse(q, v) -> np.ndarray:
    x, y, z, w = (float(c) for c in q)
    return quat_rotate((-x, -y, -z, w), v)


def world_to_body(state, point_world) -> np.ndarray:
    """A world-frame point -> the balloon's body frame (origin at the CoM)."""
    return quat_rotate_inverse(state.orientation, np.asarray(point_world, np.float64) - state.com)
