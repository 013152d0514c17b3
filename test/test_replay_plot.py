"""balloon_replay / balloon_plot / balloon_render on a synthetic bag, without the node.

The bag is made here exactly as node.py records one (same topics and types under a namespace,
log time = bag offset + sim time, commands logged at the frame after which they act, a reset,
the params metadata), from a real solver run on a coarse mesh.  The fake node below mirrors
node.py's publishing and command handling independently of replay.py, so resimulating the bag
checks replay.py against the node's recording conventions.
"""
import os

# Hard rule: DDS stays on this host, in a domain of this test session (conftest may have set it).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
os.environ.pop('ROS_LOCALHOST_ONLY', None)

import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import deque  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import rclpy  # noqa: E402
from geometry_msgs.msg import Point, PointStamped, PoseStamped, Vector3Stamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import FluidPressure  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from conftest import child_env  # noqa: E402  (the node tests' child environment)

from balloon_sim_ros import messages as M  # noqa: E402
from balloon_sim_ros import params as P  # noqa: E402
from balloon_sim_ros import plot, render, replay  # noqa: E402
from balloon_sim_ros.bag import BagWriter, open_bag  # noqa: E402
from balloon_sim_ros.cdr import triangle_list_marker_cdr  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
NS = '/replay_test'
SCENE = {
    'mesh.path': 'icosphere:3', 'mesh.size': 0.12, 'solver.device': 'cpu',
    'solver.substeps': 2, 'solver.iterations': 5, 'real_time_factor': 0.0,
    'publish_rate': 30.0, 'mesh_rate': 10.0, 'trail_length': 50,
}
TYPES = {
    'pose': 'geometry_msgs/msg/PoseStamped', 'twist': 'geometry_msgs/msg/TwistStamped',
    'pressure': 'sensor_msgs/msg/FluidPressure', 'volume': 'std_msgs/msg/Float64',
    'mesh': 'visualization_msgs/msg/Marker', 'markers': 'visualization_msgs/msg/MarkerArray',
    'clock': 'rosgraph_msgs/msg/Clock', 'inflate': 'std_msgs/msg/Float64',
    'release': 'std_msgs/msg/Float64', 'outlet': 'geometry_msgs/msg/PointStamped',
    'outlet_direction': 'geometry_msgs/msg/Vector3Stamped',
}
WAIT = 30.0


def _next_tick(previous_target, now_ns, rate_hz):
    period = max(1, round(M.NS_PER_S / rate_hz))
    target = previous_target + period
    return target if target > now_ns else now_ns + period


class FakeNode:
    """What node.py does on publish / command / reset, recording into a bag (no DDS)."""

    def __init__(self, path, tamper=None, chunk_bytes=4 << 20):
        import warp as wp
        wp.config.quiet = True
        wp.config.log_level = getattr(wp, 'LOG_WARNING', 30)
        from solver import make_simulator
        self.values = {**P.default_values(), **SCENE, 'record': str(path)}
        self.sim = make_simulator(P.sim_config_from_values(self.values))
        self.dt = self.sim.cfg.solver.dt
        self.bag = BagWriter(path, chunk_seconds=0.2, chunk_bytes=chunk_bytes)
        self.topic = {r: (('/clock' if r == 'clock' else f'{NS}/{r}')) for r in TYPES}
        for role, type_name in TYPES.items():
            self.bag.register(self.topic[role], type_name,
                              {'reliability': 'best_effort'} if role == 'clock' else None)
        self.bag.add_metadata('balloon_sim_ros/params', {
            'node': f'{NS}/balloon_sim', 'params_yaml': P.params_yaml(self.values, 'balloon_sim')})
        self.tamper = tamper or {}
        self.frame, self.offset, self.segment = 0, 0, 0
        self.next_state = self.next_mesh = 0
        self.trail = deque(maxlen=self.values['trail_length'])
        self.log = []  # (segment, frame, role, accepted)
        self.recorded = {'pressure': [], 'pose': [], 'mesh': [], 'clock': []}
        self.publish_all(force=True)

    @property
    def stamp(self):
        return M.sim_time_ns(self.frame, self.dt)

    def write(self, role, data):
        self.bag.write(self.topic[role], TYPES[role], data, self.offset + self.stamp)

    def publish_all(self, force=False):
        ns = self.stamp
        self.write('clock', serialize_message(M.clock(ns)))
        self.recorded['clock'].append(ns)
        if force or ns >= self.next_state:
            self.next_state = _next_tick(self.next_state, ns, self.values['publish_rate'])
            st = self.sim.state()
            self.trail.append(np.array(st.com))
            if (self.segment, self.frame) in self.tamper:
                st.pressure += self.tamper[(self.segment, self.frame)]
            msgs = {'pose': M.pose_stamped(st, ns, 'world'), 'twist': M.twist_stamped(st, ns, 'world'),
                    'pressure': M.fluid_pressure(st, ns, 'balloon'), 'volume': M.volume(st)}
            for role, msg in msgs.items():
                self.write(role, serialize_message(msg))
            self.write('markers', M.marker_array_cdr(st, ns, 'world', self.trail, outlet_diameter=0.012))
            self.recorded['pressure'].append(msgs['pressure'].fluid_pressure)
            p = msgs['pose'].pose.position
            self.recorded['pose'].append((p.x, p.y, p.z))
        if force or ns >= self.next_mesh:
            self.next_mesh = _next_tick(self.next_mesh, ns, self.values['mesh_rate'])
            sec, nanosec = divmod(ns, M.NS_PER_S)
            data = triangle_list_marker_cdr(
                stamp_sec=sec, stamp_nanosec=nanosec, frame_id='world', ns='balloon_mesh', id=0,
                vertices=self.sim.vertices(), triangles=self.sim.mesh.faces,
                color=(0.95, 0.35, 0.35, 0.85))
            self.write('mesh', data)
            self.recorded['mesh'].append(data)

    def step(self, n=1):
        for _ in range(n):
            self.sim.step()
            self.frame += 1
            self.publish_all()

    def command(self, role, msg):
        """node.py's _command: record, then apply (a rejected command changes nothing)."""
        from solver import CommandError
        self.write(role, serialize_message(msg))
        try:
            if role == 'inflate':
                self.sim.inflate(msg.data)
            elif role == 'release':
                self.sim.open_outlet(msg.data)
            elif role == 'outlet':
                p = np.array([msg.point.x, msg.point.y, msg.point.z])
                if msg.header.frame_id == 'world':
                    p = M.world_to_body(self.sim.state(), p)
                self.sim.set_outlet_point(p)
            elif role == 'outlet_direction':
                d = np.array([msg.vector.x, msg.vector.y, msg.vector.z])
                if msg.header.frame_id == 'world':
                    d = M.quat_rotate_inverse(self.sim.state().orientation, d)
                self.sim.set_jet_direction(d if np.linalg.norm(d) > 1e-12 else None)
            ok = True
        except CommandError:
            ok = False
        self.log.append((self.segment, self.frame, role, ok))

    def set_param(self, name, value, timed=True):
        """node.py's parameter callbacks: wind at once, other solver parameters at the next
        reset; the params metadata is stored again (with its log time if ``timed``)."""
        self.values[name] = value
        if name == 'forces.wind':
            self.sim.set_wind(value)
        elif name == 'mesh.path':
            self.sim = self.sim.remeshed(value)  # live: the same balloon on another mesh
        else:
            self.pending = True
        meta = {'node': f'{NS}/balloon_sim', 'params_yaml': P.params_yaml(self.values, 'balloon_sim')}
        if timed:
            meta['log_time_ns'] = str(self.offset + self.stamp)
        self.bag.add_metadata('balloon_sim_ros/params', meta)

    def reset(self):
        if getattr(self, 'pending', False):
            from solver import make_simulator
            self.sim = make_simulator(P.sim_config_from_values(self.values), self.sim.mesh)
            self.pending = False
        else:
            self.sim.reset()
        self.sim.set_wind(self.values['forces.wind'])
        self.offset += self.stamp
        self.frame, self.segment = 0, self.segment + 1
        self.next_state = self.next_mesh = 0
        self.trail.clear()
        self.publish_all(force=True)

    def close(self):
        self.bag.close()


def make_bag(path, tamper=None, chunk_bytes=4 << 20) -> FakeNode:
    """~1.3 s of sim: inflate, stop, move the outlet (world frame), turn the jet, release,
    a reset, inflate again; one rejected command."""
    n = FakeNode(path, tamper, chunk_bytes)
    n.command('inflate', Float64(data=0.02))
    n.command('inflate', Float64(data=-1.0))  # rejected by the solver
    n.step(30)
    n.command('inflate', Float64(data=0.0))
    n.step(2)
    x = n.sim.vertices()
    side = x[int(np.argmax(x[:, 0]))] + np.array([0.002, 0.0, 0.0])  # next to the surface
    n.command('outlet', PointStamped(header=M.header(0, 'world'),
                                     point=Point(x=float(side[0]), y=float(side[1]), z=float(side[2]))))
    n.command('outlet_direction', Vector3Stamped(header=M.header(0, 'balloon')))  # zero: normal
    n.step(1)
    d = Vector3Stamped(header=M.header(0, 'world'))
    d.vector.x, d.vector.y = 0.3, 1.0
    n.command('outlet_direction', d)
    n.command('release', Float64(data=1.0))
    n.step(25)
    n.reset()
    n.command('inflate', Float64(data=0.03))
    n.step(15)
    n.close()
    return n


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('replay') / 'run'
    node = make_bag(path)
    return path, node


@pytest.fixture(scope='module')
def decoded(bag):
    path, _ = bag
    return list(open_bag(path).decoded())


# ---- pure functions ---------------------------------------------------------------------------
def test_command_schedule_matches_the_frames_the_node_applied(bag, decoded):
    _, node = bag
    sched = replay.command_schedule(decoded, node.dt)
    assert [(c.segment, c.frame, c.role) for c in sched] == [e[:3] for e in node.log]
    assert [c.frame for c in sched] == [0, 0, 30, 32, 32, 33, 33, 0]
    assert sched[-1].segment == 1 and sched[0].msg.data == 0.02


def test_parse_recording_finds_the_reset_and_the_states(bag, decoded):
    _, node = bag
    roles = plot.topic_roles({t for t, _, _ in decoded}, NS)
    rec = replay.parse_recording(decoded, node.dt, roles)
    assert [s.last_frame for s in rec.segments] == [58, 15] and not rec.problems
    assert rec.segments[1].offset_ns == M.sim_time_ns(58, node.dt)
    states = rec.recorded_states()
    assert len(states) == len(node.recorded['pressure'])
    assert [v['pressure'] for _, v in sorted(states.items())] == node.recorded['pressure']
    assert set(states[(0, 2)]) == set(replay.QUANTITIES)


def test_compare_states_reports_the_deviation():
    a = {(0, 0): {'pressure': 101325.0, 'position': (0.0, 0.0, 1.0)},
         (0, 2): {'pressure': 101400.0, 'volume': 1e-3}}
    same = {k: dict(v) for k, v in a.items()}
    c = replay.compare_states(a, same)
    assert c.identical and 'IDENTICAL' in c.report(1 / 60)
    off = {k: dict(v) for k, v in a.items()}
    off[(0, 2)]['pressure'] = np.nextafter(101400.0, 2e5)  # one ulp
    off[(0, 0)]['position'] = (0.0, 0.0, 1.0 + 1e-9)
    c = replay.compare_states(a, off)
    assert not c.identical and c.first_difference == (0, 0)
    assert c.deviations['pressure'] == np.nextafter(101400.0, 2e5) - 101400.0
    assert c.deviations['position'] == pytest.approx(1e-9) and c.deviations['volume'] == 0.0
    assert 'DIFFERENT' in c.report(1 / 60)
    c = replay.compare_states(a, {(0, 0): a[(0, 0)]})
    assert not c.identical and len(c.missing) == 2


# ---- resimulation -----------------------------------------------------------------------------
def test_resimulate_is_identical(bag, capsys):
    path, _ = bag
    rc = replay.main([str(path), '--resimulate', '--device', 'cpu'])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert 'IDENTICAL' in out and '2 segment(s)' in out and '1 rejected' in out
    assert 'pressure          max |deviation| 0 Pa' in out


def test_resimulate_reports_a_tampered_value(tmp_path, capsys):
    make_bag(tmp_path / 'tampered', tamper={(0, 20): 0.5})
    rc = replay.main([str(tmp_path / 'tampered'), '--resimulate', '--device', 'cpu'])
    out = capsys.readouterr().out
    assert rc == 1, out
    assert 'DIFFERENT (first difference at segment 0, t = 0.3333 s)' in out
    line = next(ln for ln in out.splitlines() if ln.strip().startswith('pressure'))
    assert 'max |deviation| 0.5 Pa' in line
    assert 'position          max |deviation| 0 m' in out


@pytest.mark.parametrize('timed', [True, False])
def test_resimulate_follows_timed_parameter_changes(tmp_path, capsys, timed):
    """Wind (live) and shell.mass (at the next reset) changed mid-run: exact only when the
    params metadata says when (log_time_ns); else a warning and the start-up values."""
    n = FakeNode(tmp_path / 'params')
    n.command('inflate', Float64(data=0.02))
    n.step(10)
    n.set_param('forces.wind', [0.5, 0.0, 0.2], timed)
    n.step(10)
    n.set_param('shell.mass', 0.004, timed)
    n.step(4)
    n.reset()
    n.command('inflate', Float64(data=0.02))
    n.step(8)
    n.close()
    rc = replay.main([str(tmp_path / 'params'), '--resimulate', '--device', 'cpu'])
    cap = capsys.readouterr()
    if timed:
        assert rc == 0 and 'IDENTICAL' in cap.out, cap.out + cap.err
    else:
        assert rc == 1 and 'DIFFERENT (first difference at segment 0, t = 0.2000 s)' in cap.out
        assert 'forces.wind, shell.mass' in cap.err and 'does not say when' in cap.err


def test_resimulate_follows_a_mid_run_resolution_switch(tmp_path, capsys):
    """mesh.path changed while the balloon flies (the node remeshes, keeping its state): the
    resimulation does the same at the same frame and reproduces the run bit for bit."""
    n = FakeNode(tmp_path / 'remesh')
    n.command('inflate', Float64(data=0.02))
    n.step(10)
    n.set_param('mesh.path', 'icosphere:4')
    n.step(8)
    n.close()
    rc = replay.main([str(tmp_path / 'remesh'), '--resimulate', '--device', 'cpu'])
    cap = capsys.readouterr()
    assert rc == 0 and 'IDENTICAL' in cap.out, cap.out + cap.err


# ---- plot and render ----------------------------------------------------------------------------
def test_plot_writes_the_charts(bag, tmp_path, capsys):
    path, _ = bag
    rc = plot.main([str(path), '-o', str(tmp_path / 'plots'), '--progress'])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    names = {'pressure_volume.png', 'speed.png', 'trajectory.png', 'surface_points.png'}
    assert {p.name for p in (tmp_path / 'plots').iterdir()} == names
    for name in names:
        assert (tmp_path / 'plots' / name).stat().st_size > 15_000
    assert 'reading bag [' in cap.err and '100%' in cap.err
    s = plot.read_series(open_bag(path))
    assert len(s.tracked_index) == 4 and len(set(s.tracked_index)) == 4
    n_mesh = len(bag[1].recorded['mesh'])
    assert len(s.mesh_t) == n_mesh and np.asarray(s.tracked).shape == (n_mesh, 4, 3)
    assert len(s.resets) == 1 and len(s.commands) == 5


def test_render_writes_frames(bag, tmp_path, capsys):
    path, _ = bag
    rc = render.main([str(path), '-o', str(tmp_path / 'frames'), '--size', '400'])
    assert rc == 0, capsys.readouterr().err
    frames = sorted((tmp_path / 'frames').glob('frame_*.png'))
    assert len(frames) == 4 and all(f.stat().st_size > 10_000 for f in frames)
    rc = render.main([str(path), '-o', str(tmp_path / 'one'), '--times', '0.5', '--size', '300'])
    assert rc == 0 and [f.name for f in (tmp_path / 'one').iterdir()] == ['frame_0000.500s.png']


def test_render_mesh_png_shades_the_mesh(tmp_path):
    import matplotlib.image as mpimg
    import trimesh
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.1)
    out = render.render_mesh_png(sphere.vertices, sphere.faces, tmp_path / 'ball.png',
                                 outlet=sphere.vertices[np.argmin(sphere.vertices[:, 2])],
                                 title='ball', size_px=300, show_axes=False)
    img = mpimg.imread(out)[..., :3]
    h, w = img.shape[:2]
    centre = img[h // 2 - 20:h // 2 + 20, w // 2 - 20:w // 2 + 20]
    assert centre[..., 0].mean() > centre[..., 2].mean() + 0.2  # the red balloon
    lum = img.mean(axis=2)[img.mean(axis=2) < 0.97]  # drawn pixels: a range of shades
    assert lum.size > 0.1 * h * w and lum.std() > 0.05


def test_viewer_configs_show_the_node_topics():
    import json
    import yaml
    rviz = yaml.safe_load((REPO / 'config' / 'balloon.rviz').read_text())
    vm = rviz['Visualization Manager']
    assert vm['Global Options']['Fixed Frame'] == 'world'
    shown = {d['Class'].split('/')[-1]: d['Topic']['Value'] for d in vm['Displays'] if 'Topic' in d}
    assert shown == {'Marker': '/mesh', 'MarkerArray': '/markers', 'Pose': '/pose'}
    fox = json.loads((REPO / 'config' / 'foxglove_layout.json').read_text())
    panels = fox['configById']
    assert {'/mesh', '/markers'} <= set(panels['3D!balloon']['topics'])
    paths = {p['value'] for k, v in panels.items() if k.startswith('Plot!') for p in v['paths']}
    assert {'/pressure.fluid_pressure', '/volume.data',
            '/studio_script/balloon_speed.angular_speed'} <= paths
    used = set()

    def walk(node):
        if isinstance(node, str):
            used.add(node)
        else:
            walk(node['first'])
            walk(node['second'])
    walk(fox['layout'])
    assert used == set(panels)
    assert 'export const output = "/studio_script/balloon_speed"' in \
        fox['userNodes']['balloon_speed']['sourceCode']


# ---- bad bags -------------------------------------------------------------------------------
def _copy(path, dest):
    shutil.copytree(path, dest)
    return dest, dest / f'{path.name}_0.mcap'


@pytest.fixture(params=['missing', 'not_mcap', 'truncated', 'corrupt_chunk'])
def bad_bag(request, bag, tmp_path):
    path, _ = bag
    if request.param == 'missing':
        return tmp_path / 'nope', tmp_path / 'nope'
    d, mcap = _copy(path, tmp_path / 'run')
    data = mcap.read_bytes()
    if request.param == 'not_mcap':
        mcap.write_bytes(b'this is not a bag\n' * 100)
    elif request.param == 'truncated':
        mcap.write_bytes(data[:len(data) // 2])  # a crash mid-recording
    else:
        mid = len(data) // 3  # inside a chunk; summary and footer intact
        mcap.write_bytes(data[:mid] + bytes(b ^ 0x5A for b in data[mid:mid + 64]) + data[mid + 64:])
    return d, mcap


@pytest.mark.parametrize('tool', ['plot', 'render', 'resimulate', 'replay'])
def test_bad_bags_give_a_clear_error(bad_bag, tool, tmp_path, capsys):
    bag_dir, named = bad_bag
    argv = [str(bag_dir)]
    main = {'plot': plot.main, 'render': render.main}.get(tool, replay.main)
    if tool in ('plot', 'render'):
        argv += ['-o', str(tmp_path / 'out')]
    elif tool == 'resimulate':
        argv += ['--resimulate', '--device', 'cpu']
    else:
        argv += ['--delay', '0', '--quiet']
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith('error: ') and str(named) in err and 'Traceback' not in err


def test_salvage_reads_a_truncated_bag(tmp_path, capsys):
    """A bag cut at 80% (as by SIGKILL) with its metadata gone: --salvage plots the complete
    chunks. Small chunks, so some are complete wherever the cut falls (the shared fixture's bag
    may be a single chunk when the run is fast: chunks are closed every 0.2 s of wall time)."""
    path = tmp_path / 'src' / 'run'
    make_bag(path, chunk_bytes=32 << 10)
    d, mcap = _copy(path, tmp_path / 'run')
    data = mcap.read_bytes()
    mcap.write_bytes(data[:int(len(data) * 0.8)])
    (d / 'metadata.yaml').unlink()  # as after SIGKILL
    rc = plot.main([str(d), '-o', str(tmp_path / 'plots'), '--salvage'])
    err = capsys.readouterr().err
    assert rc == 0 and 'warning:' in err and str(mcap) in err, err
    assert len(list((tmp_path / 'plots').glob('*.png'))) == 4


def test_bad_arguments(bag, capsys):
    path, _ = bag
    assert replay.main([str(path), '--topics', 'no_such_topic']) == 2
    assert 'no topic matches no_such_topic' in capsys.readouterr().err
    assert replay.main([str(path), '--rate', '0']) == 2
    assert '--rate must be a positive number' in capsys.readouterr().err


# ---- replay over DDS ------------------------------------------------------------------------
def test_replay_publishes_the_recorded_messages_and_clock(bag, tmp_path):
    path, node = bag
    context = rclpy.context.Context()
    rclpy.init(context=context)
    sub_node = rclpy.create_node('replay_test_listener', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sub_node)
    got = {'pressure': [], 'pose': [], 'mesh': [], 'clock': []}
    sub_node.create_subscription(FluidPressure, f'{NS}/pressure',
                                 lambda m: got['pressure'].append(m.fluid_pressure), 200)
    sub_node.create_subscription(
        PoseStamped, f'{NS}/pose',
        lambda m: got['pose'].append((m.pose.position.x, m.pose.position.y, m.pose.position.z)), 200)
    sub_node.create_subscription(Marker, f'{NS}/mesh', lambda m: got['mesh'].append(bytes(m)), 50,
                                 raw=True)
    sub_node.create_subscription(
        Clock, '/clock', lambda m: got['clock'].append(M.stamp_ns(m.clock)),
        QoSProfile(depth=500, reliability=ReliabilityPolicy.BEST_EFFORT))
    log = open(tmp_path / 'replay.log', 'wb')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'balloon_sim_ros.replay', str(path), '--rate', '10',
         '--topics', 'pressure', 'pose', 'mesh', '--wait-subscribers', str(WAIT), '--delay', '0.5'],
        stdout=log, stderr=subprocess.STDOUT, env=child_env(), cwd=REPO)
    try:
        deadline = time.monotonic() + WAIT + 10
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if proc.poll() is not None and len(got['pressure']) >= len(node.recorded['pressure']):
                break
        for _ in range(20):  # the last messages in flight
            executor.spin_once(timeout_sec=0.02)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        log.close()
        executor.shutdown(timeout_sec=1.0)
        sub_node.destroy_node()
        rclpy.shutdown(context=context)
    text = (tmp_path / 'replay.log').read_text()
    assert 'replayed' in text, text
    # Every recorded value arrives, in order, bit for bit (reliable topics).
    assert got['pressure'] == node.recorded['pressure'], text
    assert got['pose'] == node.recorded['pose']
    assert got['mesh'] == node.recorded['mesh']
    # /clock (best effort) follows the recorded sim time: it advances, and goes back once (reset).
    clocks = got['clock']
    assert len(clocks) > 0.8 * len(node.recorded['clock'])
    assert set(clocks) <= set(node.recorded['clock'])
    steps = np.diff(clocks)
    assert (steps > 0).sum() > 0.8 * len(steps) and (steps < 0).sum() <= 1
    assert max(clocks) >= M.sim_time_ns(50, node.dt)
