"""balloon_sim_ros.cdr must match rclpy's own serialiser byte for byte."""

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", "43")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from geometry_msgs.msg import Point  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from std_msgs.msg import ColorRGBA  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from balloon_sim_ros import cdr  # noqa: E402
from balloon_sim_ros.cdr import CdrWriter, triangle_list_marker_cdr  # noqa: E402


def _mesh(n_vertices=7, n_triangles=5, seed=0):
    rng = np.random.default_rng(seed)
    vertices = rng.normal(size=(n_vertices, 3)) * 10.0
    triangles = rng.integers(0, n_vertices, size=(n_triangles, 3))
    colors = rng.uniform(size=(n_vertices, 4))
    return vertices, triangles, colors


def _reference(kw):
    """The same Marker built the slow way, with message objects."""
    m = Marker()
    m.header.stamp.sec, m.header.stamp.nanosec = kw["stamp_sec"], kw["stamp_nanosec"]
    m.header.frame_id, m.ns, m.id = kw["frame_id"], kw["ns"], kw["id"]
    m.type, m.action = Marker.TRIANGLE_LIST, kw.get("action", 0)
    x, y, z, qx, qy, qz, qw = kw.get("pose", (0, 0, 0, 0, 0, 0, 1))
    m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), float(z)
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = float(qx), float(qy), float(qz), float(qw)
    m.scale.x, m.scale.y, m.scale.z = map(float, kw.get("scale", (1, 1, 1)))
    m.color.r, m.color.g, m.color.b, m.color.a = map(float, kw.get("color", (1, 1, 1, 1)))
    m.lifetime.sec, m.lifetime.nanosec = divmod(kw.get("lifetime_ns", 0), 1_000_000_000)
    m.frame_locked = kw.get("frame_locked", False)
    corners = np.asarray(kw["triangles"]).reshape(-1)
    v = np.asarray(kw["vertices"], dtype=np.float64)
    m.points = [Point(x=float(v[i, 0]), y=float(v[i, 1]), z=float(v[i, 2])) for i in corners]
    if kw.get("colors") is not None:
        c = np.asarray(kw["colors"], dtype=np.float32)
        m.colors = [ColorRGBA(r=float(c[i, 0]), g=float(c[i, 1]), b=float(c[i, 2]), a=float(c[i, 3]))
                    for i in corners]
    return m


def _case(name):
    vertices, triangles, colors = _mesh()
    base = dict(stamp_sec=12, stamp_nanosec=345_678_901, frame_id="map", ns="balloon", id=0,
                vertices=vertices, triangles=triangles)
    return {
        "no_colors": base,
        "colors": {**base, "colors": colors},
        # String lengths (incl. NUL) 1..7 so every padding amount before the next field occurs.
        "odd_strings": {**base, "frame_id": "w", "ns": "abcdef", "id": -3, "colors": colors},
        "empty_strings": {**base, "frame_id": "", "ns": ""},
        "long_strings": {**base, "frame_id": "balloon/envelope_link", "ns": "ns_" * 11},
        "empty_mesh": {**base, "vertices": np.zeros((0, 3)), "triangles": np.zeros((0, 3), int),
                       "colors": np.zeros((0, 4))},
        "all_fields": {**base, "colors": colors, "ns": "xyz", "id": 2**31 - 1, "action": 2,
                       "pose": (1.5, -2.0, 3.25, 0.0, 0.0, 0.70710678, 0.70710678),
                       "scale": (0.5, 2.0, 3.0), "color": (0.1, 0.2, 0.3, 0.4),
                       "lifetime_ns": 2_500_000_001, "frame_locked": True,
                       "stamp_sec": -1, "stamp_nanosec": 2**32 - 1},
        # Non-default input dtypes must be converted, not reinterpreted.
        "float32_int32_inputs": {**base, "vertices": vertices.astype(np.float32),
                                 "triangles": triangles.astype(np.int32),
                                 "colors": colors.astype(np.float32)},
    }[name]


CASES = ["no_colors", "colors", "odd_strings", "empty_strings", "long_strings", "empty_mesh",
         "all_fields", "float32_int32_inputs"]


@pytest.fixture
def writers(monkeypatch):
    """CdrWriters created inside the code under test, to read their padding offsets."""
    made = []

    class RecordingWriter(cdr.CdrWriter):
        def __init__(self):
            super().__init__()
            made.append(self)

    monkeypatch.setattr(cdr, "CdrWriter", RecordingWriter)
    return made


@pytest.mark.parametrize("name", CASES)
def test_bytes_identical_to_rclpy(name, writers):
    kw = _case(name)
    ours = triangle_list_marker_cdr(**kw)
    ref = bytearray(serialize_message(_reference(kw)))
    # Fast CDR leaves alignment gaps uninitialised; ours are zeros. Zero the same gaps in
    # rclpy's bytes. Every other byte must match, so a misplaced gap still fails.
    (w,) = writers
    assert sum(n for _, n in w.padding) < 64
    for offset, n in w.padding:
        ref[offset:offset + n] = bytes(n)
    assert ours == bytes(ref)


@pytest.mark.parametrize("name", CASES)
def test_deserialised_values(name):
    kw = _case(name)
    m = deserialize_message(triangle_list_marker_cdr(**kw), Marker)
    corners = np.asarray(kw["triangles"]).reshape(-1)
    expected_points = np.asarray(kw["vertices"], dtype=np.float64)[corners]
    points = np.array([[p.x, p.y, p.z] for p in m.points]).reshape(-1, 3)
    np.testing.assert_array_equal(points, expected_points)
    colors = np.array([[c.r, c.g, c.b, c.a] for c in m.colors], dtype=np.float32).reshape(-1, 4)
    if kw.get("colors") is None:
        assert len(m.colors) == 0
    else:
        np.testing.assert_array_equal(colors, np.asarray(kw["colors"], dtype=np.float32)[corners])
    assert m.type == Marker.TRIANGLE_LIST
    assert (m.header.frame_id, m.ns, m.id) == (kw["frame_id"], kw["ns"], kw["id"])
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (kw["stamp_sec"], kw["stamp_nanosec"])
    assert m.mesh_resource == "" and len(m.mesh_file.data) == 0 and len(m.uv_coordinates) == 0


def test_writer_alignment():
    w = CdrWriter()
    w.scalars("?", True)
    w.scalars("d", 1.0)  # 7 pad bytes: alignment counts from after the encapsulation header
    w.string("ab")
    assert w.getvalue() == (b"\x00\x01\x00\x00" + b"\x01" + b"\0" * 7 + np.float64(1.0).tobytes()
                            + b"\x03\0\0\0ab\0")


def test_bad_index_raises():
    vertices, triangles, _ = _mesh()
    kw = dict(stamp_sec=0, stamp_nanosec=0, frame_id="map", ns="", id=0, vertices=vertices)
    for bad in (len(vertices), -1):
        with pytest.raises(IndexError):
            triangle_list_marker_cdr(**kw, triangles=np.array([[0, 1, bad]]))


def test_scratch_reuse_does_not_alter_earlier_results():
    first_kw, second_kw = _case("colors"), _case("all_fields")
    second_kw["vertices"] = second_kw["vertices"] + 1.0
    first = triangle_list_marker_cdr(**first_kw)
    triangle_list_marker_cdr(**second_kw)
    assert first == triangle_list_marker_cdr(**first_kw)


def test_publish_raw_bytes_end_to_end():
    """A Marker publisher accepts the bytes; a subscriber receives the decoded Marker."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile

    kw = _case("colors")
    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("test_cdr_publish", context=context)
        qos = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        received = []
        node.create_subscription(Marker, "test_cdr_marker", received.append, qos)
        node.create_publisher(Marker, "test_cdr_marker", qos).publish(
            triangle_list_marker_cdr(**kw))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        for _ in range(50):
            executor.spin_once(timeout_sec=0.1)
            if received:
                break
        assert len(received) == 1 and received[0].ns == kw["ns"]
        assert len(received[0].points) == 3 * len(kw["triangles"])
    finally:
        rclpy.shutdown(context=context)


# ---- the state MarkerArray (messages.marker_array_cdr) ------------------------------------------
def _marker_array_reference(state, ns, frame_id, trail, thrust_scale, outlet_diameter):
    """The MarkerArray of messages.py's docstring built the slow way, from message objects."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import MarkerArray

    from balloon_sim_ros import messages as M

    def marker(mid, mtype, rgba):
        m = Marker(ns=M.MARKER_NS, id=mid, type=mtype, action=Marker.ADD)
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, M.NS_PER_S)
        m.header.frame_id = frame_id
        m.pose.orientation.w = 1.0
        m.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
        return m

    def point(p):
        return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))

    outlet = marker(M.OUTLET_ID, Marker.SPHERE, (1.0, 0.85, 0.1, 1.0))
    outlet.pose.position = point(state.outlet_position)
    outlet.scale.x = outlet.scale.y = outlet.scale.z = float(outlet_diameter)
    arrow = marker(M.THRUST_ID, Marker.ARROW, (1.0, 0.2, 0.1, 1.0))
    f = np.asarray(state.thrust, float)
    length = float(np.linalg.norm(f)) * thrust_scale
    if np.all(np.isfinite(f)) and length > 1e-6:
        start = np.asarray(state.outlet_position, float)
        arrow.points = [point(start), point(start + f * thrust_scale)]
        shaft = min(0.01, 0.1 * length)
        arrow.scale.x, arrow.scale.y, arrow.scale.z = shaft, 2 * shaft, min(0.03, 0.3 * length)
    else:
        arrow.action = Marker.DELETE
    line = marker(M.TRAIL_ID, Marker.LINE_STRIP, (0.2, 0.9, 0.3, 1.0))
    if len(trail) >= 2:
        line.points = [point(p) for p in trail]
        line.scale.x = 0.005
    else:
        line.action = Marker.DELETE
    return MarkerArray(markers=[outlet, arrow, line])


MARKER_ARRAY_CASES = {
    "thrust_and_trail": dict(thrust=(0.01, -0.02, 0.5), trail=300, frame_id="world"),
    "no_thrust_short_trail": dict(thrust=(0.0, 0.0, 0.0), trail=1, frame_id="odom"),
    "nan_thrust_no_trail": dict(thrust=(np.nan, 0.0, 0.0), trail=0, frame_id="w"),
    "two_points": dict(thrust=(1e-3, 0.0, 0.0), trail=2, frame_id="balloon/world_frame"),
}


@pytest.mark.parametrize("name", list(MARKER_ARRAY_CASES))
def test_marker_array_identical_to_rclpy(name, writers):
    from types import SimpleNamespace

    from visualization_msgs.msg import MarkerArray

    from balloon_sim_ros import messages as M

    case = MARKER_ARRAY_CASES[name]
    rng = np.random.default_rng(3)
    state = SimpleNamespace(outlet_position=rng.normal(size=3), thrust=np.array(case["thrust"]))
    trail = [rng.normal(size=3) for _ in range(case["trail"])]
    ns = 7 * M.NS_PER_S + 123_456_789
    args = (state, ns, case["frame_id"], trail)
    ours = M.marker_array_cdr(*args, thrust_scale=2.0, outlet_diameter=0.012)
    ref = bytearray(serialize_message(_marker_array_reference(*args, 2.0, 0.012)))
    (w,) = writers
    for offset, n in w.padding:  # Fast CDR's uninitialised gaps (see test_bytes_identical_to_rclpy)
        ref[offset:offset + n] = bytes(n)
    assert ours == bytes(ref)
    back = deserialize_message(ours, MarkerArray)
    assert [m.id for m in back.markers] == [M.OUTLET_ID, M.THRUST_ID, M.TRAIL_ID]
    assert len(back.markers[2].points) == (case["trail"] if case["trail"] >= 2 else 0)
