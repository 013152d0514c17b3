"""balloon_replay: play a recorded balloon_sim bag back over ROS 2, or resimulate it.

    balloon_replay BAG [--rate R] [--loop] [--topics T ...] [--start S]
    balloon_replay BAG --resimulate [--device cpu]

Replay republishes every recorded message (its raw CDR bytes, with the recorded type, on the
recorded topic name) with the original timing divided by ``--rate``, and publishes ``/clock``
(rosgraph_msgs/Clock, best effort) from the recorded sim time, so RViz2 / Foxglove run with
``use_sim_time`` see the run as it was.  The recorded ``/clock`` is republished as is; a bag
without one gets a clock made from the log times (= sim time since the start).  ``--topics``
keeps only the named topics (matched by suffix: ``pose`` matches ``/balloon/pose``); ``--start``
skips the first S seconds.  ``--delay`` (default 1 s) and ``--wait-subscribers`` give DDS
discovery time before the first message.

Resimulation rebuilds the solver from the bag's ``balloon_sim_ros/params`` metadata, feeds the
recorded commands (inflate, release, outlet, outlet_direction) into a fresh solver at the frames
where the node applied them, steps it with the recorded dt and compares the resimulated pose,
twist, pressure and volume with the recorded ones at the recorded stamps.  It prints the largest
deviation per quantity and ``IDENTICAL`` (exit 0) when every value is bit-identical, else
``DIFFERENT`` (exit 1).  Missing, corrupt or truncated bags: ``error: ...``, exit 2.

How the node's recording pins down the frames (see node.py): every message is logged at
``bag offset + sim time`` in exact ns (the offset grows by the sim time at each reset); the node
applies a command between frames and logs it at the sim time of the frame it follows, so a
command logged at ``offset + sim_time_ns(k, dt)`` acts on the step from frame k to k + 1.  A
reset shows as ``/clock`` starting again at 0 with a new offset.  The solver's ``state()`` has a
side effect (it may refresh the geodesic weights), so the resimulation calls it exactly where the
node did: at every frame with a recorded state message, and inside world-frame commands.

The pure parts -- ``parse_recording``, ``command_schedule``, ``resimulate`` and
``compare_states`` -- need no DDS (tests call them directly).
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

from .plot import (COMMAND_ROLES, NS_PER_S, PARAMS_METADATA, CliError, Progress, bag_span,
                   msg_class, open_bag_cli, roles_of_bag, run_cli, values_from_params_yaml)

QUANTITIES = {  # name: unit (recorded by the node on pose / twist / pressure / volume)
    'position': 'm', 'orientation': '', 'linear_velocity': 'm/s', 'angular_velocity': 'rad/s',
    'pressure': 'Pa', 'volume': 'm^3',
}
_STAMPED = ('pose', 'twist', 'pressure', 'markers')


# =================================================================================================
# Pure functions: the recording, the command schedule, the resimulation, the comparison
# =================================================================================================
def sim_time_ns(frames: int, dt: float) -> int:
    """The node's frame -> sim time (ns), as messages.sim_time_ns: exact, no accumulation."""
    return round(frames * Fraction(dt) * NS_PER_S)


def frame_of(stamp_ns: int, dt: float) -> tuple[int, bool]:
    """(nearest frame index, exact?) of a sim time in ns: exact when sim_time_ns(k) == stamp."""
    k = round(Fraction(int(stamp_ns)) / (Fraction(dt) * NS_PER_S))
    return int(k), sim_time_ns(k, dt) == int(stamp_ns)


def _stamp_ns(t) -> int:
    return int(t.sec) * NS_PER_S + int(t.nanosec)


@dataclass
class Command:
    """A recorded command and the frame after which the node applied it."""
    segment: int
    frame: int
    role: str  # inflate | release | outlet | outlet_direction
    msg: object
    log_time_ns: int


@dataclass
class Segment:
    """The run between two resets (or from the start): frames 0..last_frame."""
    index: int
    offset_ns: int  # bag log time - sim time
    start_log_ns: int
    last_frame: int = 0
    state_frames: set = field(default_factory=set)  # frames where the node called sim.state()
    states: dict = field(default_factory=dict)  # frame -> {quantity: value}
    commands: list = field(default_factory=list)


@dataclass
class Recording:
    dt: float
    segments: list = field(default_factory=list)
    problems: list = field(default_factory=list)

    @property
    def frames(self) -> int:
        return sum(s.last_frame for s in self.segments)

    def recorded_states(self) -> dict:
        """{(segment, frame): {quantity: value}} of everything recorded."""
        return {(s.index, k): v for s in self.segments for k, v in s.states.items()}


def parse_recording(records, dt: float, roles: dict) -> Recording:
    """Split a bag's messages into segments (resets) with states and commands per frame.

    :param records: iterable of (topic, rclpy message, log_time_ns) in log-time order, as
        ``BagReader.decoded()`` yields them (the mesh topic is not needed).
    :param dt: the node's solver.dt (s).
    :param roles: {topic: role}, role in clock, pose, twist, pressure, volume, markers, inflate,
        release, outlet, outlet_direction (``plot.topic_roles``).
    """
    rec = Recording(dt)
    seg: Segment | None = None
    inexact = 0
    last_clock = -1

    def frame(stamp):
        nonlocal inexact
        k, exact = frame_of(stamp, dt)
        if not exact:
            inexact += 1
        return k

    for topic, msg, t in records:
        role = roles.get(topic)
        if role is None or role == 'mesh':
            continue
        stamp = None
        if role == 'clock':
            stamp = _stamp_ns(msg.clock)
        elif role in ('pose', 'twist', 'pressure'):
            stamp = _stamp_ns(msg.header.stamp)
        elif role == 'markers' and msg.markers:
            stamp = _stamp_ns(msg.markers[0].header.stamp)
        if stamp is not None:
            offset = t - stamp
            # The node publishes /clock once per frame, and again at frame 0 after a reset: a new
            # offset, or a clock that does not advance, starts a new segment.
            if seg is None or offset != seg.offset_ns or (role == 'clock' and stamp <= last_clock):
                if seg is not None and stamp != 0:
                    rec.problems.append(f'sim time jumps at log time {t} ns without starting again '
                                        'at 0 (messages missing?)')
                seg = Segment(len(rec.segments), offset, t)
                rec.segments.append(seg)
                last_clock = -1
            if role == 'clock':
                last_clock = stamp
        elif seg is None:  # nothing stamped yet: the node's first segment has offset 0
            seg = Segment(0, 0, t)
            rec.segments.append(seg)
        sim_ns = t - seg.offset_ns if stamp is None else stamp
        k = frame(sim_ns)
        seg.last_frame = max(seg.last_frame, k)
        if role == 'clock':
            continue
        if role in COMMAND_ROLES:
            seg.commands.append(Command(seg.index, k, role, msg, t))
            continue
        seg.state_frames.add(k)
        st = seg.states.setdefault(k, {}) if role != 'markers' else None
        if role == 'pose':
            p, q = msg.pose.position, msg.pose.orientation
            st['position'] = (p.x, p.y, p.z)
            st['orientation'] = (q.x, q.y, q.z, q.w)
        elif role == 'twist':
            lin, ang = msg.twist.linear, msg.twist.angular
            st['linear_velocity'] = (lin.x, lin.y, lin.z)
            st['angular_velocity'] = (ang.x, ang.y, ang.z)
        elif role == 'pressure':
            st['pressure'] = msg.fluid_pressure
        elif role == 'volume':
            st['volume'] = msg.data
    if inexact:
        rec.problems.append(f'{inexact} message time(s) are not on a frame of dt = {dt!r} s '
                            '(wrong solver.dt in the params?)')
    return rec


def command_schedule(records, dt: float, roles: dict | None = None) -> list[Command]:
    """The recorded commands with the frame after which each was applied, in order.

    ``records`` as for ``parse_recording``; ``roles`` defaults to matching topic names by suffix.
    A command in segment s at frame k acts on the step k -> k + 1 of that segment."""
    records = list(records)
    if roles is None:
        from .plot import topic_roles
        roles = topic_roles({topic for topic, _, _ in records})
    rec = parse_recording(records, dt, roles)
    return [c for s in rec.segments for c in s.commands]


def state_values(st) -> dict:
    """The quantities the node publishes, from a solver BalloonState, as the node converts them
    (float() of each component)."""
    return {
        'position': tuple(float(c) for c in st.com),
        'orientation': tuple(float(c) for c in st.orientation),
        'linear_velocity': tuple(float(c) for c in st.linear_velocity),
        'angular_velocity': tuple(float(c) for c in st.angular_velocity),
        'pressure': float(st.pressure),
        'volume': float(st.volume),
    }


class _FrameError(ValueError):
    pass


def apply_command(sim, role: str, msg, frame_id: str = 'world',
                  child_frame_id: str = 'balloon') -> str | None:
    """Apply one recorded command to ``sim`` exactly as node.py's callbacks do (including its
    sim.state() calls for world-frame commands); returns the reason if it was rejected."""
    from solver import CommandError

    from . import messages as M

    def kind(frame):
        if frame in ('', child_frame_id):
            return 'body'
        if frame == frame_id:
            return 'world'
        raise _FrameError(f"frame_id '{frame}' is neither the body frame nor the world frame")

    try:
        if role == 'inflate':
            sim.inflate(msg.data)
        elif role == 'release':
            sim.open_outlet(msg.data)
        elif role == 'outlet':
            p = np.array([msg.point.x, msg.point.y, msg.point.z], dtype=np.float64)
            if kind(msg.header.frame_id) == 'world':
                if not np.all(np.isfinite(p)):
                    raise CommandError(f'outlet point must be finite, got {p.tolist()}')
                p = M.world_to_body(sim.state(), p)
            sim.set_outlet_point(p)
        elif role == 'outlet_direction':
            d = np.array([msg.vector.x, msg.vector.y, msg.vector.z], dtype=np.float64)
            if not np.all(np.isfinite(d)):
                raise CommandError(f'jet direction must be finite, got {d.tolist()}')
            if kind(msg.header.frame_id) == 'world':
                d = M.quat_rotate_inverse(sim.state().orientation, d)
            sim.set_jet_direction(None if np.linalg.norm(d) < 1e-12 else d)
        else:
            raise ValueError(f'unknown command role {role!r}')
    except (CommandError, _FrameError) as e:
        return str(e)
    return None


@dataclass
class ParamChange:
    """A parameter update logged by the node (metadata record with 'log_time_ns')."""
    log_time_ns: int
    values: dict


@dataclass
class ResimInfo:
    frames: int = 0
    segments: int = 0
    rejected: int = 0
    diverged: str = ''
    device: str = ''
    warnings: list = field(default_factory=list)


def _sim_keys():
    from . import params as P
    return {s.name for s in P.sim_specs()}


def resimulate(recording: Recording, values: dict, *, device: str | None = None,
               param_changes=(), make_sim=None, progress=None) -> tuple[dict, ResimInfo]:
    """Run a fresh solver through the recorded commands; returns ({(segment, frame): state
    quantities} at every frame where the node published a state, ResimInfo).

    :param values: the node's flat parameter values at start-up (``stored_values``).
    :param device: solver.device to use instead of the recorded one.
    :param param_changes: ``ParamChange``s (forces.wind is applied at its frame, other solver
        parameters at the next reset, as the node does).
    :param make_sim: factory cfg -> simulator (default ``solver.make_simulator``); the node's
        reset rebuilds with ``make_sim(cfg, mesh)``.
    """
    from solver import DivergenceError, make_simulator

    from . import params as P
    make_sim = make_sim or make_simulator
    values = dict(values)
    if device:
        values['solver.device'] = device
    sim_keys = _sim_keys()
    live = set(P.LIVE_SIM) | set(P.READ_ONLY_SIM)
    changes = sorted(param_changes, key=lambda c: c.log_time_ns)
    built = dict(values)  # values the current solver was built with
    out: dict = {}
    info = ResimInfo(segments=len(recording.segments))
    sim = None
    total = max(recording.frames, 1)
    done = 0
    dt_ns_frac = Fraction(recording.dt) * NS_PER_S
    for seg in recording.segments:
        if sim is None:
            sim = make_sim(P.sim_config_from_values(values))
            info.device = str(getattr(sim, 'device', ''))
        else:  # the node's reset service
            pending = [k for k in sim_keys - live if built.get(k) != values.get(k)]
            if pending:
                sim = make_sim(P.sim_config_from_values(values), sim.mesh)
                built = dict(values)
            else:
                sim.reset()
            sim.set_wind(values['forces.wind'])
        by_frame: dict[int, list] = {}
        for c in seg.commands:
            by_frame.setdefault(c.frame, []).append(c)
        for c in changes:  # parameter updates inside this segment (between its frames)
            if seg.start_log_ns <= c.log_time_ns and (
                    seg.index + 1 >= len(recording.segments)
                    or c.log_time_ns < recording.segments[seg.index + 1].start_log_ns):
                k = round(Fraction(c.log_time_ns - seg.offset_ns) / dt_ns_frac)
                by_frame.setdefault(k, []).append(c)

        def publish(k):
            if k in seg.state_frames:
                out[(seg.index, k)] = state_values(sim.state())

        publish(0)
        for k in range(seg.last_frame + 1):
            for c in by_frame.get(k, ()):
                if isinstance(c, ParamChange):
                    old_wind, old_mesh = values.get('forces.wind'), values.get('mesh.path')
                    values.update(c.values)
                    if values.get('forces.wind') != old_wind:
                        sim.set_wind(values['forces.wind'])
                    if values.get('mesh.path') != old_mesh and hasattr(sim, 'remeshed'):
                        sim = sim.remeshed(values['mesh.path'])  # as the node does (live parameter)
                        built['mesh.path'] = values['mesh.path']
                    continue
                if apply_command(sim, c.role, c.msg, values.get('frame_id', 'world'),
                                 values.get('child_frame_id', 'balloon')) is not None:
                    info.rejected += 1
            if k == seg.last_frame:
                break
            try:
                sim.step()
            except DivergenceError as e:
                info.diverged = f'segment {seg.index} frame {k}: {e}'
                break
            info.frames += 1
            done += 1
            publish(k + 1)
            if progress is not None:
                progress.update(done / total)
    if progress is not None:
        progress.close()
    return out, info


@dataclass
class Comparison:
    deviations: dict  # quantity -> largest |recorded - resimulated| (inf: NaN vs number)
    worst: dict  # quantity -> (segment, frame) of that deviation
    compared: int  # states (frames) compared
    values: int  # numbers compared
    missing: list  # (segment, frame, quantity) recorded but not resimulated
    first_difference: tuple | None  # (segment, frame) of the first non-identical value
    identical: bool

    def report(self, dt: float | None = None, segment_offsets: dict | None = None) -> str:
        lines = [f'compared {self.values} values at {self.compared} recorded states']
        for q, d in self.deviations.items():
            unit = QUANTITIES.get(q, '')
            where = ''
            if d and self.worst.get(q) and dt:
                s, k = self.worst[q]
                where = f'  (worst at segment {s}, t = {k * dt:.4f} s)'
            lines.append(f'  {q:<17} max |deviation| {d:.6g}{" " + unit if unit else ""}{where}')
        if self.missing:
            s, k, q = self.missing[0]
            lines.append(f'  {len(self.missing)} recorded value(s) had no resimulated state '
                         f'(first: segment {s} frame {k} {q})')
        if self.identical:
            lines.append('IDENTICAL')
        else:
            first = ''
            if self.first_difference and dt:
                s, k = self.first_difference
                first = f' (first difference at segment {s}, t = {k * dt:.4f} s)'
            lines.append('DIFFERENT' + first)
        return '\n'.join(lines)


def _bits(v) -> bytes:
    return np.asarray(v, dtype=np.float64).tobytes()


def compare_states(recorded: dict, resimulated: dict) -> Comparison:
    """Compare {(segment, frame): {quantity: value}} maps; identical means every recorded value
    has a resimulated one with the very same float64 bits."""
    dev = {q: 0.0 for q in QUANTITIES}
    worst: dict = {}
    missing = []
    first = None
    n_values = 0
    seen_q = set()
    for key in sorted(recorded):
        rec = recorded[key]
        sim = resimulated.get(key)
        for q, a in rec.items():
            seen_q.add(q)
            if sim is None or q not in sim:
                missing.append((*key, q))
                continue
            b = sim[q]
            n_values += np.size(a)
            if _bits(a) == _bits(b):
                continue
            if first is None or key < first:
                first = key
            x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
            with np.errstate(invalid='ignore'):
                diff = np.abs(x - y)
            diff = np.where(np.isnan(x) & np.isnan(y), 0.0, np.where(np.isnan(diff), np.inf, diff))
            d = float(np.max(diff))
            if d >= dev.get(q, 0.0):
                dev[q] = d
                worst[q] = key
    dev = {q: d for q, d in dev.items() if q in seen_q}
    identical = not missing and first is None and bool(recorded)
    return Comparison(dev, worst, len(recorded), n_values, missing, first, identical)


# =================================================================================================
# Bag side of the resimulation
# =================================================================================================
def params_history(reader) -> list[dict]:
    """Every 'balloon_sim_ros/params' metadata record of the bag, in file order (the node
    writes one at start-up and one after each parameter change; the reader keeps only the
    last).  A file cut short is scanned up to the cut."""
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader
    out: list[dict] = []
    for f in reader.files:
        try:
            fh = open(f.path, 'rb')
        except OSError:
            continue
        with fh:
            records: list[dict] = []
            try:
                if not f.truncated:
                    from mcap.reader import SeekingReader
                    records = [m.metadata for m in SeekingReader(fh).iter_metadata()
                               if m.name == PARAMS_METADATA]
                else:
                    raise EOFError
            except Exception:
                records = []
                fh.seek(0)
                try:
                    for r in StreamReader(fh, emit_chunks=True).records:
                        if isinstance(r, Metadata) and r.name == PARAMS_METADATA:
                            records.append(r.metadata)
                except Exception:
                    pass  # the cut: keep what came before it
            out += records
    if not out:
        md = reader.metadata().get(PARAMS_METADATA)
        if md:
            out = [md]
    return out


def _resolve_mesh_path(values: dict, bag: Path) -> None:
    path = str(values.get('mesh.path', ''))
    if not path or path.startswith('icosphere:') or Path(path).expanduser().exists():
        return
    for base in (Path(__file__).resolve().parents[1], bag.resolve().parent,
                 bag.resolve().parent.parent):
        candidate = base / path
        if candidate.exists():
            values['mesh.path'] = str(candidate)
            return


def _start_values(history: list[dict]) -> tuple[dict, list[ParamChange], list[str]]:
    """Start-up values (over the node's defaults), timed later changes, warnings."""
    from . import params as P
    if not history or 'params_yaml' not in history[0]:
        raise CliError(f'the bag has no {PARAMS_METADATA} metadata (params_yaml): it was not '
                       'recorded by balloon_sim, so it cannot be resimulated')
    start = {**P.default_values(), **values_from_params_yaml(history[0]['params_yaml'])}
    changes, warnings = [], []
    relevant = _sim_keys() | {'frame_id', 'child_frame_id'}
    previous = start
    untimed = set()
    for rec in history[1:]:
        if 'params_yaml' not in rec:
            continue
        vals = {**previous, **values_from_params_yaml(rec['params_yaml'])}
        diff = sorted(k for k in relevant if vals.get(k) != previous.get(k))
        if diff:
            if 'log_time_ns' in rec:
                changes.append(ParamChange(int(rec['log_time_ns']), {k: vals[k] for k in diff}))
            else:
                untimed.update(diff)
        previous = vals
    if untimed:
        warnings.append(f'parameters changed during the recording ({", ".join(sorted(untimed))}) '
                        "but the bag does not say when; resimulating with the start-up values")
    return start, changes, warnings


def resimulate_bag(bag, *, device=None, salvage=False, namespace=None, progress=None,
                   out=None) -> int:
    """The --resimulate command: 0 if IDENTICAL, 1 if different."""
    import solver
    out = out or sys.stdout
    reader = open_bag_cli(bag, salvage)
    history = params_history(reader)
    values, changes, warnings = _start_values(history)
    _resolve_mesh_path(values, Path(bag))
    try:
        dt = float(values['solver.dt'])
    except (KeyError, TypeError, ValueError):
        raise CliError('the stored parameters have no valid solver.dt') from None
    roles = roles_of_bag(reader, namespace)
    topics = [t for t, r in roles.items() if r != 'mesh']
    if not any(r in ('pose', 'pressure', 'volume', 'twist') for r in roles.values()):
        raise CliError(f'{reader.files[0].path}: no recorded pose, twist, pressure or volume '
                       'to compare with')
    first, last = bag_span(reader)
    prog = Progress('reading bag', bool(progress))
    span = max(last - first, 1)

    def records():
        for topic, msg, t in reader.decoded(topics):
            prog.update((t - first) / span)
            yield topic, msg, t
    rec = parse_recording(records(), dt, roles)
    prog.close()
    if not rec.segments:
        raise CliError(f'{reader.files[0].path}: the bag holds no balloon_sim messages')
    for w in warnings + rec.problems:
        print(f'warning: {w}', file=sys.stderr)
    try:
        resim, info = resimulate(rec, values, device=device, param_changes=changes,
                                 progress=Progress('resimulating', bool(progress)))
    except (solver.ConfigError, solver.MeshError) as e:
        raise CliError(f'cannot rebuild the solver from the stored parameters: {e}') from None
    except RuntimeError as e:  # e.g. a cuda device that is not there
        raise CliError(f'cannot run the solver: {e}') from None
    mesh = values.get('mesh.path')
    print(f'resimulated {info.frames} frames in {info.segments} segment(s) on '
          f'{info.device or values.get("solver.device")} (mesh {mesh}, dt {dt:.6g} s'
          f'{", fidelity " + str(values["solver.fidelity"]) if "solver.fidelity" in values else ""});'
          f' {sum(len(s.commands) for s in rec.segments)} commands'
          + (f' ({info.rejected} rejected, as by the node)' if info.rejected else ''), file=out)
    if info.diverged:
        print(f'warning: the resimulation diverged at {info.diverged}', file=sys.stderr)
    cmp = compare_states(rec.recorded_states(), resim)
    print(cmp.report(dt), file=out)
    return 0 if cmp.identical else 1


# =================================================================================================
# Replay over DDS
# =================================================================================================
def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _match(topic: str, wanted: str) -> bool:
    w = wanted if wanted.startswith('/') else '/' + wanted
    return topic == w or topic.endswith(w)


def replay_bag(bag, *, rate=1.0, loop=False, topics=None, start=0.0, delay=1.0,
               wait_subscribers=0.0, salvage=False, ros_args=None, quiet=False) -> int:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    if not (rate > 0 and math.isfinite(rate)):
        raise CliError(f'--rate must be a positive number, got {rate}')
    if not (start >= 0 and math.isfinite(start)):
        raise CliError(f'--start must be >= 0 s, got {start}')
    reader = open_bag_cli(bag, salvage)
    available = reader.topics()
    clock_topic = next((t for t in sorted(available, key=lambda t: (t != '/clock', t))
                        if t == '/clock' or t.endswith('/clock')), None)
    chosen = dict(available)
    if topics:
        unknown = [w for w in topics if not any(_match(t, w) for t in available)]
        if unknown:
            raise CliError(f'{bag}: no topic matches {", ".join(unknown)} (the bag has '
                           f'{", ".join(sorted(available))})')
        chosen = {t: ty for t, ty in available.items()
                  if any(_match(t, w) for w in topics) or t == clock_topic}
    if not any(f.chunks for f in reader.files):
        raise CliError(f'{bag}: the bag holds no messages')
    first, last = bag_span(reader)
    start_ns = first + int(round(start * NS_PER_S))
    if start_ns > last:
        raise CliError(f'--start {start:g} s is past the end of the bag ({(last - first) / 1e9:.3f} s)')

    rclpy.init(args=ros_args or ['balloon_replay'], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('balloon_replay')
    # Explicit handlers: a shell's background job starts with SIGINT ignored.
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, _raise_interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    count = passes = 0
    t_wall0 = time.monotonic()
    interrupted = False
    pubs = {}
    try:
        for topic, type_name in chosen.items():
            try:
                cls = msg_class(type_name)
            except CliError as e:
                print(f'warning: skipping {topic}: {e}', file=sys.stderr)
                continue
            if topic == clock_topic:
                qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
            elif type_name == 'visualization_msgs/msg/Marker':
                qos = QoSProfile(depth=5)
            else:
                qos = QoSProfile(depth=50)
            pubs[topic] = node.create_publisher(cls, topic, qos)
        synth_clock = None
        if clock_topic is None:
            synth_clock = node.create_publisher(
                Clock, '/clock', QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        if wait_subscribers > 0:
            deadline = time.monotonic() + wait_subscribers
            waiting = [p for t, p in pubs.items() if t != clock_topic]
            while time.monotonic() < deadline and not all(p.get_subscription_count() for p in waiting):
                time.sleep(0.02)
        if delay > 0:
            time.sleep(delay)
        if not quiet:
            print(f'replaying {len(pubs)} topic(s) from {bag} at rate {rate:g}'
                  + (' (looping)' if loop else ''), flush=True)
        t_wall0 = time.monotonic()
        while True:
            wall0, log0 = time.monotonic(), None
            last_clock = -1
            for topic, _, data, t in reader.messages(list(pubs), start_ns=start_ns):
                if log0 is None:
                    log0 = t
                target = wall0 + (t - log0) / NS_PER_S / rate
                now = time.monotonic()
                while now < target:
                    time.sleep(min(target - now, 0.05))
                    now = time.monotonic()
                pubs[topic].publish(data)
                count += 1
                if synth_clock is not None and t != last_clock:
                    sec, nanosec = divmod(t, NS_PER_S)
                    m = Clock()
                    m.clock.sec, m.clock.nanosec = int(sec), int(nanosec)
                    synth_clock.publish(m)
                    last_clock = t
            passes += 1
            if not loop or log0 is None:
                break
        for topic, p in pubs.items():  # let reliable subscribers get the tail
            if topic != clock_topic:
                p.wait_for_all_acked(Duration(seconds=0.5))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        node.destroy_node()
        rclpy.try_shutdown()
    if not quiet:
        print(f'{"stopped after" if interrupted else "replayed"} {count} messages in '
              f'{time.monotonic() - t_wall0:.2f} s ({passes} complete pass'
              f'{"es" if passes != 1 else ""})', flush=True)
    return 0


def _main(argv) -> int:
    if argv is None:
        argv = sys.argv[1:]
    argv = list(argv)
    ros_args = None
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        ros_args = ['balloon_replay'] + argv[i:]
        argv = argv[:i]
    ap = argparse.ArgumentParser(
        prog='balloon_replay', description=__doc__.split('\n\n')[0],
        epilog='ROS arguments go after --ros-args (e.g. --ros-args -r __ns:=/b1).')
    ap.add_argument('bag', help='bag directory (or .mcap file) recorded by balloon_sim')
    ap.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default 1)')
    ap.add_argument('--loop', action='store_true', help='play again from the start at the end')
    ap.add_argument('--topics', nargs='+', metavar='T', help='only these topics (suffix match); '
                    '/clock is always published')
    ap.add_argument('--start', type=float, default=0.0, metavar='S',
                    help='skip the first S seconds of the bag')
    ap.add_argument('--delay', type=float, default=1.0,
                    help='wall seconds to wait before the first message (DDS discovery; default 1)')
    ap.add_argument('--wait-subscribers', type=float, default=0.0, metavar='SECONDS',
                    help='first wait up to this long until every topic has a subscriber')
    ap.add_argument('--resimulate', action='store_true',
                    help='rerun the solver on the recorded commands and compare (no DDS)')
    ap.add_argument('--device', help='solver device for --resimulate (default: the recorded one)')
    ap.add_argument('--namespace', help='namespace of the balloon topics (if several)')
    ap.add_argument('--salvage', action='store_true',
                    help='use the complete part of a truncated or corrupt bag')
    ap.add_argument('--progress', action='store_true', help='progress bars on stderr')
    ap.add_argument('-q', '--quiet', action='store_true')
    args = ap.parse_args(argv)
    if args.resimulate:
        _quiet_warp()
        return resimulate_bag(args.bag, device=args.device, salvage=args.salvage,
                              namespace=args.namespace, progress=args.progress)
    return replay_bag(args.bag, rate=args.rate, loop=args.loop, topics=args.topics,
                      start=args.start, delay=args.delay, wait_subscribers=args.wait_subscribers,
                      salvage=args.salvage, ros_args=ros_args, quiet=args.quiet)


def _quiet_warp():
    import os
    try:
        import warp as wp
    except ImportError:
        return
    if not os.environ.get('BALLOON_SIM_WARP_VERBOSE'):
        if hasattr(wp, 'LOG_WARNING'):
            wp.config.log_level = wp.LOG_WARNING
        wp.config.quiet = True


def main(argv=None) -> int:
    return run_cli(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
