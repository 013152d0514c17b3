"""balloon_sim node end to end: a node subprocess, a client node here, the real topics.

The module shares one node (coarse scene, as fast as possible, recording a bag); the tests run
in file order and each starts from a reset.  Separate short-lived nodes cover start-up errors and
SIGINT.  Pure-function tests (params, messages) need no node.
"""
import math
import re
import signal
import time

import numpy as np
import pytest
import yaml

from conftest import COARSE, REPO  # (conftest sets the network environment first)

from geometry_msgs.msg import PointStamped, PoseStamped, TwistStamped, Vector3Stamped  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import FluidPressure  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from balloon_sim_ros import messages as M  # noqa: E402
from balloon_sim_ros import params as P  # noqa: E402

DT = 1.0 / 60.0
P_AMB = 101325.0
N_FACES = 1280  # icosphere:3
WAIT = 30.0  # s wall, generous (2 CPU cores, discovery ~2 s)


def t_of(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class Client:
    """Subscribes to every output of the node, publishes its commands, calls its services."""

    def __init__(self, node, executor, proc=None):
        self.node, self.executor = node, executor
        self.proc = proc  # the node's NodeProcess (its log tells when a command was applied)
        self._log_mark = 0
        self.msgs = {k: [] for k in ('pose', 'twist', 'pressure', 'volume', 'markers', 'mesh', 'clock')}
        qos = QoSProfile(depth=100)
        for name, cls in (('pose', PoseStamped), ('twist', TwistStamped), ('pressure', FluidPressure),
                          ('volume', Float64), ('markers', MarkerArray)):
            node.create_subscription(cls, f'/{name}', self._store(name), qos)
        node.create_subscription(Marker, '/mesh', self._store('mesh'), QoSProfile(depth=5), raw=True)
        node.create_subscription(Clock, '/clock', self._store('clock'),
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.pub = {
            'inflate': node.create_publisher(Float64, '/inflate', 10),
            'release': node.create_publisher(Float64, '/release', 10),
            'outlet': node.create_publisher(PointStamped, '/outlet', 10),
            'outlet_direction': node.create_publisher(Vector3Stamped, '/outlet_direction', 10),
        }
        self.reset_client = node.create_client(Trigger, '/reset')
        self.set_params = node.create_client(SetParameters, '/balloon_sim/set_parameters')
        self.get_params = node.create_client(GetParameters, '/balloon_sim/get_parameters')

    def _store(self, name):
        def cb(msg):
            lst = self.msgs[name]
            lst.append(msg)
            if len(lst) > 5000:
                del lst[:1000]
        return cb

    # -- spinning -------------------------------------------------------------------------------
    def spin_until(self, predicate, timeout=WAIT, what='condition'):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.02)
        raise AssertionError(f'timed out after {timeout} s waiting for {what}')

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def wait_ready(self):
        self.spin_until(lambda: all(p.get_subscription_count() > 0 for p in self.pub.values())
                        and self.reset_client.service_is_ready() and self.set_params.service_is_ready()
                        and self.msgs['clock'] and self.msgs['pose'],
                        timeout=60.0, what='the node to match and publish')

    @property
    def now(self) -> float:
        return t_of(self.msgs['clock'][-1].clock) if self.msgs['clock'] else -1.0

    def wait_sim(self, seconds):
        """Spin until the sim clock advanced by ``seconds`` (from the latest /clock)."""
        self.spin_until(lambda: self.msgs['clock'], what='/clock')
        t_end = self.now + seconds
        self.spin_until(lambda: self.now >= t_end, what=f'sim time {t_end:.2f} s')

    def call(self, client, request, timeout=WAIT):
        future = client.call_async(request)
        self.spin_until(future.done, timeout, what=f'{client.srv_name} response')
        return future.result()

    # -- commands ---------------------------------------------------------------------------------
    def send(self, topic, value, frame=''):
        if topic in ('inflate', 'release'):
            self.pub[topic].publish(Float64(data=float(value)))
        elif topic == 'outlet':
            msg = PointStamped()
            msg.header.frame_id = frame
            msg.point.x, msg.point.y, msg.point.z = (float(c) for c in value)
            self.pub[topic].publish(msg)
        else:
            msg = Vector3Stamped()
            msg.header.frame_id = frame
            msg.vector.x, msg.vector.y, msg.vector.z = (float(c) for c in value)
            self.pub[topic].publish(msg)

    def mark(self):
        """Later ``applied()`` calls look at node-log lines from here on."""
        self._log_mark = len(self.proc.log())

    def applied(self, *patterns, timeout=WAIT) -> float:
        """Spin until the node logged a line matching each regex (since mark()); returns the
        largest sim time 't = X s' of those lines: when the commands took effect."""
        found = {}

        def seen():
            text = self.proc.log()[self._log_mark:]
            for pat in patterns:
                for line in text.splitlines():
                    if re.search(pat, line):
                        m = re.search(r't = ([0-9.]+) s', line)
                        found[pat] = float(m.group(1)) if m else 0.0
            return len(found) == len(patterns)
        self.spin_until(seen, timeout, what=f'node log lines {patterns}')
        return max(found.values())

    def wait_stamp(self, t):
        """Spin until this client holds a full state stamped at or after sim time t."""
        self.spin_until(lambda: self.snapshot(wait=False) and self.snapshot(wait=False)['t'] >= t - 1e-9,
                        what=f'state at sim time {t:.3f} s')
        return self.snapshot()

    def command(self, topic, value, frame='', pattern=None, settle=0.0):
        """Send a command, wait until the node applied it and this client has the state from
        ``settle`` s of sim time after that; returns that state."""
        self.mark()
        self.send(topic, value, frame)
        pattern = pattern or {'inflate': r's: inflate ', 'release': r's: release ',
                              'outlet': r's: outlet moved', 'outlet_direction': r's: jet direction'}[topic]
        t = self.applied(pattern)
        return self.wait_stamp(t + settle + DT)

    def reset(self):
        """Call the reset service; afterwards the lists hold only post-reset messages."""
        self.spin_until(lambda: self.msgs['clock'], what='/clock')
        if self.now < 1.0:  # pre-reset stamps must be told apart from post-reset ones
            self.wait_sim(1.0 - self.now)
        for lst in self.msgs.values():
            lst.clear()
        res = self.call(self.reset_client, Trigger.Request())
        assert res.success, res.message
        fresh = lambda m: t_of(_stamp_of(m)) < 0.5  # noqa: E731
        self.spin_until(lambda: any(fresh(m) for m in self.msgs['pose'])
                        and any(fresh(m) for m in self.msgs['clock']), what='post-reset messages')
        self.spin_for(0.1)  # anything from before the reset is here by now
        for name, lst in self.msgs.items():
            if name in ('volume', 'mesh'):
                lst.clear()
            else:
                lst[:] = [m for m in lst if fresh(m)]
        return res

    # -- state ------------------------------------------------------------------------------------
    def latest(self, name):
        self.spin_until(lambda: self.msgs[name], what=f'a {name} message')
        return self.msgs[name][-1]

    def snapshot(self, wait=True):
        """State of the most recently received frame that pose, twist, pressure and markers all
        reached (a spinning balloon turns a lot between publishes: they must be of one frame);
        volume (no header) is the latest.  None if there is none yet and not ``wait``."""
        def common():
            keys = ('twist', 'pressure', 'markers')
            stamps = {k: {M.stamp_ns(_stamp_of(m)) for m in self.msgs[k][-30:]} for k in keys}
            for pose in reversed(self.msgs['pose'][-30:]):  # newest arrival first (resets!)
                ns = M.stamp_ns(pose.header.stamp)
                if all(ns in stamps[k] for k in keys):
                    return ns
            return None
        if not wait and (common() is None or not self.msgs['volume']):
            return None
        self.spin_until(lambda: common() is not None and self.msgs['volume'], what='a full state')
        ns = common()
        pick = {k: next(m for m in reversed(self.msgs[k]) if M.stamp_ns(_stamp_of(m)) == ns)
                for k in ('pose', 'twist', 'pressure', 'markers')}
        pose, twist, markers = pick['pose'], pick['twist'], pick['markers'].markers
        outlet = next(m for m in markers if m.id == M.OUTLET_ID).pose.position
        return dict(t=ns * 1e-9, p=pick['pressure'].fluid_pressure, v=self.msgs['volume'][-1].data,
                    com=_vec(pose.pose.position),
                    q=np.array([pose.pose.orientation.x, pose.pose.orientation.y,
                                pose.pose.orientation.z, pose.pose.orientation.w]),
                    vel=_vec(twist.twist.linear), omega=_vec(twist.twist.angular),
                    outlet=_vec(outlet), thrust=_arrow(markers))

    def state_at(self, t):
        """The state stamped t (sim s) if pose, twist and markers of that frame are here."""
        ns = round(t * 1e9)
        pick = {}
        for k in ('pose', 'twist', 'markers'):
            pick[k] = next((m for m in self.msgs[k] if abs(M.stamp_ns(_stamp_of(m)) - ns) < 2), None)
            if pick[k] is None:
                return None
        pose = pick['pose']
        return dict(t=t, com=_vec(pose.pose.position),
                    q=np.array([pose.pose.orientation.x, pose.pose.orientation.y,
                                pose.pose.orientation.z, pose.pose.orientation.w]),
                    vel=_vec(pick['twist'].twist.linear), omega=_vec(pick['twist'].twist.angular),
                    thrust=_arrow(pick['markers'].markers))

    def wait_plateau(self, seconds=0.2, rel=0.002):
        """Spin until the volume changed less than ``rel`` over ``seconds`` of sim time."""
        def flat():
            a = self.snapshot()
            b = self.wait_stamp(a['t'] + seconds)
            return abs(b['v'] - a['v']) < rel * a['v']
        self.spin_until(flat, what='a steady volume')


def _stamp_of(msg):
    if isinstance(msg, Clock):
        return msg.clock
    if isinstance(msg, MarkerArray):
        return msg.markers[0].header.stamp
    return msg.header.stamp


def _vec(v):
    return np.array([v.x, v.y, v.z])


def _arrow(markers):
    m = next(m for m in markers if m.id == M.THRUST_ID)
    if m.action != Marker.ADD or len(m.points) != 2:
        return np.zeros(3)
    return _vec(m.points[1]) - _vec(m.points[0])


# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def sim_node(tmp_path_factory, warm_kernels):
    from conftest import NodeProcess
    d = tmp_path_factory.mktemp('node')
    bag = d / 'bag'
    proc = NodeProcess({**COARSE, 'record': str(bag), 'trail_length': 50}, d / 'node.log')
    proc.bag = bag
    yield proc
    proc.kill()


@pytest.fixture(scope='module')
def client(sim_node, client_factory):
    node, executor = client_factory()
    c = Client(node, executor, sim_node)
    try:
        c.wait_ready()
    except AssertionError:
        raise AssertionError('node did not come up; its log:\n' + sim_node.log())
    return c


def inflate_for(client, seconds, rate=0.15):
    """Inflate for ``seconds`` of sim time (from when the node applied it), then stop."""
    s = client.command('inflate', rate, settle=seconds)
    client.command('inflate', 0.0, settle=0.1)
    return s


# ---- topics -------------------------------------------------------------------------------------
def test_topics_types_frames_and_sim_stamps(client, sim_node):
    client.reset()
    client.spin_until(lambda: all(len(client.msgs[k]) >= 10 for k in
                                  ('pose', 'twist', 'pressure', 'volume', 'markers', 'clock'))
                      and len(client.msgs['mesh']) >= 2, what='10 messages on every topic')
    types = {'pose': PoseStamped, 'twist': TwistStamped, 'pressure': FluidPressure,
             'volume': Float64, 'markers': MarkerArray, 'clock': Clock}
    for name, cls in types.items():
        assert all(isinstance(m, cls) for m in client.msgs[name]), name
    assert all(isinstance(m, bytes) for m in client.msgs['mesh'])
    for name in ('pose', 'twist'):
        assert {m.header.frame_id for m in client.msgs[name]} == {'world'}, name
    assert {m.header.frame_id for m in client.msgs['pressure']} == {'balloon'}
    for arr in client.msgs['markers']:
        assert {m.header.frame_id for m in arr.markers} == {'world'}
        assert [m.id for m in arr.markers] == [M.OUTLET_ID, M.THRUST_ID, M.TRAIL_ID]

    clock = [M.stamp_ns(m.clock) for m in client.msgs['clock']]
    assert clock == sorted(clock) and len(set(clock)) == len(clock), 'clock must increase'
    for name in ('pose', 'twist', 'pressure'):
        ns = [M.stamp_ns(m.header.stamp) for m in client.msgs[name]]
        assert all(b > a for a, b in zip(ns, ns[1:])), f'{name} stamps must increase'
        # Sim time, not wall time: whole frames of solver.dt, exact to the nanosecond.
        for s in ns:
            frames = round(s / 1e9 / DT)
            assert s == M.sim_time_ns(frames, DT), (name, s)
        assert ns[-1] < 600e9
        # publish_rate 30 Hz of sim time = every 2nd frame of 60 Hz
        # (a keep-last queue may drop one when this client falls behind: allow a few gaps)
        steps = [round((b - a) / 1e9 / DT) for a, b in zip(ns, ns[1:])]
        assert all(s % 2 == 0 for s in steps) and steps.count(2) >= 0.8 * len(steps), (name, steps)
    pressure = [m.fluid_pressure for m in client.msgs['pressure']]
    assert all(m.variance == 0.0 for m in client.msgs['pressure'])
    assert abs(pressure[0] - P_AMB) < 5.0, 'slack balloon at ambient (absolute Pa)'


# ---- inflate / hold -----------------------------------------------------------------------------
def test_inflate_raises_pressure_and_volume(client):
    client.reset()
    s0 = client.snapshot()
    s1 = client.command('inflate', 0.15, settle=1.0)
    s2 = client.wait_stamp(s1['t'] + 1.0)
    client.command('inflate', 0.0, settle=0.1)
    assert s1['p'] > s0['p'] + 1000.0, (s0['p'], s1['p'])
    assert s1['v'] > 3.0 * s0['v'], (s0['v'], s1['v'])
    assert s2['v'] > s1['v'] * 1.3, 'volume keeps rising while inflating'
    assert s2['p'] > P_AMB + 1000.0


def test_hold_is_steady(client):
    client.wait_plateau()  # the last of the inflow is in (float32 shell settles)
    a = client.snapshot()
    b = client.wait_stamp(a['t'] + 0.5)
    assert abs(b['p'] - a['p']) < 0.002 * (a['p'] - P_AMB) + 5.0, (a['p'], b['p'])
    assert abs(b['v'] - a['v']) < 0.005 * a['v'], (a['v'], b['v'])
    assert a['v'] > 5e-3, 'inflated'
    client.hold = (a, b)  # the control run for the bad-command test


def test_mesh_marker_decodes_onto_the_balloon(client):
    client.msgs['mesh'].clear()
    client.spin_until(lambda: client.msgs['mesh'], what='a mesh marker')
    raw = client.msgs['mesh'][-1]
    marker = deserialize_message(raw, Marker)
    assert marker.type == Marker.TRIANGLE_LIST and marker.action == Marker.ADD
    assert marker.header.frame_id == 'world' and marker.ns == M.MESH_NS
    assert len(marker.points) == 3 * N_FACES
    assert len(marker.colors) == len(marker.points)
    pts = np.array([[p.x, p.y, p.z] for p in marker.points])
    stamp = t_of(marker.header.stamp)
    client.spin_until(lambda: any(abs(t_of(m.header.stamp) - stamp) < 1e-9 for m in client.msgs['pose']),
                      what='the pose of the mesh stamp')
    pose = next(m for m in client.msgs['pose'] if abs(t_of(m.header.stamp) - stamp) < 1e-9)
    com = _vec(pose.pose.position)
    unique = np.unique(pts, axis=0)
    radius_eq = (3.0 * client.latest('volume').data / (4.0 * math.pi)) ** (1.0 / 3.0)
    assert radius_eq > 0.1, 'inflated (hold phase)'
    assert np.linalg.norm(unique.mean(axis=0) - com) < 0.05 * radius_eq
    r = np.linalg.norm(unique - com, axis=1)
    assert np.all(np.abs(r / radius_eq - 1.0) < 0.10), (r.min() / radius_eq, r.max() / radius_eq)
    colors = np.array([[c.r, c.g, c.b, c.a] for c in marker.colors])
    assert np.all((colors >= 0) & (colors <= 1))


# ---- bad commands -------------------------------------------------------------------------------
# Rejections are logged once a second per topic: the first of each topic is the one to look for.
BAD = [('outlet', [0.14, 0.0, 0.0], 'map'), ('outlet', [5.0, 0.0, 0.0], 'balloon'),
       ('outlet', [0.0, 0.0, 50.0], 'world'), ('outlet', [float('nan'), 0.0, 0.0], ''),
       ('outlet_direction', [0.0, 1.0, 0.0], 'map'), ('outlet_direction', [float('nan'), 0, 0], ''),
       ('inflate', float('nan'), ''), ('inflate', -1.0, ''), ('inflate', 1e9, ''),
       ('inflate', float('inf'), ''), ('release', 2.0, ''), ('release', -0.5, ''),
       ('release', float('nan'), '')]


def test_bad_commands_change_nothing(client, sim_node):
    control_a, control_b = client.hold
    a = client.snapshot()
    client.mark()
    for topic, value, frame in BAD:
        client.send(topic, value, frame)
    t = client.applied(*(f'{topic}: command rejected' for topic in
                         ('/inflate', '/release', '/outlet', '/outlet_direction')))
    b = client.wait_stamp(t + 0.5)
    assert sim_node.alive()
    assert b['t'] > a['t'] + 0.4, 'still stepping'
    for key, rel in (('p', None), ('v', 0.005)):
        control = abs(control_b[key] - control_a[key])
        if key == 'p':
            assert abs(b['p'] - a['p']) < 3 * control + 0.002 * (a['p'] - P_AMB) + 5.0, (a['p'], b['p'])
        else:
            assert abs(b['v'] - a['v']) < 3 * control + rel * a['v'], (a['v'], b['v'])
    # The outlet stayed where it was (bottom of the balloon, in body coordinates).
    off_a = M.quat_rotate_inverse(a['q'], a['outlet'] - a['com'])
    off_b = M.quat_rotate_inverse(b['q'], b['outlet'] - b['com'])
    assert np.linalg.norm(off_a - off_b) < 0.01, (off_a, off_b)
    assert off_b[2] < -0.1, 'outlet still at the bottom'
    assert np.allclose(b['thrust'], 0.0), 'outlet still closed'
    client.spin_for(0.3)
    log = sim_node.log()
    for topic in ('/inflate', '/release', '/outlet', '/outlet_direction'):
        assert f'{topic}: command rejected' in log, topic
    assert re.search(r"/outlet: command rejected at t = [0-9.]+ s, state unchanged: frame_id 'map'", log)
    assert re.search(r"/outlet_direction: command rejected at t = [0-9.]+ s, state unchanged: "
                     r"frame_id 'map'", log)
    assert 'inflate rate must be finite' in log and 'outlet opening must be in 0..1' in log


# ---- release ------------------------------------------------------------------------------------
def test_release_deflates_to_ambient_and_pushes_against_the_jet(client):
    a = client.snapshot()
    b = client.command('release', 1.0, settle=0.25)
    jet = -b['thrust'] / np.linalg.norm(b['thrust'])  # arrow = force on the balloon
    jet_body = M.quat_rotate_inverse(b['q'], jet)
    assert jet_body[2] < -0.8, ('default outlet: bottom, jet along the surface normal', jet_body)
    assert (b['vel'] - a['vel']) @ -jet > 0.5, (a['vel'], b['vel'])
    client.spin_until(lambda: client.latest('pressure').fluid_pressure < P_AMB + 30.0, timeout=60,
                      what='pressure back to ambient')
    c = client.wait_stamp(client.snapshot()['t'] + 0.2)
    assert abs(c['p'] - P_AMB) < 30.0
    assert c['v'] < 0.3 * a['v'], 'deflated'
    assert np.allclose(c['thrust'], 0.0), 'no thrust once at ambient'


def test_offset_tangential_jet_spins_about_r_cross_f(client):
    client.reset()
    inflate_for(client, 2.0)
    client.command('outlet', [0.1, 0.0, -0.05], 'balloon')
    a = client.command('outlet_direction', [0.0, 1.0, 0.0], 'balloon', settle=0.05)
    assert M.quat_rotate_inverse(a['q'], a['outlet'] - a['com'])[0] > 0.05, 'outlet moved to +x'
    client.command('release', 1.0)
    def first_thrust():
        for arr in client.msgs['markers']:
            t = t_of(_stamp_of(arr))
            if t > a['t'] and np.linalg.norm(_arrow(arr.markers)) > 0:
                return client.state_at(t)
        return None
    client.spin_until(lambda: first_thrust() is not None, what='thrust')
    m = first_thrust()  # early: little spin yet (the thrust is of the frame's last substep,
    #                     the orientation of its end; they differ by omega * dt / 2)
    m2 = client.wait_stamp(m['t'] + 0.1)
    b = client.wait_stamp(m2['t'] + 0.15)
    client.send('release', 0.0)
    force = m['thrust'] / np.linalg.norm(m['thrust'])
    expected_force = M.quat_rotate(m['q'], [0.0, -1.0, 0.0])  # against the +y body-frame jet
    assert force @ expected_force > 0.95, (force, expected_force, m['omega'])
    # The jet turns with the spinning body: compare the velocity change with the impulse, the
    # sum of the thrust samples (30 Hz) over the same interval.
    impulse = sum(_arrow(arr.markers) for arr in client.msgs['markers']
                  if a['t'] < t_of(_stamp_of(arr)) <= m2['t'])
    impulse = impulse / np.linalg.norm(impulse)
    dv = m2['vel'] - a['vel']
    assert dv @ impulse > 0.3 and dv @ impulse > 0.7 * np.linalg.norm(dv), \
        ('moves against the jet', dv, impulse)
    torque = np.cross(a['outlet'] - a['com'], M.quat_rotate(a['q'], [0.0, -1.0, 0.0]))
    dw = b['omega'] - a['omega']
    assert np.linalg.norm(dw) > 5.0, dw
    assert dw @ torque / (np.linalg.norm(dw) * np.linalg.norm(torque)) > 0.7, (dw, torque)


# ---- reset --------------------------------------------------------------------------------------
def test_reset_restores_the_start(client):
    client.command('inflate', 0.15, settle=0.5)
    res = client.reset()
    assert res.message.startswith('reset')
    first = min(client.msgs['pose'], key=lambda m: t_of(m.header.stamp))
    assert t_of(first.header.stamp) < 0.2
    s = client.snapshot()
    assert np.linalg.norm(s['com'] - [0.0, 0.0, 0.0]) < 0.05 + 3.0 * s['t'], s  # falls slowly
    assert abs(s['p'] - P_AMB) < 5.0, 'inflow stopped by reset, back at ambient'
    v0 = 4.0 / 3.0 * math.pi * 0.06 ** 3
    assert 0.9 * v0 < s['v'] < 1.02 * v0
    assert abs(client.wait_stamp(s['t'] + 0.3)['p'] - P_AMB) < 5.0, 'inflate command was cleared by reset'


# ---- parameters ---------------------------------------------------------------------------------
def _param(name, value):
    v = ParameterValue()
    if isinstance(value, bool):
        v.type, v.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        v.type, v.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
    else:
        v.type, v.string_value = ParameterType.PARAMETER_STRING, value
    return Parameter(name=name, value=v)


def test_bad_parameters_are_refused_with_a_reason(client):
    cases = [('solver.iterations', 0, 'solver.iterations'),
             ('gas.species', 'hydrogen', 'gas.species'),
             ('mesh.path', 'no_such_mesh.obj', 'does not exist'),
             ('mesh.size', 0.3, 'read-only'),
             ('publish_rate', 0.0, 'publish_rate'),
             ('publish_rate', -5.0, ''),
             ('frame_id', 'balloon', 'differ'),
             ('solver.iterations', 'five', 'type')]
    req = SetParameters.Request(parameters=[_param(n, v) for n, v, _ in cases])
    res = client.call(client.set_params, req)
    for (name, value, word), result in zip(cases, res.results):
        assert not result.successful, (name, value)
        assert result.reason, (name, value)
        assert word.lower() in result.reason.lower(), (name, value, result.reason)
    got = client.call(client.get_params, GetParameters.Request(
        names=['solver.iterations', 'gas.species', 'publish_rate', 'mesh.path']))
    assert [got.values[0].integer_value, got.values[1].string_value, got.values[2].double_value,
            got.values[3].string_value] == [5, 'helium', 30.0, 'icosphere:3']
    ok = client.call(client.set_params, SetParameters.Request(
        parameters=[_param('solver.iterations', 6), _param('trail_length', 10)]))
    assert all(r.successful for r in ok.results), [r.reason for r in ok.results]


def test_mesh_resolution_switches_at_runtime_keeping_the_gas(client):
    """mesh.path is live: the node swaps in the same balloon on a finer mesh (solver/remesh.py)
    and the marker shows the new triangles. The gas carries over: n R T = P V stays (1e-3)
    although V changes by the two meshes' rest-volume difference (icosphere:3 encloses 0.6% less
    than icosphere:4, which moves a slack balloon's pressure by ~650 Pa). Switching back restores
    the coarse mesh."""
    def last(topic):
        client.msgs[topic].clear()
        client.spin_until(lambda: client.msgs[topic], what=f'a {topic} message')
        m = client.msgs[topic][-1]
        return m.fluid_pressure if topic == 'pressure' else m.data

    pv_before = last('pressure') * last('volume')
    client.mark()
    res = client.call(client.set_params, SetParameters.Request(parameters=[_param('mesh.path', 'icosphere:4')]))
    try:
        assert res.results[0].successful, res.results[0].reason
        client.applied(r'mesh icosphere:4 \(642 -> 2562 vertices\), gas, pose and momentum kept')
        client.wait_sim(0.3)
        pv_after = last('pressure') * last('volume')
        assert abs(pv_after / pv_before - 1) < 1e-3, (pv_before, pv_after)
        client.msgs['mesh'].clear()
        client.spin_until(lambda: any(len(deserialize_message(r, Marker).points) == 3 * 20 * 4 ** 4
                                      for r in client.msgs['mesh']), what='a marker of the finer mesh')
    finally:
        res = client.call(client.set_params, SetParameters.Request(parameters=[_param('mesh.path', 'icosphere:3')]))
    assert res.results[0].successful, res.results[0].reason
    client.applied(r'mesh icosphere:3 \(2562 -> 642 vertices\)')


# ---- commander ------------------------------------------------------------------------------------
def test_commander_plays_a_scenario_at_sim_times(client, client_factory):
    from balloon_sim_ros.commander import make_commander, parse_scenario, play
    scenario = parse_scenario('- {t: 0.0, inflate: 0.2}\n- {t: 0.5, inflate: 0.0}\n'
                              '- {t: 0.6, outlet_direction: [0, 0, 0]}\n- {t: 0.7, end: true}\n')
    # Paced at real time: as fast as possible (the fixture's 0) on a busy host, this process saw
    # /clock so late that the sim took the inflate and its stop back to back (CI, session 8)
    res = client.call(client.set_params, SetParameters.Request(parameters=[_param('real_time_factor', 1.0)]))
    assert res.results[0].successful, res.results[0].reason
    client.mark()
    node = make_commander('balloon_test_commander', context=client.node.context)
    client.executor.add_node(node)
    try:
        played = []
        end = play(node, client.executor, scenario, log=played.append, timeout=30)
    finally:
        client.executor.remove_node(node)
        node.destroy_node()
        res = client.call(client.set_params, SetParameters.Request(parameters=[_param('real_time_factor', 0.0)]))
        assert res.results[0].successful, res.results[0].reason
    assert end == 0.7 and len(played) == 5, played  # reset + 4 entries
    times = [float(s.split('t =')[1].split('s')[0]) for s in played[1:]]
    # Sent once /clock (as seen here) reached the time; on a busy machine this process may see
    # /clock late, so allow some lateness.
    assert times == sorted(times)
    assert all(0 <= t - due < 1.0 for t, due in zip(times, (0.0, 0.5, 0.6, 0.7))), times
    t = client.applied(r's: inflate 0 ')
    for lst in client.msgs.values():
        lst.clear()
    s = client.wait_stamp(t)
    v0 = 4.0 / 3.0 * math.pi * 0.06 ** 3
    assert s['t'] < 3.0 and s['v'] > 3.0 * v0, 'reset, then inflated by the scenario'


def test_scenario_errors_name_the_line_and_entry(tmp_path):
    from balloon_sim_ros.commander import ScenarioError, load_scenario, parse_scenario
    ok = load_scenario(REPO / 'config' / 'scenarios' / 'default.yaml')
    assert ok.duration == 9.0 and ok.entries[0].commands == {'inflate': 0.15}
    assert {'inflate', 'release', 'outlet', 'outlet_direction'} == ok.topics()
    bad = {
        '- {t: 1, inflate: 0.1}\n- {t: 2, release: 3}\n': ':2: entry 2: release',
        '- {t: 1, inflate: -1}\n': ':1: entry 1: inflate',
        '- {inflate: 0.1}\n': "missing the sim time 't'",
        '- {t: 1, inflat: 0.1}\n': "unknown key(s) ['inflat']",
        '- {t: 1, outlet: [1, 2]}\n': 'list of 3 numbers',
        '- {t: 1, outlet: [.nan, 0, 0]}\n': 'finite',
        '- {t: 1, end: true}\n- {t: 2, inflate: 0}\n': 'after the end entry',
        '- {t: -1, inflate: 0}\n': 't must be in',
        '- {t: 1, frame: world, inflate: 0}\n': "'frame' applies",
        'inflate: 1\n': 'a scenario is a list',
        '- [1, 2]\n': 'entry 1: must be a mapping',
        '- {t: 1, inflate: 0.1\n': 'not valid YAML',
    }
    for text, words in bad.items():
        with pytest.raises(ScenarioError) as info:
            parse_scenario(text, 'x.yaml')
        assert words in str(info.value) and 'x.yaml' in str(info.value), (text, str(info.value))
    with pytest.raises(ScenarioError, match='cannot read scenario'):
        load_scenario(tmp_path / 'missing.yaml')


# ---- shutdown + bag (last: it stops the module's node) ----------------------------------------------
def test_sigterm_stops_within_2s_and_the_bag_holds_everything(client, sim_node):
    client.command('inflate', 0.05, settle=0.2)
    took = sim_node.stop(signal.SIGTERM)
    assert took < 2.0, f'SIGTERM took {took:.2f} s\n' + sim_node.log()
    assert sim_node.proc.returncode == 0, sim_node.log()
    log = sim_node.log()
    assert 'Traceback' not in log, log
    assert 'achieved real-time factor' in log
    assert 'reset to t = 0 (applied solver.iterations)' in log, 'pending parameter used at reset'

    from balloon_sim_ros.bag import open_bag
    bag = open_bag(sim_node.bag)
    assert not bag.truncated
    topics = bag.topics()
    for topic, type_name in {'/pose': 'geometry_msgs/msg/PoseStamped', '/twist': 'geometry_msgs/msg/TwistStamped',
                             '/pressure': 'sensor_msgs/msg/FluidPressure', '/volume': 'std_msgs/msg/Float64',
                             '/mesh': 'visualization_msgs/msg/Marker', '/markers': 'visualization_msgs/msg/MarkerArray',
                             '/clock': 'rosgraph_msgs/msg/Clock', '/inflate': 'std_msgs/msg/Float64',
                             '/release': 'std_msgs/msg/Float64', '/outlet': 'geometry_msgs/msg/PointStamped',
                             '/outlet_direction': 'geometry_msgs/msg/Vector3Stamped'}.items():
        assert topics.get(topic) == type_name, (topic, topics)
    counts, times = {}, []
    for topic, _type, _data, t in bag.messages():
        counts[topic] = counts.get(topic, 0) + 1
        times.append(t)
    inflates = [msg.data for _topic, msg, _t in bag.decoded(['/inflate'])]
    poses = [msg for _topic, msg, _t in bag.decoded(['/pose'])]
    assert all(isinstance(m, PoseStamped) and m.header.frame_id == 'world' for m in poses)
    assert times == sorted(times), 'log times monotonic over resets'
    assert counts['/mesh'] >= 5 and counts['/pose'] > 100 and counts['/clock'] > counts['/pose']
    assert 0.15 in inflates and -1.0 in inflates and any(math.isnan(x) for x in inflates)
    assert counts['/outlet'] >= 4 and counts['/release'] >= 3
    meta = bag.metadata()['balloon_sim_ros/params']
    stored = yaml.safe_load(meta['params_yaml'])['balloon_sim']['ros__parameters']
    assert stored['mesh']['path'] == 'icosphere:3' and stored['solver']['iterations'] == 6
    assert stored['record'] == str(sim_node.bag)


# ---- separate nodes -----------------------------------------------------------------------------
def test_missing_mesh_file_fails_naming_the_file(launch_node, tmp_path):
    missing = tmp_path / 'no_such_balloon.obj'
    node = launch_node({'mesh.path': str(missing)}, name='missing')
    rc = node.proc.wait(60)
    log = node.log()
    assert rc != 0
    assert str(missing) in log and 'does not exist' in log, log
    assert 'Traceback' not in log, log


def test_bad_start_parameter_fails_clearly(launch_node):
    node = launch_node({'solver.method': 'newton'}, name='badparam')
    rc = node.proc.wait(60)
    log = node.log()
    assert rc != 0 and 'solver.method' in log and 'Traceback' not in log, log


def test_sigint_in_real_time_mode_stops_within_2s(launch_node, client_factory):
    node = launch_node({'real_time_factor': 1.0}, name='sigint')
    cnode, executor = client_factory('balloon_sigint_client')
    clocks = []
    cnode.create_subscription(Clock, '/clock', lambda m: clocks.append((time.monotonic(), t_of(m.clock))),
                              QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not clocks or clocks[-1][0] - clocks[0][0] < 1.0):
        executor.spin_once(timeout_sec=0.05)
        assert node.alive(), node.log()
    assert clocks, 'no /clock\n' + node.log()
    (w0, s0), (w1, s1) = clocks[0], clocks[-1]
    assert 0.5 < (s1 - s0) / (w1 - w0) < 1.5, 'real time factor about 1'
    took = node.stop(signal.SIGINT)
    assert took < 2.0, f'SIGINT took {took:.2f} s\n' + node.log()
    assert node.proc.returncode == 0
    assert 'achieved real-time factor' in node.log()


# ---- pure functions -----------------------------------------------------------------------------
def test_default_yaml_matches_declared_defaults():
    data = yaml.safe_load((REPO / 'config' / 'default.yaml').read_text())
    assert data['balloon_sim']['ros__parameters'] == P.nested_params(P.default_values()), \
        'config/default.yaml is stale: python -m balloon_sim_ros.params --write config/default.yaml'
    assert P.check_values(P.default_values()) is None
    cfg = P.sim_config_from_values(P.default_values())
    assert (cfg.mesh.path, cfg.mesh.size, cfg.gas.species) == ('icosphere:4', 0.12, 'helium')


def test_param_checks_are_pure_and_name_the_parameter():
    cur = P.default_values()
    assert P.check_update(cur, {'solver.iterations': 3}) is None
    assert 'solver.iterations' in P.check_update(cur, {'solver.iterations': 0})
    assert 'read-only' in P.check_update(cur, {'mesh.size': 0.2})
    assert P.check_update(cur, {'mesh.size': 0.2}, at_runtime=False) is None
    assert 'unknown' in P.check_update(cur, {'solver.iteratons': 3})
    assert 'mesh_color_mode' in P.check_update(cur, {'mesh_color_mode': 'rainbow'})
    assert P.sim_dict({'forces.wind': (1, 2, 3), 'frame_id': 'w'}) == {'forces': {'wind': [1.0, 2.0, 3.0]}}


def test_stamps_are_exact_nanoseconds():
    assert M.sim_time_ns(3, 1.0 / 60.0) == 50_000_000
    assert M.sim_time_ns(60 * 3600 * 24, 1.0 / 60.0) == 86400 * 10**9
    t = M.stamp(M.sim_time_ns(61, 1.0 / 60.0))
    assert (t.sec, t.nanosec) == (1, 16_666_667)
    assert M.ns_from_seconds(0.1) == 100_000_000


def test_coarse_display_mesh_in_the_marker(launch_node, client_factory):
    """display_mesh: the marker carries the coarse mesh (80 triangles of icosphere:1) while the
    solver simulates its own; the points sit on the balloon."""
    from rclpy.qos import QoSProfile as Q
    node = launch_node({'display_mesh': 'icosphere:1', 'real_time_factor': 1.0}, name='display')
    cnode, executor = client_factory('balloon_display_client')
    got = []
    cnode.create_subscription(Marker, 'mesh', lambda m: got.append(m), Q(depth=5))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not got:
        executor.spin_once(timeout_sec=0.05)
        assert node.alive(), node.log()
    assert got, 'no mesh marker\n' + node.log()
    marker = min(got, key=lambda m: t_of(m.header.stamp))  # nearest the start (least deformed)
    assert len(marker.points) == 3 * 80
    pts = np.array([[p.x, p.y, p.z] for p in marker.points])
    r = np.linalg.norm(pts - pts.mean(axis=0), axis=1)
    # on the balloon of 6 cm radius (slack; the shape spring keeps it round as it falls); the exact
    # placement on the simulated surface is tested in test_solver_mesh_geodesic.py
    assert np.all((r > 0.03) & (r < 0.09)), (r.min(), r.max())
    assert abs(np.median(r) / 0.06 - 1) < 0.1
    node.stop(signal.SIGINT)
