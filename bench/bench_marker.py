"""Time the node's markers built to CDR with numpy against geometry_msgs/Point objects:
a 600k-point TRIANGLE_LIST Marker (the mesh) and the state MarkerArray with a 300-point trail.

Run: python bench/bench_marker.py   (prints milliseconds, best of several runs)
"""

import os
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", "43")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402
from geometry_msgs.msg import Point  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from balloon_sim_ros import messages as M  # noqa: E402
from balloon_sim_ros.cdr import triangle_list_marker_cdr  # noqa: E402

N_TRIANGLES = 200_000  # -> 600k points
N_VERTICES = 100_000


def best_ms(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * min(times)


def main():
    rng = np.random.default_rng(0)
    vertices = rng.normal(size=(N_VERTICES, 3))
    triangles = rng.integers(0, N_VERTICES, size=(N_TRIANGLES, 3))
    colors = rng.uniform(size=(N_VERTICES, 4))
    kw = dict(stamp_sec=1, stamp_nanosec=2, frame_id="map", ns="balloon", id=0,
              vertices=vertices, triangles=triangles)

    def objects():
        # What a node would do without cdr.py: Point per corner, then publish() serialises.
        m = Marker(type=Marker.TRIANGLE_LIST)
        m.header.frame_id, m.ns = "map", "balloon"
        m.points = [Point(x=x, y=y, z=z) for x, y, z in vertices[triangles.reshape(-1)].tolist()]
        return serialize_message(m)

    numpy_ms = best_ms(lambda: triangle_list_marker_cdr(**kw), 10)
    numpy_colors_ms = best_ms(lambda: triangle_list_marker_cdr(**kw, colors=colors), 10)
    objects_ms = best_ms(objects, 3)
    print(f"points: {3 * N_TRIANGLES}")
    print(f"numpy CDR:                 {numpy_ms:8.1f} ms")
    print(f"numpy CDR + point colors:  {numpy_colors_ms:8.1f} ms")
    print(f"Point objects + serialize: {objects_ms:8.1f} ms")
    print(f"ratio (objects / numpy):   {objects_ms / numpy_ms:8.0f} x")
    state_markers(rng)


def state_markers(rng, trail_points=300):
    """The state MarkerArray as the node records it (built once, published and recorded)."""
    from types import SimpleNamespace

    from visualization_msgs.msg import MarkerArray

    state = SimpleNamespace(outlet_position=rng.normal(size=3), thrust=np.array([0.01, 0.0, 0.3]))
    trail = [rng.normal(size=3) for _ in range(trail_points)]

    def objects():
        # The node before messages.marker_array_cdr: objects, serialised to publish and to record
        # (points only: a lower bound; the former builder set every field and took ~2.4 ms).
        ms = []
        for mid, mtype in ((0, Marker.SPHERE), (1, Marker.ARROW), (2, Marker.LINE_STRIP)):
            m = Marker(ns="balloon", id=mid, type=mtype)
            m.header.frame_id = "world"
            m.pose.orientation.w = 1.0
            ms.append(m)
        ms[1].points = [Point(x=0.0, y=0.0, z=0.0), Point(x=0.01, y=0.0, z=0.3)]
        ms[2].points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in trail]
        arr = MarkerArray(markers=ms)
        return serialize_message(arr), serialize_message(arr)

    cdr_ms = best_ms(lambda: M.marker_array_cdr(state, 1, "world", trail), 200)
    objects_ms = best_ms(objects, 200)
    print(f"state MarkerArray, {trail_points}-point trail:")
    print(f"numpy CDR:                           {cdr_ms:8.3f} ms")
    print(f"objects + serialize (publish, bag):  {objects_ms:8.3f} ms")
    print(f"ratio (objects / numpy):             {objects_ms / cdr_ms:8.1f} x")


if __name__ == "__main__":
    main()
