"""Tests for balloon_sim_ros.bag: bags we write must decode, value for value, in readers we
did not write (rosbags, mcap-ros2-support, Foxglove's TypeScript stack via Node.js)."""

import os

# Hard network rule: any rclpy in this process (or its children) stays on this host.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '42')

import dataclasses  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import random  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
import yaml  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import Point, PointStamped, PoseStamped, TwistStamped  # noqa: E402
from mcap.exceptions import EndOfFile  # noqa: E402
from mcap.reader import NonSeekingReader, make_reader  # noqa: E402
from mcap.records import Message  # noqa: E402
from mcap.stream_reader import StreamReader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag2 import Reader as Rosbag2Reader  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import FluidPressure  # noqa: E402
from std_msgs.msg import ColorRGBA, Float64, Header  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from balloon_sim_ros.bag import BagError, BagWriter, message_definition, open_bag  # noqa: E402

JS_DIR = REPO / 'test' / 'js'
BASE_NS = 1_700_000_000_000_000_000
PARAMS = {'balloon_sim_ros/params': {'params_yaml': 'rate_hz: 50\nmesh: balloon.obj\n',
                                     'params_json': '{"rate_hz": 50}'}}


# ---------------------------------------------------------------------------- helpers
def plain(x):
    """Decoded message of any reader (rclpy, rosbags, mcap_ros2, JSON) -> dicts and lists.
    Upper-case names are constants, not fields."""
    if hasattr(x, 'get_fields_and_field_types'):  # rclpy
        return {k: plain(getattr(x, k)) for k in x.get_fields_and_field_types()}
    if dataclasses.is_dataclass(x):  # rosbags
        return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x)
                if not f.name.isupper() and not f.name.startswith('__')}
    if hasattr(x, '__slots__') and not isinstance(x, (str, bytes)):  # mcap_ros2 dynamic
        return {k: plain(getattr(x, k)) for k in x.__slots__ if not k.isupper()}
    if isinstance(x, dict):  # JSON from node
        return {k: plain(v) for k, v in x.items() if not k.isupper()}
    if isinstance(x, (str, bool, int, float)):
        return x
    if hasattr(x, 'tolist'):  # numpy array / scalar
        return plain(x.tolist())
    return [plain(v) for v in x]  # list, tuple, array.array, bytes


def stamp(i):
    return Time(sec=1_700_000_000 + i // 100, nanosec=(i % 100) * 10_000_000)


def _hdr(i, frame='map'):
    return Header(stamp=stamp(i), frame_id=frame)


def make_marker(i, n_points, marker_id=0):
    m = Marker(ns='balloon', id=marker_id, type=Marker.POINTS, action=Marker.ADD)
    m.header = _hdr(i)
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = 0.05
    # float32 fields get float32-exact values so every reader compares exactly
    m.color = ColorRGBA(r=1.0, g=0.5, b=0.25, a=1.0)
    m.points = [Point(x=k * 0.01 + i, y=-k * 0.02, z=k / 3.0) for k in range(n_points)]
    m.colors = [ColorRGBA(r=k / 512.0, g=0.75, b=0.0, a=1.0) for k in range(n_points)]
    m.text = f'marker {i}'
    return m


def sample_messages(n=12):
    """[(topic, type, rclpy msg)] per step; several types incl. a few-hundred-point Marker."""
    steps = []
    for i in range(n):
        pose = PoseStamped(header=_hdr(i))
        pose.pose.position.x, pose.pose.position.z = i * 0.1, 100.0 + i
        pose.pose.orientation.w = 1.0
        twist = TwistStamped(header=_hdr(i))
        twist.twist.linear.z, twist.twist.angular.z = 0.5 + i, -0.01 * i
        step = [
            ('/balloon/altitude', 'std_msgs/msg/Float64', Float64(data=100.0 + i / 3)),
            ('/balloon/pose', 'geometry_msgs/msg/PoseStamped', pose),
            ('/balloon/pressure', 'sensor_msgs/msg/FluidPressure',
             FluidPressure(header=_hdr(i, 'baro'), fluid_pressure=101325.0 - 12.5 * i,
                           variance=0.25)),
            ('/clock', 'rosgraph_msgs/msg/Clock', Clock(clock=stamp(i))),
            ('/balloon/twist', 'geometry_msgs/msg/TwistStamped', twist),
        ]
        if i % 4 == 0:
            step += [
                ('/balloon/mesh', 'visualization_msgs/msg/Marker', make_marker(i, 300)),
                ('/balloon/markers', 'visualization_msgs/msg/MarkerArray',
                 MarkerArray(markers=[make_marker(i, 40, 1), make_marker(i, 20, 2)])),
                ('/balloon/target', 'geometry_msgs/msg/PointStamped',
                 PointStamped(header=_hdr(i), point=Point(x=1.5, y=-2.5, z=i * 10.0))),
            ]
        steps.append(step)
    return steps


def write_sample(path, chunk_seconds=0.1):
    """Write the sample in two chunk groups, out of log-time order within and across chunks.
    Returns the expected [(topic, type, log_time_ns, plain)] in log-time order."""
    expected = []
    with BagWriter(path, chunk_seconds=chunk_seconds) as w:
        w.add_metadata('balloon_sim_ros/params', PARAMS['balloon_sim_ros/params'])
        steps = sample_messages()
        for i, step in enumerate(steps):
            order = list(enumerate(step))
            if i % 2:
                order.reverse()  # later log times written first
            for k, (topic, type_name, msg) in order:
                t = BASE_NS + i * 10_000_000 + k * 100_000
                assert w.write(topic, type_name, serialize_message(msg), t, t - 1000)
                expected.append((topic, type_name, t, plain(msg)))
            if i == len(steps) // 2:
                time.sleep(3 * chunk_seconds)  # let the writer finish a chunk here
        # A late message: logged before everything else, written last (in the last chunk).
        late = Float64(data=-1.0)
        w.write('/balloon/altitude', 'std_msgs/msg/Float64', serialize_message(late),
                BASE_NS - 5)
        expected.append(('/balloon/altitude', 'std_msgs/msg/Float64', BASE_NS - 5, plain(late)))
    expected.sort(key=lambda e: e[2])
    return expected


@pytest.fixture(scope='module')
def sample(tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'sample'
    expected = write_sample(path)
    return path, path / 'sample_0.mcap', expected


def run_node(*args):
    node = shutil.which('node')
    if node is None:
        pytest.skip('node is not on PATH')
    if not (JS_DIR / 'node_modules' / '@mcap' / 'core').is_dir():
        pytest.fail('test/js/node_modules is missing: run `npm ci --prefix test/js`')
    out = subprocess.run([node, str(JS_DIR / 'read_bag.mjs'), *map(str, args)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


# ---------------------------------------------------------------------------- format
def test_message_definition_matches_rosbag2_layout():
    text = message_definition('geometry_msgs/msg/PoseStamped')
    sections = text.split('\n' + '=' * 80 + '\n')
    assert sections[0].rstrip().endswith('Pose pose')
    # rosbag2 order: each type's dependencies sorted, depth first, each once
    assert [s.splitlines()[0] for s in sections[1:]] == [
        'MSG: geometry_msgs/Pose', 'MSG: geometry_msgs/Point', 'MSG: geometry_msgs/Quaternion',
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']


def test_mcap_layout(sample):
    _, mcap_file, expected = sample
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(expected)
        assert len(summary.chunk_indexes) >= 2
        assert all(c.compression == 'zstd' and c.message_index_offsets
                   for c in summary.chunk_indexes)
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        for ch in summary.channels.values():
            assert ch.message_encoding == 'cdr'
            qos = yaml.safe_load(ch.metadata['offered_qos_profiles'])
            assert qos[0]['reliability'] == 'reliable'
            assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
            schema = summary.schemas[ch.schema_id]
            assert schema.data.decode() == message_definition(schema.name)


# ---------------------------------------------------------------------------- readers
def test_rosbags_anyreader_decodes_everything(sample):
    path, _, expected = sample
    # AnyReader builds its typestore from the bag's own schemas and checks each type's
    # RIHS01 hash against metadata.yaml's type_description_hash.
    with AnyReader([path]) as reader:
        got = [(c.topic, c.msgtype, t, plain(reader.deserialize(raw, c.msgtype)))
               for c, t, raw in reader.messages()]
    assert got == [(e[0], e[1], e[2], e[3]) for e in expected]


def test_rosbags_reads_metadata_yaml(sample):
    path, _, expected = sample
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['sample_0.mcap']
    with Rosbag2Reader(path) as reader:
        assert reader.message_count == len(expected)
        assert reader.start_time == expected[0][2]
        assert reader.duration == expected[-1][2] - expected[0][2] + 1  # rosbags adds 1 ns
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts['/balloon/altitude'] == sum(e[0] == '/balloon/altitude' for e in expected)
        for c in reader.connections:
            assert c.ext.offered_qos_profiles[0].depth == 10
            assert c.digest.startswith('RIHS01_')


def test_mcap_ros2_decoder_decodes_everything(sample):
    _, mcap_file, expected = sample
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        rows = list(reader.iter_decoded_messages(log_time_order=True))
        got = [(ch.topic, s.name, m.log_time, plain(d)) for s, ch, m, d in rows]
        assert all(m.publish_time == m.log_time - 1000 for _, _, m, _ in rows[1:])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert got == expected
    assert meta['balloon_sim_ros/params'] == PARAMS['balloon_sim_ros/params']
    assert 'serialized_metadata' in meta['rosbag2']


def test_foxglove_typescript_decodes_everything(sample):
    _, mcap_file, expected = sample
    out = run_node(mcap_file)  # McapIndexedReader, CRCs validated
    assert out['profile'] == 'ros2'
    types = {c['topic']: c['schemaName'] for c in out['channels']}
    got = [(m['topic'], types[m['topic']], int(m['logTime']), plain(m['data']))
           for m in out['messages']]
    assert got == expected
    meta = {m['name']: m['metadata'] for m in out['metadata']}
    assert meta['balloon_sim_ros/params'] == PARAMS['balloon_sim_ros/params']


def test_own_reader(sample):
    path, mcap_file, expected = sample
    for reader in (open_bag(path), open_bag(mcap_file)):
        assert not reader.truncated
        assert reader.topics() == {e[0]: e[1] for e in expected}
        assert reader.metadata()['balloon_sim_ros/params'] == PARAMS['balloon_sim_ros/params']
        got = [(topic, type_name, t) for topic, type_name, _, t in reader.messages()]
        assert got == [e[:3] for e in expected]
        assert [(topic, t, plain(msg)) for topic, msg, t in reader.decoded()] == \
            [(e[0], e[2], e[3]) for e in expected]
    # filters
    start = expected[len(expected) // 2][2]
    got = [(topic, t) for topic, _, _, t in open_bag(path).messages('/clock', start_ns=start)]
    assert got == [(e[0], e[2]) for e in expected if e[0] == '/clock' and e[2] >= start]


# ---------------------------------------------------------------------------- writer
def test_writer_api(tmp_path):
    w = BagWriter(tmp_path / 'bag')
    w.register('/a', 'std_msgs/msg/Float64')
    w.register('/a', 'std_msgs/msg/Float64')  # idempotent
    with pytest.raises(BagError, match='already has type'):
        w.register('/a', 'geometry_msgs/msg/PoseStamped')
    with pytest.raises(BagError, match='pkg/msg/Name'):
        w.register('/b', 'nonsense')
    with pytest.raises(BagError, match='no .msg definition'):
        w.register('/b', 'no_such_msgs/msg/Nothing')
    w.register('/empty', 'std_msgs/msg/Float64', qos={'durability': 'transient_local'})
    assert w.write('/a', 'std_msgs/msg/Float64', serialize_message(Float64(data=1.0)), 5)
    with pytest.raises(ValueError, match='uint64'):
        w.write('/a', 'std_msgs/msg/Float64', b'', -1)
    w.close()
    w.close()  # idempotent
    assert not w.write('/a', 'std_msgs/msg/Float64', b'', 6)  # after close: dropped
    assert w.stats()['messages_written'] == 1
    with pytest.raises(BagError, match='cannot create'):
        BagWriter(tmp_path / 'bag')  # never overwrites
    reader = open_bag(tmp_path / 'bag')
    assert reader.topics() == {'/a': 'std_msgs/msg/Float64', '/empty': 'std_msgs/msg/Float64'}
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    topics = {t['topic_metadata']['name']: t for t in
              info['rosbag2_bagfile_information']['topics_with_message_count']}
    assert topics['/empty']['message_count'] == 0
    assert topics['/empty']['topic_metadata']['offered_qos_profiles'][0]['durability'] == \
        'transient_local'


def test_full_queue_drops_and_never_blocks(tmp_path, caplog):
    w = BagWriter(tmp_path / 'bag', queue_size=4)
    sink = w._sink

    def slow_sink(*args):  # a disk that takes 100 ms per message
        time.sleep(0.1)
        sink(*args)

    w._sink = slow_sink
    data = serialize_message(Float64(data=2.0))
    worst = 0.0
    with caplog.at_level(logging.WARNING, logger='balloon_sim_ros.bag'):
        for i in range(300):
            t0 = time.perf_counter()
            w.write('/x', 'std_msgs/msg/Float64', data, i)
            worst = max(worst, time.perf_counter() - t0)
        w.close()
    stats = w.stats()
    assert stats['dropped'] == w.dropped > 250
    assert stats['messages_written'] + stats['dropped'] == 300
    assert worst < 0.05, f'write() blocked for {worst * 1e3:.1f} ms'  # a sink call is 100
    assert any('dropped' in r.getMessage() for r in caplog.records)
    assert len(list(open_bag(tmp_path / 'bag').messages())) == stats['messages_written']


CHILD = r'''
import sys, time
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64
from balloon_sim_ros.bag import BagWriter, install_signal_handlers
w = BagWriter(sys.argv[1], chunk_seconds=0.5)
if sys.argv[2:] == ['handlers']:
    install_signal_handlers(w)
i = 0
while True:
    w.write('/seq', 'std_msgs/msg/Float64', serialize_message(Float64(data=float(i))),
            time.time_ns())
    if i == 0:
        print('ready', flush=True)
    i += 1
    time.sleep(0.002)
'''


def run_child(bag, sig, seconds, *args):
    """Run CHILD (writes /seq every ~2 ms) for `seconds`, then send `sig`.
    Returns (time of the signal in ns, exit code)."""
    env = {**os.environ, 'PYTHONPATH': os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get('PYTHONPATH')])])}
    proc = subprocess.Popen([sys.executable, '-c', CHILD, str(bag), *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'ready', proc.stderr.read()
        time.sleep(seconds)
    finally:
        sent_ns = time.time_ns()
        proc.send_signal(sig)
        code = proc.wait(10)
    return sent_ns, code


def test_sigkill_keeps_finished_chunks(tmp_path):
    bag = tmp_path / 'crash'
    kill_ns, _ = run_child(bag, signal.SIGKILL, 2.0)
    assert not (bag / 'metadata.yaml').exists()

    reader = open_bag(bag)
    assert reader.truncated and 'crash_0.mcap' in reader.problems[0]
    rows = list(reader.messages())
    seq = [msg.data for _, msg, _ in reader.decoded()]
    assert seq == [float(i) for i in range(len(seq))]  # a gap-free prefix of what was sent
    assert rows[-1][3] >= kill_ns - 1_000_000_000, 'lost more than the last second'
    with pytest.raises(BagError, match='crash_0.mcap'):
        open_bag(bag, strict=True)

    # mcap python: the seeking reader needs the footer; the streaming one reads until the cut.
    mcap_file = bag / 'crash_0.mcap'
    got = []
    # it ends with EndOfFile (cut between records) or struct/zstd errors (cut inside one)
    with open(mcap_file, 'rb') as f, pytest.raises(Exception):
        for _, _, m in NonSeekingReader(f).iter_messages(log_time_order=False):
            got.append(m.log_time)
    assert got == [r[3] for r in rows]
    # Foxglove's streaming reader (CRCs validated) reads the same messages.
    if shutil.which('node'):  # (skip just this part without node)
        out = run_node('--stream', mcap_file)
        assert not out['complete']
        assert [float(m['data']['data']) for m in out['messages']] == seq


def test_sigterm_with_handlers_finalises(tmp_path):
    bag = tmp_path / 'term'
    _, code = run_child(bag, signal.SIGTERM, 0.5, 'handlers')
    assert code == -signal.SIGTERM  # closed the bag, then died of the signal as usual
    reader = open_bag(bag, strict=True)
    seq = [msg.data for _, msg, _ in reader.decoded()]
    assert seq and seq == [float(i) for i in range(len(seq))]
    with Rosbag2Reader(bag) as rb:  # metadata.yaml written and consistent
        assert rb.message_count == len(seq)


# ---------------------------------------------------------------------------- bad input
def test_missing_and_garbage_inputs(tmp_path):
    with pytest.raises(BagError, match='not found'):
        open_bag(tmp_path / 'nope')
    (tmp_path / 'empty_dir').mkdir()
    with pytest.raises(BagError, match='no .mcap'):
        open_bag(tmp_path / 'empty_dir')
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(random.Random(1).randbytes(5000))
    with pytest.raises(BagError, match=r'garbage\.mcap is not an MCAP file'):
        open_bag(garbage)
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    with pytest.raises(BagError, match='not an MCAP file'):
        open_bag(empty)
    headerless = tmp_path / 'magic_only.mcap'
    headerless.write_bytes(b'\x89MCAP0\r\n\x01' + random.Random(2).randbytes(100))
    with pytest.raises(BagError, match='magic_only.mcap'):
        open_bag(headerless)
    bad_meta = tmp_path / 'bad_meta'
    bad_meta.mkdir()
    (bad_meta / 'metadata.yaml').write_text('{{{ not yaml')
    with pytest.raises(BagError, match='metadata.yaml'):
        open_bag(bad_meta)


def test_truncated_mid_chunk(sample, tmp_path):
    _, mcap_file, expected = sample
    with open(mcap_file, 'rb') as f:
        first, second = make_reader(f).get_summary().chunk_indexes[:2]
    data = mcap_file.read_bytes()
    # what the first chunk holds, according to mcap's own stream reader
    records = StreamReader(io.BytesIO(data[first.chunk_start_offset:second.chunk_start_offset]),
                           skip_magic=True).records
    in_first = []
    with pytest.raises(EndOfFile):  # the slice has no footer
        for r in records:
            if isinstance(r, Message):
                in_first.append(r.log_time)
    in_first.sort()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:second.chunk_start_offset + second.chunk_length // 2])
    with pytest.raises(BagError, match=r'cut\.mcap: truncated inside a record .* at byte'):
        open_bag(cut, strict=True)
    reader = open_bag(cut)  # default: read what is complete, flag it
    assert reader.truncated
    got = [t for _, _, _, t in reader.messages()]
    assert got == in_first and 0 < len(got) < len(expected)
    assert [t for _, _, t in reader.decoded()] == got


def test_corrupt_chunk(sample, tmp_path):
    _, mcap_file, _ = sample
    with open(mcap_file, 'rb') as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    data = bytearray(mcap_file.read_bytes())
    mid = chunk.chunk_start_offset + chunk.chunk_length - 20  # inside the compressed bytes
    data[mid:mid + 8] = bytes(b ^ 0xFF for b in data[mid:mid + 8])
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    reader = open_bag(bad)  # the index is intact ...
    with pytest.raises(BagError, match=r'bad\.mcap: corrupt chunk at byte'):
        list(reader.messages())  # ... the chunk is not
