"""balloon_render: shaded PNG frames of the recorded balloon mesh (headless, matplotlib Agg).

    balloon_render BAG [-o OUTDIR] [--times T1 T2 ...] [--salvage]

For each chosen time (seconds of bag log time = sim time since the start; default: 4 evenly
spaced over the recorded mesh messages) the nearest ``mesh`` marker (TRIANGLE_LIST) is drawn
with Lambert shading (face normal vs a light direction), the outlet marked from the ``markers``
topic (the outlet sphere, id 0) or, if there is none, at the lowest point.  Frames go to
OUTDIR (default ``<BAG>_frames``) as ``frame_<t>s.png``.

``render_mesh_png(vertices, faces, path, outlet=None, title=None)`` draws one mesh; the README
demo picture uses it.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .plot import (NS_PER_S, CliError, Progress, bag_span, default_outdir, marker_points,
                   open_bag_cli, roles_of_bag, run_cli, want_progress)

BALLOON_RGB = (0.92, 0.30, 0.28)


def _view_vectors(elev: float, azim: float):
    """Unit vectors (towards the eye, right, up) of matplotlib's 3D camera."""
    e, a = np.radians(elev), np.radians(azim)
    eye = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.array([-np.sin(a), np.cos(a), 0.0])
    up = np.cross(eye, right)
    return eye, right, up


def lambert(normals: np.ndarray, light: np.ndarray, base_rgb, ambient: float = 0.28) -> np.ndarray:
    """(F,3) unit normals -> (F,3) RGB: base * (ambient + (1 - ambient) * max(0, n.l))."""
    light = np.asarray(light, dtype=np.float64)
    light = light / np.linalg.norm(light)
    diffuse = np.clip(normals @ light, 0.0, 1.0)
    shade = ambient + (1.0 - ambient) * diffuse
    rgb = np.asarray(base_rgb, dtype=np.float64).reshape(-1, 3)
    return np.clip(rgb * shade[:, None], 0.0, 1.0)


def render_mesh_png(vertices, faces, path, outlet=None, title=None, *, elev: float = 18.0,
                    azim: float = -60.0, light=None, color=BALLOON_RGB, face_colors=None,
                    limits=None, size_px: int = 800, dpi: int = 100, cull: bool = True,
                    show_axes: bool = True):
    """Draw a triangle mesh shaded by face normal (Lambert) into a PNG; returns the path.

    :param vertices: (N,3) float positions (m).  :param faces: (F,3) int, counter-clockwise
        seen from outside (outward normals).
    :param outlet: (3,) world point to mark (e.g. the outlet), or None.
    :param light: direction *towards* the light (world frame); default: from the upper left
        of the camera.
    :param face_colors: optional (F,3|4) base colour per face instead of ``color``.
    :param limits: ((lo_x, lo_y, lo_z), (hi_x, hi_y, hi_z)) axis box; default a cube around the
        mesh.  :param cull: drop faces facing away from the camera (orthographic view; correct for
        closed meshes, and halves the drawing work).
    """
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if not len(f):
        raise ValueError('the mesh has no faces')
    tris = v[f]
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.where(length > 0, length, 1.0)
    eye, right, up = _view_vectors(elev, azim)
    if light is None:
        light = 0.55 * eye + 0.65 * up - 0.5 * right
    base = (np.asarray(face_colors, dtype=np.float64)[:, :3] if face_colors is not None
            else np.asarray(color, dtype=np.float64))
    rgb = lambert(n, light, base)
    if cull:
        keep = n @ eye > -1e-9
        if keep.any():
            tris, rgb = tris[keep], (rgb[keep] if len(rgb) == len(keep) else rgb)

    fig = plt.figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    ax = fig.add_subplot(projection='3d')
    ax.set_proj_type('ortho')
    ax.computed_zorder = False  # draw in call order: the mesh, then the outlet on top
    coll = Poly3DCollection(tris, facecolors=rgb, edgecolors='none', linewidths=0.0,
                            antialiased=False)
    ax.add_collection3d(coll)
    if limits is None:
        lo, hi = v.min(axis=0), v.max(axis=0)
        c, r = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-6) * 1.08
        lo, hi = c - r, c + r
    else:
        lo, hi = (np.asarray(x, dtype=np.float64) for x in limits)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-9)))
    ax.view_init(elev=elev, azim=azim)
    if outlet is not None:
        o = np.asarray(outlet, dtype=np.float64)
        centre = v.mean(axis=0)
        visible = float((o - centre) @ eye) >= 0.0
        # mplot3d has no depth test between collections: a hidden outlet is drawn hollow.
        ax.scatter([o[0]], [o[1]], [o[2]], s=90, marker='o', zorder=10, depthshade=False,
                   facecolors='#ffd21a' if visible else 'none', edgecolors='k', linewidths=1.2,
                   label='outlet' if visible else 'outlet (far side)')
        ax.legend(loc='upper right', fontsize=8)
    if show_axes:
        ax.set_xlabel('x [m]')
        ax.set_ylabel('y [m]')
        ax.set_zlabel('z [m]')
        ax.tick_params(labelsize=7)
    else:
        ax.set_axis_off()
    if title:
        ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


# ---- frames from a bag -----------------------------------------------------------------------
def _outlet_from_markers(msg) -> np.ndarray | None:
    for m in msg.markers:
        if m.id == 0 and m.type == m.SPHERE and m.action == m.ADD:
            p = m.pose.position
            return np.array([p.x, p.y, p.z])
    return None


def render_bag(bag, outdir=None, times=None, *, count: int = 4, salvage: bool = False,
               namespace=None, progress=None, **kwargs) -> list[Path]:
    """Render frames of ``bag`` at ``times`` (s since the bag start; default ``count`` evenly
    spaced over the mesh messages); returns the PNG paths."""
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    reader = open_bag_cli(bag, salvage)
    roles = roles_of_bag(reader, namespace)
    mesh_topic = next((t for t, r in roles.items() if r == 'mesh'), None)
    markers_topic = next((t for t, r in roles.items() if r == 'markers'), None)
    if mesh_topic is None:
        raise CliError(f'{reader.files[0].path}: no mesh marker topic in the bag (was the node '
                       'run with mesh_rate 0?)')
    first, last = bag_span(reader)
    # Pass 1: log times of the mesh (and marker) messages, without decoding them.
    mesh_times, marker_times = [], []
    for topic, _, _, t in reader.messages([mesh_topic] + ([markers_topic] if markers_topic else [])):
        (mesh_times if topic == mesh_topic else marker_times).append(t)
    if not mesh_times:
        raise CliError(f'{reader.files[0].path}: the bag holds no {mesh_topic} message')
    mesh_times = np.asarray(mesh_times, dtype=np.int64)
    if times:
        wanted = [first + int(round(float(t) * NS_PER_S)) for t in times]
    else:
        k = max(1, int(count))
        wanted = list(np.linspace(mesh_times[0], mesh_times[-1], k).round().astype(np.int64)) \
            if k > 1 else [int(mesh_times[0])]
    picks = sorted({int(mesh_times[np.argmin(np.abs(mesh_times - w))]) for w in wanted})
    marker_picks = {}
    if marker_times:
        mt = np.asarray(marker_times, dtype=np.int64)
        marker_picks = {p: int(mt[np.argmin(np.abs(mt - p))]) for p in picks}
    # Pass 2: decode only the chosen messages.
    frames: dict[int, object] = {}
    outlets: dict[int, np.ndarray] = {}
    want_marker = set(marker_picks.values())
    for topic, _, data, t in reader.messages([mesh_topic] + ([markers_topic] if markers_topic else []),
                                             start_ns=picks[0] if not want_marker else
                                             min(picks[0], min(want_marker))):
        if topic == mesh_topic and t in picks and t not in frames:
            frames[t] = marker_points(data)
        elif topic == markers_topic and t in want_marker and t not in outlets:
            o = _outlet_from_markers(deserialize_message(data, MarkerArray))
            if o is not None:
                outlets[t] = o
        if len(frames) == len(picks) and len(outlets) >= len(want_marker):
            break
    usable = {t: f for t, f in frames.items() if len(f.points) >= 3 and len(f.points) % 3 == 0}
    if not usable:
        raise CliError(f'{reader.files[0].path}: the chosen {mesh_topic} messages hold no triangles')
    # One box size for every frame (so sizes compare), centred on each frame's mesh.
    half = max(float(np.ptp(f.points, axis=0).max()) for f in usable.values()) / 2 * 1.08
    out = Path(outdir) if outdir else default_outdir(bag, 'frames')
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(f'cannot create the output directory {out}: {e.strerror}') from None
    prog = Progress('rendering', want_progress(reader, progress) or len(usable) > 8)
    paths = []
    for i, (t, f) in enumerate(sorted(usable.items())):
        pts = f.points
        faces = np.arange(len(pts)).reshape(-1, 3)
        outlet = outlets.get(marker_picks.get(t, -1))
        if outlet is None:
            outlet = pts[np.argmin(pts[:, 2])]
        c = (pts.min(axis=0) + pts.max(axis=0)) / 2
        ts = (t - first) / NS_PER_S
        sim_s = f.stamp_ns / NS_PER_S
        title = f't = {ts:.2f} s' + (f' (sim {sim_s:.2f} s)' if abs(sim_s - ts) > 1e-6 else '')
        paths.append(render_mesh_png(pts, faces, out / f'frame_{ts:08.3f}s.png', outlet=outlet,
                                     title=title, limits=(c - half, c + half), **kwargs))
        prog.update((i + 1) / len(usable))
    prog.close()
    return paths


def _main(argv) -> int:
    ap = argparse.ArgumentParser(prog='balloon_render', description=__doc__.split('\n\n')[0])
    ap.add_argument('bag', help='bag directory (or .mcap file) recorded by balloon_sim')
    ap.add_argument('-o', '--outdir', help='output directory (default: <BAG>_frames)')
    ap.add_argument('--times', nargs='+', type=float, metavar='T',
                    help='seconds since the bag start (default: 4 evenly spaced)')
    ap.add_argument('--count', type=int, default=4, help='frames when --times is not given')
    ap.add_argument('--elev', type=float, default=18.0, help='camera elevation (deg)')
    ap.add_argument('--azim', type=float, default=-60.0, help='camera azimuth (deg)')
    ap.add_argument('--size', type=int, default=800, help='image size (px)')
    ap.add_argument('--salvage', action='store_true',
                    help='use the complete part of a truncated or corrupt bag')
    ap.add_argument('--namespace', help='namespace of the balloon topics (if several)')
    args = ap.parse_args(argv)
    if args.count < 1:
        raise CliError('--count must be >= 1')
    for p in render_bag(args.bag, args.outdir, args.times, count=args.count, salvage=args.salvage,
                        namespace=args.namespace, elev=args.elev, azim=args.azim,
                        size_px=args.size):
        print(p)
    return 0


def main(argv=None) -> int:
    return run_cli(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
