"""Build serialised (CDR) ROS 2 messages directly with numpy.

rclpy publishes a ``bytes`` object as-is (``publisher.publish(raw)``), so big
messages can skip the per-element Python objects. Building a 600k-point
``visualization_msgs/Marker`` from ``geometry_msgs/Point`` objects takes ~1 s;
packing the same numbers with numpy takes a few ms.

Encoding: XCDR1 (plain CDR) little-endian, as produced by rmw_fastrtps:
4-byte encapsulation header ``00 01 00 00``; every primitive aligned to its own
size (float64 to 8) relative to the first byte after that header; strings are
uint32 length (incl. NUL) + UTF-8 bytes + NUL; sequences are uint32 count +
elements. Padding bytes are written as zeros (Fast CDR leaves them
uninitialised; readers ignore them).
"""

import struct
import threading

import numpy as np

TRIANGLE_LIST = 11  # visualization_msgs/Marker.TRIANGLE_LIST

_ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
_EMPTY = np.empty(0)
_scratch = threading.local()


class CdrWriter:
    """Append-only little-endian CDR writer; ``getvalue()`` returns the message bytes."""

    def __init__(self):
        self._parts = [_ENCAPSULATION_CDR_LE]
        self._pos = 0  # offset from the end of the encapsulation header (alignment origin)
        self.padding = []  # (offset in getvalue(), length) of each alignment gap

    def _put(self, data, nbytes):
        self._parts.append(data)
        self._pos += nbytes

    def _align(self, size):
        pad = -self._pos % size
        if pad:
            self.padding.append((len(_ENCAPSULATION_CDR_LE) + self._pos, pad))
            self._put(b"\0" * pad, pad)

    def scalars(self, fmt, *values):
        """Write values of one struct type code ('?', 'B', 'i', 'I', 'f', 'd', ...)."""
        self._align(struct.calcsize(fmt))
        data = struct.pack(f"<{len(values)}{fmt}", *values)
        self._put(data, len(data))

    def string(self, s):
        data = s.encode("utf-8") + b"\0"
        self.scalars("I", len(data))
        self._put(data, len(data))

    def array(self, a, dtype):
        """Write the elements of ``a`` (any shape, C order) as a packed array of ``dtype``."""
        a = np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<"))
        if a.size:  # an empty array adds no alignment padding
            self._align(a.itemsize)
            self._put(memoryview(a).cast("B"), a.nbytes)  # no copy until getvalue()

    def sequence(self, a, dtype):
        """Write ``uint32 len(a)`` then the rows of ``a`` (e.g. (N,3) float64 = Point[])."""
        self.scalars("I", len(a))
        self.array(a, dtype)

    def header(self, sec, nanosec, frame_id):
        """std_msgs/Header."""
        self.scalars("i", sec)
        self.scalars("I", nanosec)
        self.string(frame_id)

    def getvalue(self):
        return b"".join(self._parts)


def _gather_rows(table, corners, dtype, width, offset):
    """``table[corners]`` as a (len(corners), width) array in a per-thread reusable buffer.

    Why reuse: with a fresh temporary, glibc returns it and the previous result bytes to the
    OS together, and building the next 14 MB message then costs ~8 ms of page faults.
    ``offset`` (bytes) lets points and colors share the buffer. Valid until the next call.
    """
    table = np.asarray(table, dtype=dtype).reshape(-1, width)
    if corners.size and (corners.min() < 0 or corners.max() >= len(table)):
        raise IndexError("triangle vertex index out of range")
    nbytes = offset + corners.size * table.itemsize * width
    if getattr(_scratch, "buf", None) is None or _scratch.buf.nbytes < nbytes:
        _scratch.buf = np.empty(nbytes, np.uint8)
    out = _scratch.buf[offset:nbytes].view(dtype).reshape(-1, width)
    # mode="clip" (indices checked above): the default mode="raise" buffers `out`, 2x slower.
    return np.take(table, corners, axis=0, out=out, mode="clip")


def write_marker(w, *, stamp_sec, stamp_nanosec, frame_id, ns, id, type, action=0,
                 pose=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0), scale=(1.0, 1.0, 1.0),
                 color=(1.0, 1.0, 1.0, 1.0), points=_EMPTY, colors=_EMPTY, lifetime_ns=0,
                 frame_locked=False):
    """Append one ``visualization_msgs/msg/Marker`` to the CdrWriter ``w``.

    points: (P,3) float64 metres (Point[]); colors: (P,4) float32 RGBA 0..1 or empty.
    pose: (x, y, z [m], qx, qy, qz, qw); scale: (x, y, z); color: RGBA 0..1 of the whole
    marker; lifetime_ns: 0 = forever. Texture, uv, text and mesh fields are written empty.
    """
    w.header(stamp_sec, stamp_nanosec, frame_id)
    w.string(ns)
    w.scalars("i", id, type, action)
    w.scalars("d", *pose)                        # Pose: Point xyz, Quaternion xyzw
    w.scalars("d", *scale)                       # Vector3
    w.scalars("f", *color)                       # ColorRGBA
    sec, nanosec = divmod(int(lifetime_ns), 1_000_000_000)
    w.scalars("i", sec)                          # Duration
    w.scalars("I", nanosec)
    w.scalars("?", frame_locked)
    w.sequence(np.asarray(points, np.float64).reshape(-1, 3), "f8")   # points: Point[]
    w.sequence(np.asarray(colors, np.float32).reshape(-1, 4), "f4")   # colors: ColorRGBA[]
    w.string("")                                 # texture_resource
    w.header(0, 0, "")                           # texture: CompressedImage header,
    w.string("")                                 #   format,
    w.sequence(_EMPTY, "u1")                     #   data
    w.sequence(_EMPTY, "f4")                     # uv_coordinates
    w.string("")                                 # text
    w.string("")                                 # mesh_resource
    w.string("")                                 # mesh_file: filename,
    w.sequence(_EMPTY, "u1")                     #   data
    w.scalars("?", False)                        # mesh_use_embedded_materials


def marker_array_cdr(markers):
    """CDR bytes of a ``visualization_msgs/msg/MarkerArray``: ``markers`` is a list of keyword
    dicts for ``write_marker``."""
    w = CdrWriter()
    w.scalars("I", len(markers))
    for m in markers:
        write_marker(w, **m)
    return w.getvalue()


def triangle_list_marker_cdr(*, stamp_sec, stamp_nanosec, frame_id, ns, id, vertices, triangles,
                             colors=None, **marker):
    """CDR bytes of a ``visualization_msgs/msg/Marker`` of type TRIANGLE_LIST.

    vertices:  (N,3) float, metres, in ``frame_id``.
    triangles: (F,3) int indices into ``vertices``; the marker gets F*3 points
               (one per triangle corner, as RViz expects).
    colors:    optional per-vertex (N,4) float RGBA in 0..1, expanded to one
               color per point; None -> empty ``colors`` (``color`` is used).
    marker:    the other Marker fields of ``write_marker`` (color, scale, action, pose,
               lifetime_ns, frame_locked).
    Returns bytes for ``publisher.publish()`` on a Marker publisher.
    """
    corners = np.asarray(triangles, dtype=np.intp).reshape(-1)
    points = _gather_rows(vertices, corners, np.float64, 3, 0)
    point_colors = (_EMPTY if colors is None else
                    _gather_rows(colors, corners, np.float32, 4, points.nbytes))
    w = CdrWriter()
    write_marker(w, stamp_sec=stamp_sec, stamp_nanosec=stamp_nanosec, frame_id=frame_id, ns=ns,
                 id=id, type=TRIANGLE_LIST, points=points, colors=point_colors, **marker)
    return w.getvalue()
