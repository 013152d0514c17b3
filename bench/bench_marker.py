"""Time a 600k-point TRIANGLE_LIST Marker: numpy CDR vs geometry_msgs/Point objects.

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


if __name__ == "__main__":
    main()
