"""balloon_plot: PNG charts of a recorded balloon_sim bag (headless, matplotlib Agg).

    balloon_plot BAG [-o OUTDIR] [--salvage] [--no-progress]

Writes into OUTDIR (default: ``<BAG>_plots`` next to the bag):

  pressure_volume.png  gas pressure (Pa absolute), enclosed volume and moles over time (moles from
                       a ``moles`` topic if recorded, else n = pV / RT with the bag's gas.temperature)
  speed.png            CoM speed |v| and angular speed |w| over time (the rise - plateau - decay)
  trajectory.png       3D trajectory of the centre of mass
  surface_points.png   trails of four surface points tracked on the mesh marker (spread over the
                       surface), in 3D and as distance from the CoM over time

The time axis is the bag's log time (= sim time since the start, continuing over resets).
Commands found in the bag (inflate / release) are drawn as vertical lines.

This module also holds what balloon_replay and balloon_render share: the CLI error handling
(``run_cli``), the stderr progress bar, topic lookup by suffix and a fast numpy parser of the
TRIANGLE_LIST mesh marker (``marker_points``).
"""
from __future__ import annotations

import argparse
import importlib
import os
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

NS_PER_S = 1_000_000_000
R_GAS = 8.314462618  # J/(mol K), as solver.config
PARAMS_METADATA = 'balloon_sim_ros/params'
STATE_ROLES = ('pose', 'twist', 'pressure', 'volume', 'markers', 'mesh')
COMMAND_ROLES = ('inflate', 'release', 'outlet', 'outlet_direction')


# ---- CLI plumbing -------------------------------------------------------------------------------
class CliError(Exception):
    """A problem with the input (not a bug): printed as ``error: ...``, exit status 2."""


def run_cli(body, argv=None) -> int:
    """Run ``body(argv) -> int`` with clear one-line errors (exit 2) instead of tracebacks."""
    from .bag import BagError
    try:
        return int(body(argv) or 0)
    except (BagError, CliError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1


def open_bag_cli(path, salvage: bool = False):
    """open_bag for the command line tools: a bag cut short (crash) or with a corrupt record is
    an error unless ``salvage`` (then its complete chunks are used, with a warning)."""
    import logging

    from .bag import BagError, open_bag
    log = logging.getLogger('balloon_sim_ros.bag')
    level = log.level
    log.setLevel(logging.ERROR)  # its warnings are reported below, once, as one line each
    try:
        reader = open_bag(path, strict=False)
    finally:
        log.setLevel(level)
    if reader.truncated:
        if not salvage:
            raise BagError(f'{reader.problems[0]} (the bag is truncated or corrupt; --salvage '
                           'reads the part before the damage)')
        for p in reader.problems:
            print(f'warning: {p}', file=sys.stderr)
    return reader


def default_outdir(bag: str | os.PathLike, suffix: str) -> Path:
    p = Path(bag).resolve()
    name = p.stem if p.is_file() else p.name
    return p.parent / f'{name}_{suffix}'


class Progress:
    """``label [#####.....]  42%`` on stderr, redrawn at most 10 times a second."""

    def __init__(self, label: str, enabled: bool = True, width: int = 30):
        self.label, self.enabled, self.width = label, enabled, width
        self._last = 0.0
        self._shown = False

    def update(self, fraction: float) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.1 and fraction < 1.0:
            return
        self._last = now
        f = min(max(fraction, 0.0), 1.0)
        n = int(round(f * self.width))
        sys.stderr.write(f'\r{self.label} [{"#" * n}{"." * (self.width - n)}] {f * 100:3.0f}%')
        sys.stderr.flush()
        self._shown = True

    def close(self) -> None:
        if self._shown:
            self.update(1.0)
            sys.stderr.write('\n')
            sys.stderr.flush()
            self._shown = False


def bag_span(reader) -> tuple[int, int]:
    """(first, last) log time (ns) of the bag's messages, from its chunk index."""
    starts = [c.start for f in reader.files for c in f.chunks]
    ends = [c.end for f in reader.files for c in f.chunks]
    if not starts:
        return 0, 0
    return min(starts), max(ends)


def bag_bytes(reader) -> int:
    total = 0
    for f in reader.files:
        try:
            total += f.path.stat().st_size
        except OSError:
            pass
    return total


def want_progress(reader, flag: bool | None) -> bool:
    """Show a progress bar for long bags (> 20 MB) unless told otherwise."""
    return bag_bytes(reader) > 20_000_000 if flag is None else flag


# ---- topics ------------------------------------------------------------------------------------
def node_namespace(metadata: dict) -> str | None:
    """'/ns' of the recording node from the params metadata ('node': '/ns/balloon_sim')."""
    node = (metadata.get(PARAMS_METADATA) or {}).get('node', '')
    if not node.startswith('/'):
        return None
    ns = node.rsplit('/', 1)[0]
    return ns or '/'


def topic_roles(topics, namespace: str | None = None) -> dict[str, str]:
    """{topic: role} for the balloon topics among ``topics`` (matched by name suffix, e.g.
    '/balloon/pose' -> 'pose'; '/clock' -> 'clock').  With ``namespace`` only topics under it
    count (the clock may be anywhere).  Raises CliError if a role has several topics."""
    roles = STATE_ROLES + COMMAND_ROLES
    found: dict[str, list[str]] = {}
    for topic in topics:
        if topic == '/clock' or topic.endswith('/clock'):
            found.setdefault('clock', []).append(topic)
            continue
        base, _, leaf = topic.rpartition('/')
        if leaf in roles:
            if namespace is not None and base != namespace.rstrip('/'):
                continue
            found.setdefault(leaf, []).append(topic)
    out = {}
    for role, names in found.items():
        if len(names) > 1 and role == 'clock':
            names = sorted(names, key=lambda n: (n != '/clock', n))[:1]
        if len(names) > 1:
            raise CliError(f'several {role} topics in the bag ({", ".join(sorted(names))}); '
                           'pass --namespace to pick one balloon')
        out[names[0]] = role
    return out


def roles_of_bag(reader, namespace: str | None = None) -> dict[str, str]:
    topics = reader.topics()
    ns = namespace if namespace is not None else node_namespace(reader.metadata())
    roles = topic_roles(topics, ns)
    if ns is not None and namespace is None and not any(r in roles.values() for r in STATE_ROLES):
        roles = topic_roles(topics, None)  # metadata namespace did not match (remapped topics)
    return roles


def msg_class(type_name: str):
    """The rclpy message class of 'pkg/msg/Name' (CliError if it is not installed)."""
    parts = type_name.split('/')
    if len(parts) not in (2, 3):
        raise CliError(f'message type {type_name!r} is not of the form pkg/msg/Name')
    pkg, name = parts[0], parts[-1]
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError):
        raise CliError(f'message type {type_name} is not installed (no {pkg}.msg.{name})') from None


# ---- mesh marker (CDR) -------------------------------------------------------------------------
@dataclass
class MeshFrame:
    stamp_ns: int
    frame_id: str
    points: np.ndarray  # (3F, 3) float64: the triangles, expanded
    colors: np.ndarray | None  # (3F, 4) float32 or None


class _Cdr:
    def __init__(self, data: bytes):
        self.data = memoryview(data)
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise ValueError('not a CDR message (unknown encapsulation header)')
        self.endian = '<' if data[1] == 1 else '>'
        self.pos = 4

    def align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def scalar(self, fmt: str):
        size = struct.calcsize(fmt)
        self.align(size)
        (v,) = struct.unpack_from(self.endian + fmt, self.data, self.pos)
        self.pos += size
        return v

    def skip(self, fmt: str, count: int) -> None:
        size = struct.calcsize(fmt)
        self.align(size)
        self.pos += size * count

    def string(self) -> str:
        n = self.scalar('I')
        s = bytes(self.data[self.pos:self.pos + max(n - 1, 0)]).decode('utf-8', 'replace')
        self.pos += n
        return s

    def array(self, dtype: str, count: int) -> np.ndarray:
        dt = np.dtype(dtype).newbyteorder(self.endian)
        if count:
            self.align(dt.itemsize)
        end = self.pos + count * dt.itemsize
        if end > len(self.data):
            raise ValueError('CDR message ends inside an array')
        a = np.frombuffer(self.data, dtype=dt, count=count, offset=self.pos)
        self.pos = end
        return a


def marker_points(cdr: bytes) -> MeshFrame:
    """Points (and per-point colours) of a serialized visualization_msgs/Marker, without
    building a Python object per point (a 600k-point marker parses in milliseconds)."""
    r = _Cdr(cdr)
    sec = r.scalar('i')
    nanosec = r.scalar('I')
    frame_id = r.string()
    r.string()          # ns
    r.skip('i', 3)      # id, type, action
    r.skip('d', 7)      # pose
    r.skip('d', 3)      # scale
    r.skip('f', 4)      # color
    r.skip('i', 1)      # lifetime sec
    r.skip('I', 1)      # lifetime nanosec
    r.skip('?', 1)      # frame_locked
    n = r.scalar('I')
    points = r.array('f8', 3 * n).reshape(n, 3).astype(np.float64)
    m = r.scalar('I')
    colors = r.array('f4', 4 * m).reshape(m, 4).astype(np.float32) if m else None
    return MeshFrame(sec * NS_PER_S + nanosec, frame_id, points, colors)


def spread_triangles(points: np.ndarray, k: int = 4) -> list[int]:
    """Indices of ``k`` triangles far apart on the surface (farthest-point sampling of the
    triangle centroids, starting at the topmost)."""
    c = points.reshape(-1, 3, 3).mean(axis=1)
    chosen = [int(np.argmax(c[:, 2]))]
    d = np.linalg.norm(c - c[chosen[0]], axis=1)
    while len(chosen) < min(k, len(c)):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(c - c[i], axis=1))
    return chosen


# ---- stored parameters -------------------------------------------------------------------------
def stored_values(metadata: dict) -> dict | None:
    """The node's flat parameter values ({'solver.dt': ...}) from the params metadata record,
    or None if the bag has none."""
    rec = metadata.get(PARAMS_METADATA)
    if not rec or 'params_yaml' not in rec:
        return None
    return values_from_params_yaml(rec['params_yaml'])


def values_from_params_yaml(text: str) -> dict:
    """The stored params file as flat values (params.values_from_params_yaml), CLI errors."""
    from . import params as P
    try:
        return P.values_from_params_yaml(text)
    except ValueError as e:
        raise CliError(f'the stored parameters are not a ROS params file: {e}') from None


# ---- reading the series ------------------------------------------------------------------------
@dataclass
class Series:
    t0_ns: int = 0
    pose_t: list = field(default_factory=list)
    position: list = field(default_factory=list)
    twist_t: list = field(default_factory=list)
    linear: list = field(default_factory=list)
    angular: list = field(default_factory=list)
    pressure_t: list = field(default_factory=list)
    pressure: list = field(default_factory=list)
    volume_t: list = field(default_factory=list)
    volume: list = field(default_factory=list)
    moles_t: list = field(default_factory=list)
    moles: list = field(default_factory=list)
    commands: list = field(default_factory=list)  # (t_s, role, value)
    resets: list = field(default_factory=list)  # t_s where the sim time went back (reset service)
    _last_stamp: int = -1
    mesh_t: list = field(default_factory=list)
    tracked: list = field(default_factory=list)  # per mesh message: (4, 3) points
    tracked_index: list = field(default_factory=list)  # point indices in the marker
    topics: dict = field(default_factory=dict)

    def arrays(self, name_t, name):
        t = np.asarray(getattr(self, name_t), dtype=np.float64)
        v = np.asarray(getattr(self, name), dtype=np.float64)
        return t, v


def read_series(reader, namespace=None, progress: Progress | None = None) -> Series:
    from rclpy.serialization import deserialize_message
    roles = roles_of_bag(reader, namespace)
    # 'moles' is not a node topic today; take it if a later node (or a user) records it.
    for topic, type_name in reader.topics().items():
        if topic.rpartition('/')[2] == 'moles' and type_name == 'std_msgs/msg/Float64':
            roles.setdefault(topic, 'moles')
    types = reader.topics()
    s = Series(topics=roles)
    if not any(r in roles.values() for r in ('pose', 'pressure', 'volume', 'twist', 'mesh')):
        raise CliError(f'{reader.files[0].path}: no balloon_sim topics (pose, twist, pressure, '
                       f'volume, mesh) in the bag; it has {", ".join(sorted(types)) or "none"}')
    first, last = bag_span(reader)
    s.t0_ns = first
    classes = {}
    wanted = [t for t, r in roles.items() if r not in ('clock', 'markers', 'outlet', 'outlet_direction')]
    span = max(last - first, 1)
    for topic, type_name, data, t in reader.messages(wanted):
        if progress is not None:
            progress.update((t - first) / span)
        role = roles[topic]
        ts = (t - first) / NS_PER_S
        if role == 'mesh':
            try:
                mf = marker_points(data)
            except ValueError:
                continue
            if not len(mf.points) or len(mf.points) % 3:
                continue
            if not s.tracked_index:
                s.tracked_index = [3 * f for f in spread_triangles(mf.points)]
            if max(s.tracked_index) >= len(mf.points):
                continue  # another mesh (e.g. a different marker on the topic)
            s.mesh_t.append(ts)
            s.tracked.append(mf.points[s.tracked_index])
            continue
        cls = classes.get(type_name) or classes.setdefault(type_name, msg_class(type_name))
        try:
            msg = deserialize_message(data, cls)
        except Exception as e:
            from .bag import BagError
            raise BagError(f'cannot deserialize a {type_name} on {topic} at {t} ns: {e}') from None
        if role == 'pose':
            stamp = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
            if stamp < s._last_stamp:
                s.resets.append(ts)
            s._last_stamp = stamp
            p = msg.pose.position
            s.pose_t.append(ts)
            s.position.append((p.x, p.y, p.z))
        elif role == 'twist':
            lin, ang = msg.twist.linear, msg.twist.angular
            s.twist_t.append(ts)
            s.linear.append((lin.x, lin.y, lin.z))
            s.angular.append((ang.x, ang.y, ang.z))
        elif role == 'pressure':
            s.pressure_t.append(ts)
            s.pressure.append(msg.fluid_pressure)
        elif role == 'volume':
            s.volume_t.append(ts)
            s.volume.append(msg.data)
        elif role == 'moles':
            s.moles_t.append(ts)
            s.moles.append(msg.data)
        elif role in ('inflate', 'release'):
            s.commands.append((ts, role, msg.data))
    if progress is not None:
        progress.close()
    return s


# ---- charts ------------------------------------------------------------------------------------
def _pyplot():
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt
    return plt


def _mark_commands(ax, commands, resets=()):
    for i, t in enumerate(resets):
        ax.axvline(t, color='0.35', lw=1.0, ls='-.', alpha=0.8, label=None if i else 'reset')
    seen = set()
    for t, role, value in commands:
        color = '#2a9d3a' if role == 'inflate' else '#d62728'
        label = None
        if role not in seen:
            seen.add(role)
            label = f'{role} command'
        ax.axvline(t, color=color, lw=0.8, ls=':', alpha=0.8, label=label)


def _equal_3d(ax, pts):
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-3) * 1.05
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    try:
        ax.set_box_aspect((1, 1, 1))
    except AttributeError:  # matplotlib < 3.3
        pass


def _moles(s: Series, values: dict | None):
    if s.moles:
        return s.arrays('moles_t', 'moles') + ('moles (recorded)',)
    temperature = (values or {}).get('gas.temperature')
    if not (s.pressure and s.volume and isinstance(temperature, (int, float)) and temperature > 0):
        return None
    pt, p = s.arrays('pressure_t', 'pressure')
    vt, v = s.arrays('volume_t', 'volume')
    if len(vt) < 1 or len(pt) < 1:
        return None
    v_at = np.interp(pt, vt, v)
    return pt, p * v_at / (R_GAS * float(temperature)), f'moles n = pV/RT (T = {temperature:g} K)'


def plot_pressure_volume(s: Series, path: Path, title: str, values: dict | None) -> Path:
    plt = _pyplot()
    moles = _moles(s, values)
    rows = 3 if moles else 2
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.6 * rows + 0.6), sharex=True)
    pt, p = s.arrays('pressure_t', 'pressure')
    ax = axes[0]
    if len(pt):
        ax.plot(pt, p / 1000.0, color='#1f77b4', lw=1.4, label='gas pressure (absolute)')
        ambient = (values or {}).get('gas.ambient_pressure')
        if isinstance(ambient, (int, float)):
            ax.axhline(ambient / 1000.0, color='0.5', lw=0.8, ls='--', label='ambient')
    ax.set_ylabel('pressure [kPa]')
    vt, v = s.arrays('volume_t', 'volume')
    ax2 = axes[1]
    if len(vt):
        ax2.plot(vt, v * 1000.0, color='#ff7f0e', lw=1.4, label='enclosed volume')
    ax2.set_ylabel('volume [L]')
    if moles:
        mt, m, label = moles
        axes[2].plot(mt, m * 1000.0, color='#9467bd', lw=1.4, label=label)
        axes[2].set_ylabel('gas [mmol]')
    return _finish_time_figure(plt, fig, axes, s, path, f'{title}: pressure and volume')


def _finish_time_figure(plt, fig, axes, s: Series, path: Path, suptitle: str) -> Path:
    """Command/reset marks, grid, legends and the time label on each axis; save and close."""
    for a in axes:
        _mark_commands(a, s.commands, s.resets)
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc='best', fontsize=8)
    axes[-1].set_xlabel('time [s]')
    fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_speed(s: Series, path: Path, title: str) -> Path:
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.8), sharex=True)
    tt, lin = s.arrays('twist_t', 'linear')
    _, ang = s.arrays('twist_t', 'angular')
    if len(tt):
        axes[0].plot(tt, np.linalg.norm(lin, axis=1), color='#2ca02c', lw=1.4, label='|v| of the CoM')
        axes[1].plot(tt, np.linalg.norm(ang, axis=1), color='#d62728', lw=1.4, label='|omega|')
    elif len(s.pose_t) > 1:  # no twist recorded: differentiate the pose
        pt, pos = s.arrays('pose_t', 'position')
        speed = np.linalg.norm(np.gradient(pos, pt, axis=0), axis=1)
        axes[0].plot(pt, speed, color='#2ca02c', lw=1.4, label='|v| (from pose)')
    axes[0].set_ylabel('speed [m/s]')
    axes[1].set_ylabel('angular speed [rad/s]')
    return _finish_time_figure(plt, fig, axes, s, path, f'{title}: speed and angular speed')


def plot_trajectory(s: Series, path: Path, title: str) -> Path:
    plt = _pyplot()
    fig = plt.figure(figsize=(7.5, 7))
    ax = fig.add_subplot(projection='3d')
    pt, pos = s.arrays('pose_t', 'position')
    if len(pt):
        ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], color='0.6', lw=0.8)
        sc = ax.scatter(pos[:, 0], pos[:, 1], pos[:, 2], c=pt, cmap='viridis', s=6)
        ax.scatter(*pos[0], color='#2a9d3a', s=40, marker='o', label='start')
        ax.scatter(*pos[-1], color='#d62728', s=40, marker='X', label='end')
        fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.1, label='time [s]')
        _equal_3d(ax, pos)
        ax.legend(loc='upper left', fontsize=8)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    ax.set_title(f'{title}: centre of mass trajectory')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_surface_points(s: Series, path: Path, title: str) -> Path:
    """Trails of the tracked points in the world (with the CoM), relative to the CoM, and their
    distance from the CoM over time."""
    plt = _pyplot()
    fig = plt.figure(figsize=(16, 5.8))
    ax = fig.add_subplot(1, 3, 1, projection='3d')
    axr = fig.add_subplot(1, 3, 2, projection='3d')
    ax2 = fig.add_subplot(1, 3, 3)
    colors = ['#1f77b4', '#ff7f0e', '#2ca02c', '#9467bd']
    if s.tracked:
        mt = np.asarray(s.mesh_t)
        tr = np.asarray(s.tracked)  # (T, 4, 3)
        pt, pos = s.arrays('pose_t', 'position')
        com = (np.stack([np.interp(mt, pt, pos[:, k]) for k in range(3)], axis=1) if len(pt)
               else tr.mean(axis=1))
        rel = tr - com[:, None, :]
        for j in range(tr.shape[1]):
            c = colors[j % len(colors)]
            label = f'triangle {s.tracked_index[j] // 3}'
            ax.plot(tr[:, j, 0], tr[:, j, 1], tr[:, j, 2], color=c, lw=1.2, label=label)
            ax.scatter(*tr[-1, j], color=c, s=18)
            axr.plot(rel[:, j, 0], rel[:, j, 1], rel[:, j, 2], color=c, lw=1.2, label=label)
            axr.scatter(*rel[0, j], color=c, s=18, marker='o')
            axr.scatter(*rel[-1, j], color=c, s=24, marker='X')
            ax2.plot(mt, np.linalg.norm(rel[:, j], axis=1) * 100.0, color=c, lw=1.2, label=label)
        if len(pt):
            ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], color='k', lw=0.8, ls='--', label='CoM')
        _equal_3d(ax, np.concatenate([tr.reshape(-1, 3)] + ([pos] if len(pt) else [])))
        _equal_3d(axr, np.concatenate([rel.reshape(-1, 3), np.zeros((1, 3))]))
        axr.scatter(0, 0, 0, color='k', s=12)
        ax.legend(loc='upper left', fontsize=8)
        ax2.set_ylabel('distance from the CoM [cm]')
        _mark_commands(ax2, s.commands, s.resets)
        ax2.legend(loc='best', fontsize=8)
    else:
        ax2.text(0.5, 0.5, 'no mesh marker recorded', ha='center', va='center',
                 transform=ax2.transAxes)
    for a, what in ((ax, 'world'), (axr, 'relative to the CoM')):
        a.set_xlabel('x [m]')
        a.set_ylabel('y [m]')
        a.set_zlabel('z [m]')
        a.set_title(f'trails of four surface points ({what})', fontsize=10)
    ax2.set_xlabel('time [s]')
    ax2.grid(True, alpha=0.3)
    ax2.set_title('distance from the CoM', fontsize=10)
    fig.suptitle(f'{title}: tracked surface points')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_bag(bag, outdir=None, *, salvage=False, progress=None, namespace=None) -> list[Path]:
    """Write the charts of ``bag`` into ``outdir``; returns the PNG paths."""
    reader = open_bag_cli(bag, salvage)
    prog = Progress('reading bag', want_progress(reader, progress))
    s = read_series(reader, namespace, prog)
    values = None
    try:
        values = stored_values(reader.metadata())
    except CliError:
        pass
    out = Path(outdir) if outdir else default_outdir(bag, 'plots')
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(f'cannot create the output directory {out}: {e.strerror}') from None
    title = Path(bag).name
    return [plot_pressure_volume(s, out / 'pressure_volume.png', title, values),
            plot_speed(s, out / 'speed.png', title),
            plot_trajectory(s, out / 'trajectory.png', title),
            plot_surface_points(s, out / 'surface_points.png', title)]


def _main(argv) -> int:
    ap = argparse.ArgumentParser(prog='balloon_plot', description=__doc__.split('\n\n')[0])
    ap.add_argument('bag', help='bag directory (or .mcap file) recorded by balloon_sim')
    ap.add_argument('-o', '--outdir', help='output directory (default: <BAG>_plots)')
    ap.add_argument('--salvage', action='store_true',
                    help='use the complete part of a truncated or corrupt bag')
    ap.add_argument('--namespace', help='namespace of the balloon topics (if several)')
    g = ap.add_mutually_exclusive_group()
    g.add_argument('--progress', dest='progress', action='store_true', default=None,
                   help='always show the progress bar (default: for bags > 20 MB)')
    g.add_argument('--no-progress', dest='progress', action='store_false')
    args = ap.parse_args(argv)
    for p in plot_bag(args.bag, args.outdir, salvage=args.salvage, progress=args.progress,
                      namespace=args.namespace):
        print(p)
    return 0


def main(argv=None) -> int:
    return run_cli(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
