"""rosbag2-compatible MCAP recording (``BagWriter``) and a forgiving reader (``open_bag``).

A bag is a directory, as made by ``ros2 bag record -o DIR``::

    DIR/DIR_0.mcap      profile ros2, ros2msg schemas, cdr messages, zstd chunks, full summary
    DIR/metadata.yaml   rosbag2 metadata version 9 (written by ``BagWriter.close()``)

Crash safety: the writer finishes a chunk and flushes the file at least every
``chunk_seconds``, so after SIGKILL the file holds every chunk finished so far but no
summary, footer or metadata.yaml.  What can read such a file (checked by test/test_bag.py):

* ``open_bag`` here: yes, every finished chunk (``BagReader.truncated`` is set, a warning is
  logged).
* mcap python: ``make_reader(f).iter_messages()`` raises (it seeks for the footer);
  ``NonSeekingReader(f).iter_messages(log_time_order=False)`` yields the finished chunks and
  then raises ``EndOfFile``/``struct.error`` at the cut.
* rosbags: no; it needs metadata.yaml (``FileNotFoundError``), and even with one its MCAP
  reader insists on the end magic (``ReaderError: File end magic is invalid``).
* Foxglove: ``McapStreamReader`` reads the finished chunks; ``McapIndexedReader`` does not.
"""

from __future__ import annotations

import atexit
import heapq
import importlib
import io
import json
import logging
import os
import re
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from queue import Empty, SimpleQueue
from typing import Any, Iterator

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

__all__ = [
    'BagError', 'BagReader', 'BagWriter', 'install_signal_handlers', 'message_definition',
    'open_bag',
]

_log = logging.getLogger(__name__)

MCAP_MAGIC = b'\x89MCAP0\r\n'
_CHUNK_BYTES = 4 << 20           # also finish a chunk once it holds this much (uncompressed)
_DEFAULT_QUEUE_BYTES = 512 << 20  # backlog cap (bytes) next to the count cap `queue_size`
_DROP_WARN_PERIOD_S = 5.0
_POLL_S = 0.005                   # writer thread's idle poll period (s)
_INF = {'sec': 9223372036, 'nsec': 854775807}  # rmw's "infinite" duration, as rosbag2 prints it

# Offered QoS as rosbag2 (Jazzy, metadata v9) writes it: string enum names.  Override per
# topic with register(..., qos={...}), e.g. {'durability': 'transient_local', 'depth': 1}.
DEFAULT_QOS: dict[str, Any] = {
    'history': 'keep_last', 'depth': 10, 'reliability': 'reliable', 'durability': 'volatile',
    'deadline': _INF, 'lifespan': _INF, 'liveliness': 'automatic',
    'liveliness_lease_duration': _INF, 'avoid_ros_namespace_conventions': False,
}


class _Dumper(yaml.SafeDumper):
    def ignore_aliases(self, data):  # no &id001 anchors: plain YAML like rosbag2's
        return True


def _yaml(obj) -> str:
    return yaml.dump(obj, Dumper=_Dumper, sort_keys=False)


class BagError(Exception):
    """A bag could not be written or read; the message names the file and the problem."""


# ----------------------------------------------------------------------------------------
# Message definitions, exactly as rosbag2's LocalMessageDefinitionSource builds them
# ----------------------------------------------------------------------------------------

# Field types at line starts ("foo_msgs/Bar" in "foo_msgs/Bar[] bar"); same regex as rosbag2.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
               'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'}
_TYPE_NAME = re.compile(r'^([a-zA-Z]\w*)/(?:(msg)/)?([a-zA-Z]\w*)$')


def _split_type(type_name: str) -> tuple[str, str]:
    """'pkg/msg/Name' or 'pkg/Name' -> ('pkg', 'Name')."""
    m = _TYPE_NAME.match(type_name)
    if not m:
        raise BagError(f'message type {type_name!r} is not of the form pkg/msg/Name')
    return m.group(1), m.group(3)


def _share_file(pkg: str, name: str, ext: str) -> Path | None:
    # ament prefixes first (a sourced workspace), then this interpreter's prefix (PyPI wheels
    # put share/<pkg>/msg/*.msg under the venv without setting AMENT_PREFIX_PATH).
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for prefix in [*prefixes, sys.prefix]:
        path = Path(prefix, 'share', pkg, 'msg', name + ext)
        if path.is_file():
            return path
    return None


def message_definition(type_name: str) -> str:
    """Full ``ros2msg`` text of a type: its .msg, then each dependency (depth first, sorted,
    once) after a line of 80 '=' and ``MSG: pkg/Type`` -- byte-identical to rosbag2."""
    seen: set[str] = set()

    def text_of(dep: str) -> str:
        pkg, name = _split_type(dep)
        path = _share_file(pkg, name, '.msg')
        if path is None:
            raise FileNotFoundError(dep)
        text = path.read_text(encoding='utf-8')
        out = text
        deps = set()
        for m in _MSG_FIELD_TYPE.finditer(text):
            t = m.group(1)
            if t not in _PRIMITIVES:
                deps.add(t if '/' in t else f'{pkg}/{t}')
        for d in sorted(deps):  # std::set order
            if d not in seen:
                seen.add(d)
                out += '\n' + '=' * 80 + '\nMSG: ' + d + '\n' + text_of(d)
        return out

    try:
        return text_of(type_name)
    except FileNotFoundError as missing:
        # No .msg on disk: fall back to rosbags' built-in Jazzy types (comments stripped).
        try:
            from rosbags.typesys import Stores, get_typestore
            return get_typestore(Stores.ROS2_JAZZY).generate_msgdef(type_name, ros_version=2)[0]
        except Exception:
            raise BagError(f'no .msg definition found for {missing} (needed by {type_name}); '
                           'searched AMENT_PREFIX_PATH and sys.prefix share dirs') from None


def _type_hash(type_name: str) -> str:
    """RIHS01 type description hash from the interface's .json, or '' if unavailable."""
    pkg, name = _split_type(type_name)
    path = _share_file(pkg, name, '.json')
    try:
        hashes = json.loads(path.read_text())['type_hashes'] if path else []
        return next(h['hash_string'] for h in hashes if h['type_name'] == f'{pkg}/msg/{name}')
    except Exception:
        return ''


# ----------------------------------------------------------------------------------------
# Writer
# ----------------------------------------------------------------------------------------

@dataclass
class _Topic:
    type_name: str
    qos: list[dict]
    channel_id: int = 0  # assigned by the writer thread
    count: int = 0


_CLOSE = object()


class BagWriter:
    """Records serialized messages into a rosbag2 MCAP bag directory.

    ``write()`` only puts onto a bounded queue; a background thread compresses and writes.

    :param path: bag directory (created; must not already hold a bag of the same name).
    :param chunk_seconds: wall time (s) after which an open chunk is finished and the file
        flushed -- the most data a crash (SIGKILL) can lose.
    :param queue_size: most messages waiting for the writer thread; more are dropped.
    :param queue_bytes: most payload bytes waiting; more are dropped.
    :param compression: 'zstd', 'lz4' or 'none' (chunk compression).
    :param chunk_bytes: a chunk is also finished once it holds this many (uncompressed) bytes.
    """

    def __init__(self, path: str | os.PathLike, *, chunk_seconds: float = 1.0,
                 queue_size: int = 10000, compression: str = 'zstd',
                 queue_bytes: int = _DEFAULT_QUEUE_BYTES, chunk_bytes: int = _CHUNK_BYTES):
        self.path = Path(path)
        self.mcap_path = self.path / f'{self.path.name}_0.mcap'
        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE, '': CompressionType.NONE}.get(compression)
        if comp is None:
            raise ValueError(f'compression must be zstd, lz4 or none, not {compression!r}')
        self.chunk_seconds = float(chunk_seconds)
        self.queue_size = int(queue_size)
        self.queue_bytes = int(queue_bytes)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._file = open(self.mcap_path, 'xb')  # never overwrite a recording
        except OSError as e:
            raise BagError(f'cannot create bag file {self.mcap_path}: {e}') from e
        self._mcap = Writer(self._file, chunk_size=int(chunk_bytes), compression=comp)
        self._mcap.start(profile='ros2', library='balloon_sim_ros.bag (mcap python)')

        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}  # type name -> MCAP schema id (set by the thread)
        self._hashes: dict[str, str] = {}   # type name -> RIHS01 hash
        self._reg_lock = threading.Lock()  # write() takes it only for a topic's 1st message
        # SimpleQueue.put is reentrant (safe even if a signal handler calls close() while the
        # interrupted thread is inside write()).  Backlog bytes = enqueued - dequeued; the
        # producers' counter may lose an update under contention, which only loosens the cap.
        self._q: SimpleQueue = SimpleQueue()
        self._enq_bytes = 0
        self._deq_bytes = 0
        self._dropped = 0
        self._drop_warned_at = 0.0
        self._drop_warned_count = 0
        self._written = 0
        self._bytes = 0
        self._file_bytes = 0
        self._t_min: int | None = None
        self._t_max = 0
        self._accepting = True
        self._close_lock = threading.RLock()  # reentrant: a signal handler may re-enter
        self._closed = False
        self.error: BaseException | None = None  # set if the writer thread failed
        self._sink = self._mcap.add_message  # test hook: replace to simulate a slow disk
        self._thread = threading.Thread(target=self._run, name=f'BagWriter[{self.path.name}]',
                                        daemon=True)
        self._thread.start()
        atexit.register(self.close)  # daemon thread: make interpreter exit still finalise

    # -- caller side -------------------------------------------------------------------
    def register(self, topic: str, type_name: str, qos: dict | None = None) -> None:
        """Declare a topic (idempotent).  ``qos`` overrides entries of ``DEFAULT_QOS``.

        Raises ``BagError`` if the type is unknown or the topic has another type."""
        with self._reg_lock:
            t = self._topics.get(topic)
            if t is not None:
                if t.type_name != type_name:
                    raise BagError(f'{self.mcap_path}: topic {topic} already has type '
                                   f'{t.type_name}, not {type_name}')
                return
            if type_name not in self._hashes:
                # Build the definition here so errors reach the caller; the thread registers.
                text = message_definition(type_name)
                self._hashes[type_name] = _type_hash(type_name)
                self._q.put(('schema', type_name, text))
            t = _Topic(type_name, [{**DEFAULT_QOS, **(qos or {})}])
            self._q.put(('channel', topic, t))  # queued before any message of the topic
            self._topics[topic] = t

    def write(self, topic: str, type_name: str, cdr_bytes: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> bool:
        """Queue one CDR-serialized message (not copied: do not mutate it afterwards).

        :param log_time_ns: receive/record time, ns since the epoch (or sim epoch), >= 0.
        :param publish_time_ns: defaults to ``log_time_ns``.
        :returns: False if the message was dropped (queue full, or writer closed/failed).
        """
        # Bad times would break the MCAP record mid-write in the thread: refuse them here.
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        if not (0 <= log_time_ns < 1 << 64 and 0 <= publish_time_ns < 1 << 64):
            raise ValueError(f'times must be uint64 ns, got {log_time_ns}, {publish_time_ns}')
        t = self._topics.get(topic)
        if t is None or t.type_name != type_name:
            self.register(topic, type_name)
        if not self._accepting:
            self._dropped += 1
            return False
        n = len(cdr_bytes)
        backlog = self._enq_bytes - self._deq_bytes
        if self._q.qsize() >= self.queue_size or backlog + n > self.queue_bytes:
            self._drop()
            return False
        self._enq_bytes += n
        self._q.put((topic, cdr_bytes, log_time_ns, publish_time_ns))
        return True

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Store an MCAP metadata record (e.g. 'balloon_sim_ros/params' -> YAML strings)."""
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
            raise TypeError('metadata keys and values must be str')
        if self._accepting:
            self._q.put(('metadata', name, dict(data)))  # never dropped

    def _drop(self) -> None:
        self._dropped += 1
        now = time.monotonic()
        if now - self._drop_warned_at >= _DROP_WARN_PERIOD_S:
            _log.warning('%s: writer queue full, dropped %d message(s) (%d in total)',
                         self.mcap_path, self._dropped - self._drop_warned_count, self._dropped)
            self._drop_warned_at, self._drop_warned_count = now, self._dropped

    @property
    def dropped(self) -> int:
        """Messages dropped because the queue was full (or the writer was closed/failed)."""
        return self._dropped

    def stats(self) -> dict[str, int]:
        """messages_written, dropped, bytes (message payload), file_bytes (on disk so far)."""
        return {'messages_written': self._written, 'dropped': self._dropped,
                'bytes': self._bytes, 'file_bytes': self._file_bytes}

    def close(self) -> None:
        """Write what is queued, finish the MCAP summary and metadata.yaml.  Idempotent;
        may be called from any thread, atexit, or a signal handler."""
        with self._close_lock:
            first, self._closed = not self._closed, True
        if first:
            self._accepting = False
            self._q.put(_CLOSE)
            atexit.unregister(self.close)
        self._thread.join()  # also on a re-entrant call, so the caller can rely on the file
        if first and self.error is not None:
            _log.error('%s: recording failed: %r', self.mcap_path, self.error)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- writer thread -----------------------------------------------------------------
    def _run(self) -> None:
        try:
            deadline = time.monotonic() + self.chunk_seconds
            while True:
                try:
                    item = self._q.get_nowait()
                except Empty:
                    # Poll rather than block in get(): then write() never pays for waking us.
                    time.sleep(_POLL_S)
                    item = None
                if item is _CLOSE:
                    break
                if item is not None:
                    self._handle(item)
                if time.monotonic() >= deadline:
                    self._mcap.flush()  # finish the chunk + flush: what a crash keeps
                    self._file_bytes = self._file.tell()
                    deadline = time.monotonic() + self.chunk_seconds
            while True:  # drain what was queued before close()
                try:
                    item = self._q.get_nowait()
                except Empty:
                    break
                if item is not _CLOSE:
                    self._handle(item)
            self._finish()
        except BaseException as e:  # disk full etc.: stop recording, keep what is on disk
            self.error, self._accepting = e, False
            _log.exception('%s: bag writer thread failed', self.mcap_path)
            try:
                self._file.close()
            except OSError:
                pass

    def _handle(self, item: tuple) -> None:
        kind = item[0]
        if kind == 'schema':
            self._schemas[item[1]] = self._mcap.register_schema(item[1], 'ros2msg',
                                                                 item[2].encode())
        elif kind == 'channel':
            t = item[2]
            meta = {'offered_qos_profiles': _yaml(t.qos),
                    'topic_type_hash': self._hashes.get(t.type_name, '')}
            t.channel_id = self._mcap.register_channel(
                item[1], 'cdr', self._schemas[t.type_name], meta)
        elif kind == 'metadata':
            self._mcap.add_metadata(item[1], item[2])
        else:
            topic, data, log_ns, pub_ns = item
            self._deq_bytes += len(data)
            t = self._topics[topic]
            self._sink(t.channel_id, log_ns, data, pub_ns)
            t.count += 1
            self._written += 1
            self._bytes += len(data)
            self._t_min = log_ns if self._t_min is None else min(self._t_min, log_ns)
            self._t_max = max(self._t_max, log_ns)

    def _finish(self) -> None:
        info = self._bag_info()
        # rosbag2's MCAP plugin keeps a copy of metadata.yaml in the file ("ros2 bag reindex").
        self._mcap.add_metadata('rosbag2', {
            'serialized_metadata': _yaml(info)})
        self._mcap.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file_bytes = self._file.tell()
        self._file.close()
        meta = self.path / 'metadata.yaml'
        tmp = meta.with_suffix('.yaml.tmp')
        tmp.write_text(_yaml({'rosbag2_bagfile_information': info}))
        tmp.replace(meta)

    def _bag_info(self) -> dict:
        start = self._t_min or 0
        duration = self._t_max - start if self._t_min is not None else 0
        name = self.mcap_path.name
        return {
            'version': 9,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self._written,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': topic, 'type': t.type_name, 'serialization_format': 'cdr',
                    # v9 stores a list (older versions: a YAML string); rosbags takes both.
                    'offered_qos_profiles': t.qos,
                    'type_description_hash': self._hashes.get(t.type_name, ''),
                }, 'message_count': t.count}
                for topic, t in self._topics.items()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [name],
            'files': [{'path': name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': self._written}],
            'custom_data': None,
            'ros_distro': 'jazzy',
        }


def install_signal_handlers(writer: BagWriter, signals=(signal.SIGINT, signal.SIGTERM)):
    """Close ``writer`` on SIGINT/SIGTERM, then run the previous handler (or the default
    action, so the process still ends).  Main thread only.  A node using rclpy's own signal
    handling can instead just call ``writer.close()`` on its shutdown path."""
    previous = {}

    def handler(signum, frame):
        writer.close()
        prev = previous.get(signum)
        if callable(prev):
            prev(signum, frame)
        elif prev != signal.SIG_IGN:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    for s in signals:
        previous[s] = signal.signal(s, handler)
    return previous  # {signal: previous handler}, to restore them


# ----------------------------------------------------------------------------------------
# Reader
# ----------------------------------------------------------------------------------------

@dataclass
class _Chunk:
    """A chunk (or a loose message record) located at ``offset`` of one file."""
    file: _File
    offset: int
    start: int
    end: int
    channel_ids: set | None  # None: unknown, read it to find out


@dataclass
class _File:
    path: Path
    channels: dict[int, tuple[str, str]] = field(default_factory=dict)  # id -> (topic, type)
    chunks: list[_Chunk] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: str = ''  # why the file ends early, '' if complete


def _open(path: Path):
    try:
        return open(path, 'rb')
    except OSError as e:
        raise BagError(f'cannot open bag file {path}: {e.strerror}') from None


def _parse(record_cls, body: bytes):
    return record_cls.read(ReadDataStream(io.BytesIO(body)))


class BagReader:
    """Reads one bag (its .mcap files in order); see ``open_bag``.

    :ivar truncated: True if a file ended early (crash) or had a corrupt record; what came
        before it is still read.
    :ivar problems: human-readable description of each such problem.
    """

    def __init__(self, files: list[Path], strict: bool = False):
        self.files = [self._index(Path(p)) for p in files]
        self.problems = [f'{f.path}: {f.truncated}' for f in self.files if f.truncated]
        self.truncated = bool(self.problems)
        for p in self.problems:
            if strict:
                raise BagError(p)
            _log.warning('%s', p)

    # -- indexing ----------------------------------------------------------------------
    def _index(self, path: Path) -> _File:
        f = _File(path)
        with _open(path) as fh:
            if fh.read(8) != MCAP_MAGIC:
                raise BagError(f'{path} is not an MCAP file (bad magic)')
            try:
                if self._index_from_summary(fh, f):
                    return f
            except Exception as e:  # bad summary: fall back to scanning the data section
                _log.warning('%s: summary section unreadable (%s); scanning the file', path, e)
            f = _File(path)
            self._scan(fh, f)
        return f

    @staticmethod
    def _index_from_summary(fh, f: _File) -> bool:
        size = fh.seek(0, io.SEEK_END)
        fh.seek(-8, io.SEEK_END)
        if size < 8 + 29 + 8 or fh.read(8) != MCAP_MAGIC:
            return False  # no footer: the recording did not finish
        fh.seek(0)
        summary = SeekingReader(fh).get_summary()
        if summary is None or (not summary.chunk_indexes and summary.statistics
                               and summary.statistics.message_count):
            return False  # no usable index (e.g. unchunked file): scan it
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            f.channels[cid] = (ch.topic, schema.name if schema else '')
        f.chunks = [_Chunk(f, ci.chunk_start_offset, ci.message_start_time,
                           ci.message_end_time, set(ci.message_index_offsets) or None)
                    for ci in summary.chunk_indexes]
        for mi in summary.metadata_indexes:
            fh.seek(mi.offset)
            op, length = struct.unpack('<BQ', fh.read(9))
            if op != Opcode.METADATA:
                raise McapError(f'metadata index points at opcode {op}')
            m = _parse(Metadata, fh.read(length))
            f.metadata[m.name] = m.metadata
        return True

    @staticmethod
    def _scan(fh, f: _File) -> None:
        """Walk the records after the magic; stop (and say why) at the first bad one."""
        size = fh.seek(0, io.SEEK_END)
        pos = fh.seek(8)
        schemas: dict[int, str] = {}
        first = True
        while True:
            head = fh.read(9)
            if len(head) < 9:
                f.truncated = (f'file ends at byte {size} without a footer (recording did not '
                               'finish: crash or still being written)')
                if first:
                    raise BagError(f'{f.path}: MCAP file holds no header ({size} bytes)')
                return
            op, length = struct.unpack('<BQ', head)
            if first and (op != Opcode.HEADER or length > size - pos - 9):
                raise BagError(f'{f.path} is not an MCAP file (no valid header record)')
            first = False
            if length > size - pos - 9:
                f.truncated = (f'truncated inside a record (opcode 0x{op:02x}) at byte {pos}; '
                               f'reading the {len(f.chunks)} complete chunk(s) before it')
                return
            body = fh.read(length)
            try:
                if op == Opcode.CHUNK:
                    records = breakup_chunk(_parse(Chunk, body), validate_crc=True)
                    ids = set()
                    times = []
                    for r in records:
                        if isinstance(r, Schema):
                            schemas[r.id] = r.name
                        elif isinstance(r, Channel):
                            f.channels[r.id] = (r.topic, schemas.get(r.schema_id, ''))
                        elif isinstance(r, Message):
                            ids.add(r.channel_id)
                            times.append(r.log_time)
                    if times:
                        f.chunks.append(_Chunk(f, pos, min(times), max(times), ids))
                elif op == Opcode.SCHEMA:
                    r = _parse(Schema, body)
                    schemas[r.id] = r.name
                elif op == Opcode.CHANNEL:
                    r = _parse(Channel, body)
                    f.channels[r.id] = (r.topic, schemas.get(r.schema_id, ''))
                elif op == Opcode.MESSAGE:
                    r = Message.read(ReadDataStream(io.BytesIO(body)), length)
                    f.chunks.append(_Chunk(f, pos, r.log_time, r.log_time, {r.channel_id}))
                elif op == Opcode.METADATA:
                    m = _parse(Metadata, body)
                    f.metadata[m.name] = m.metadata
                elif op == Opcode.FOOTER:
                    return
            except Exception as e:
                f.truncated = (f'corrupt record (opcode 0x{op:02x}) at byte {pos}: {e}; '
                               f'reading the {len(f.chunks)} complete chunk(s) before it')
                return
            pos += 9 + length

    # -- queries -----------------------------------------------------------------------
    def topics(self) -> dict[str, str]:
        """{topic: type_name} of every channel in the bag."""
        return {topic: type_name for f in self.files for topic, type_name in f.channels.values()}

    def metadata(self) -> dict[str, dict[str, str]]:
        """MCAP metadata records by name (later files win), e.g. 'balloon_sim_ros/params'."""
        out: dict[str, dict[str, str]] = {}
        for f in self.files:
            out.update(f.metadata)
        return out

    def messages(self, topics=None, start_ns: int | None = None
                 ) -> Iterator[tuple[str, str, bytes, int]]:
        """Yield (topic, type_name, cdr_bytes, log_time_ns) in log-time order.

        :param topics: iterable of topic names to keep (default: all).
        :param start_ns: skip messages logged before this time (ns).
        Chunks are read lazily, only while they can hold the next message in time order.
        """
        want = None if topics is None else set([topics] if isinstance(topics, str) else topics)
        chunks = []
        for f in self.files:
            ids = {cid for cid, (topic, _) in f.channels.items() if want is None or topic in want}
            chunks += [c for c in f.chunks if (start_ns is None or c.end >= start_ns)
                       and (c.channel_ids is None or c.channel_ids & ids)]
        chunks.sort(key=lambda c: c.start)
        handles: dict[Path, Any] = {}
        heap: list = []
        seq = 0  # tie-break: file order for equal log times
        try:
            i = 0
            while i < len(chunks) or heap:
                # Open every chunk that may hold a message earlier than the heap's first.
                while i < len(chunks) and (not heap or chunks[i].start <= heap[0][0]):
                    c = chunks[i]
                    i += 1
                    fh = handles.get(c.file.path) or handles.setdefault(
                        c.file.path, _open(c.file.path))
                    for m in self._read_chunk(fh, c):
                        entry = c.file.channels.get(m.channel_id)
                        if entry and (want is None or entry[0] in want) and (
                                start_ns is None or m.log_time >= start_ns):
                            heapq.heappush(heap, (m.log_time, seq, entry, m.data))
                            seq += 1
                if heap:
                    t, _, (topic, type_name), data = heapq.heappop(heap)
                    yield topic, type_name, data, t
        finally:
            for fh in handles.values():
                fh.close()

    @staticmethod
    def _read_chunk(fh, c: _Chunk) -> list[Message]:
        try:
            fh.seek(c.offset)
            op, length = struct.unpack('<BQ', fh.read(9))
            body = fh.read(length)
            if op == Opcode.MESSAGE:
                return [Message.read(ReadDataStream(io.BytesIO(body)), length)]
            if op != Opcode.CHUNK:
                raise McapError(f'expected a chunk record, found opcode 0x{op:02x}')
            return [r for r in breakup_chunk(_parse(Chunk, body), validate_crc=True)
                    if isinstance(r, Message)]
        except Exception as e:
            raise BagError(f'{c.file.path}: corrupt chunk at byte {c.offset}: {e}') from None

    def decoded(self, topics=None, start_ns: int | None = None
                ) -> Iterator[tuple[str, Any, int]]:
        """Like ``messages()`` but yields (topic, rclpy message object, log_time_ns)."""
        from rclpy.serialization import deserialize_message
        classes: dict[str, Any] = {}
        for topic, type_name, data, t in self.messages(topics, start_ns):
            cls = classes.get(type_name) or classes.setdefault(type_name, _msg_class(type_name))
            try:
                msg = deserialize_message(data, cls)
            except Exception as e:
                raise BagError(f'cannot deserialize a {type_name} on {topic} at {t} ns: {e}'
                               ) from None
            yield topic, msg, t

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        pass  # files are opened per query


def _msg_class(type_name: str):
    try:
        from rosidl_runtime_py.utilities import get_message
        return get_message(type_name)
    except ImportError:
        pass
    pkg, name = _split_type(type_name)
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {type_name} is not installed (no {pkg}.msg.{name})'
                       ) from None


def open_bag(path: str | os.PathLike, *, strict: bool = False) -> BagReader:
    """Open a bag directory (files from its metadata.yaml, else its *.mcap) or one .mcap.

    A file cut short (crash) or with a corrupt record is read up to that point, with
    ``reader.truncated`` set and a warning logged -- or ``BagError`` if ``strict``.
    Missing paths and non-MCAP files always raise ``BagError``.
    """
    p = Path(path)
    if p.is_dir():
        files: list[Path] = []
        meta = p / 'metadata.yaml'
        if meta.is_file():
            try:
                info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
                files = [p / name for name in info['relative_file_paths']]
            except Exception as e:
                raise BagError(f'{meta}: not a rosbag2 metadata file ({e})') from None
            if info.get('storage_identifier') != 'mcap':
                raise BagError(f'{meta}: storage {info.get("storage_identifier")!r} is not mcap')
        files = files or sorted(p.glob('*.mcap'))
        if not files:
            raise BagError(f'{p}: bag directory holds no .mcap file')
    elif p.is_file():
        files = [p]
    else:
        raise BagError(f'bag not found: {p}')
    return BagReader(files, strict=strict)
