"""balloon_commander: play a timed scenario of commands to the balloon_sim node at SIM times.

    balloon_commander config/scenarios/default.yaml [--no-reset] [--ros-args -r __ns:=/b1]

A scenario is a YAML list (or a mapping with a ``commands:`` list) of entries; each has a sim time
``t`` (s, >= 0) and one or more commands, sent in this order when several share an entry:

    - {t: 0.0, inflate: 0.15}                          # mol/s, 0..100 (0 stops)
    - {t: 4.0, outlet: [0.1, 0, -0.05], frame: balloon} # m; frame: balloon (default) or world
    - {t: 4.0, outlet_direction: [0, 1, 0]}            # body frame; [0, 0, 0] = surface normal
    - {t: 4.5, release: 1.0}                           # outlet opening 0..1
    - {t: 6.0, reset: true}                            # call the reset service
    - {t: 8, end: true}                                # the scenario ends here

Entries are played in time order (file order for equal times).  Errors name the file, the line
and the entry.  The commander waits until the node's subscriptions match its publishers and
/clock arrives, calls ``reset`` (unless --no-reset) so the scenario starts at t = 0, then publishes
each entry once /clock reaches its time.  With real_time_factor 0 (as fast as possible) a
command lands within a frame or two of its time.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

COMMANDS = ('outlet', 'outlet_direction', 'inflate', 'release', 'reset', 'end')  # send order
KEYS = ('t', 'frame') + COMMANDS
DEFAULT_SCENARIO = 'config/scenarios/default.yaml'


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file, line and entry."""


@dataclass
class Entry:
    t: float
    commands: dict[str, Any]  # command -> value, in COMMANDS order
    frame: str = ''
    line: int = 0
    index: int = 0

    def describe(self) -> str:
        parts = []
        for k, v in self.commands.items():
            if k in ('reset', 'end'):
                parts.append(k)
            elif isinstance(v, list):
                parts.append(f"{k} [{', '.join(f'{c:g}' for c in v)}]"
                             + (f" in '{self.frame}'" if k != 'inflate' and self.frame else ''))
            else:
                parts.append(f'{k} {v:g}')
        return ', '.join(parts)


@dataclass
class Scenario:
    entries: list[Entry]
    source: str = '<string>'
    end_time: float | None = None  # time of the `end` entry, if any

    @property
    def duration(self) -> float:
        if self.end_time is not None:
            return self.end_time
        return max((e.t for e in self.entries), default=0.0)

    def topics(self) -> set[str]:
        return {k for e in self.entries for k in e.commands if k not in ('reset', 'end')}


class _LineLoader(yaml.SafeLoader):
    """SafeLoader that remembers the line of every mapping (as key '__line__')."""


def _construct_mapping(loader, node, deep=False):
    mapping = yaml.SafeLoader.construct_mapping(loader, node, deep=deep)
    mapping['__line__'] = node.start_mark.line + 1
    return mapping


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _number(value, what, lo=None, hi=None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{what} must be a number, got {value!r}')
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f'{what} must be finite, got {value!r}')
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ValueError(f'{what} must be in {lo:g}..{hi:g}, got {value!r}')
    return v


def _vector(value, what) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError(f'{what} must be a list of 3 numbers [x, y, z], got {value!r}')
    return [_number(c, what) for c in value]


def parse_scenario(text: str, source: str = '<string>') -> Scenario:
    """Parse and validate scenario YAML (raises ScenarioError naming source:line)."""
    try:
        data = yaml.load(text, Loader=_LineLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.YAMLError as e:
        raise ScenarioError(f'{source}: not valid YAML: {e}') from None
    if isinstance(data, dict) and 'commands' in data:
        extra = set(data) - {'commands', '__line__'}
        if extra:
            raise ScenarioError(f"{source}:{data['__line__']}: unknown top-level key(s) "
                                f"{sorted(extra)} (expected only 'commands')")
        data = data['commands']
    if not isinstance(data, list):
        raise ScenarioError(f'{source}: a scenario is a list of entries like '
                            "'- {t: 0.0, inflate: 0.15}' (or a mapping with a 'commands' list)")
    entries: list[Entry] = []
    end_time = None
    for i, raw in enumerate(data):
        if not isinstance(raw, dict):
            raise ScenarioError(f'{source}: entry {i + 1}: must be a mapping like '
                                f"'{{t: 1.0, inflate: 0.1}}', got {raw!r}")
        line = raw.pop('__line__', 0)
        where = f'{source}:{line}: entry {i + 1}'
        try:
            unknown = [k for k in raw if k not in KEYS]
            if unknown:
                raise ValueError(f"unknown key(s) {unknown} (known: {', '.join(KEYS)})")
            if 't' not in raw:
                raise ValueError("missing the sim time 't' (seconds)")
            t = _number(raw['t'], 't', 0.0, 1e9)
            cmds: dict[str, Any] = {}
            for key in COMMANDS:
                if key not in raw:
                    continue
                v = raw[key]
                if key == 'inflate':
                    cmds[key] = _number(v, 'inflate (mol/s)', 0.0, 100.0)
                elif key == 'release':
                    cmds[key] = _number(v, 'release (outlet opening)', 0.0, 1.0)
                elif key in ('outlet', 'outlet_direction'):
                    cmds[key] = _vector(v, key)
                elif v is not True:
                    raise ValueError(f'{key} must be true, got {v!r}')
                else:
                    cmds[key] = True
            if not cmds:
                raise ValueError(f"no command (one of {', '.join(COMMANDS)})")
            frame = raw.get('frame', '')
            if not isinstance(frame, str):
                raise ValueError(f'frame must be a frame name, got {frame!r}')
            if 'frame' in raw and not ({'outlet', 'outlet_direction'} & set(cmds)):
                raise ValueError("'frame' applies to outlet / outlet_direction only")
            if end_time is not None:
                raise ValueError(f'comes after the end entry (t = {end_time:g})')
            if 'end' in cmds:
                end_time = t
                if entries and t < max(e.t for e in entries):
                    raise ValueError(f'end at t = {t:g} is before earlier entries')
        except ValueError as e:
            raise ScenarioError(f'{where}: {e}') from None
        entries.append(Entry(t=t, commands=cmds, frame=frame, line=line, index=i + 1))
    if not entries:
        raise ScenarioError(f'{source}: the scenario has no entries')
    entries.sort(key=lambda e: e.t)  # stable: file order for equal times
    return Scenario(entries, source, end_time)


def load_scenario(path: str | Path) -> Scenario:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ScenarioError(f'cannot read scenario {p}: {e.strerror or e}') from None
    return parse_scenario(text, str(p))


def find_scenario(name: str | None = None) -> Path:
    """A scenario path as given, else in this package's share (installed) or source tree."""
    name = name or DEFAULT_SCENARIO
    p = Path(name)
    if p.exists():
        return p
    candidates = [Path(__file__).resolve().parents[1] / name]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.insert(0, Path(get_package_share_directory('balloon_sim_ros')) / name)
    except Exception:  # noqa: BLE001 - not installed
        pass
    for c in candidates:
        if c.exists():
            return c
    return p


# ---- ROS side -------------------------------------------------------------------------------------
def make_commander(node_name: str = 'balloon_commander', context=None):
    """The commander node: publishers for the commands, /clock, the reset client."""
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64
    from std_srvs.srv import Trigger

    class Commander(Node):
        def __init__(self):
            super().__init__(node_name, context=context)
            qos = QoSProfile(depth=10)
            self.pubs = {'inflate': self.create_publisher(Float64, 'inflate', qos),
                         'release': self.create_publisher(Float64, 'release', qos),
                         'outlet': self.create_publisher(PointStamped, 'outlet', qos),
                         'outlet_direction': self.create_publisher(Vector3Stamped, 'outlet_direction', qos)}
            self.reset_client = self.create_client(Trigger, 'reset')
            self.sim_time = None  # s, latest /clock
            self._clock_msgs = 0
            self.create_subscription(Clock, '/clock', self._on_clock,
                                     QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))

        def _on_clock(self, msg):
            self.sim_time = msg.clock.sec + msg.clock.nanosec * 1e-9
            self._clock_msgs += 1

        def send(self, entry: Entry):
            for key, value in entry.commands.items():
                if key in ('inflate', 'release'):
                    self.pubs[key].publish(Float64(data=float(value)))
                elif key == 'outlet':
                    msg = PointStamped()
                    msg.header.frame_id = entry.frame
                    msg.point.x, msg.point.y, msg.point.z = value
                    self.pubs[key].publish(msg)
                elif key == 'outlet_direction':
                    msg = Vector3Stamped()
                    msg.header.frame_id = entry.frame
                    msg.vector.x, msg.vector.y, msg.vector.z = value
                    self.pubs[key].publish(msg)

    return Commander()


class CommanderError(RuntimeError):
    pass


def play(node, executor, scenario: Scenario, *, reset: bool = True, timeout: float = 60.0,
         should_stop=lambda: False, log=None) -> float:
    """Play ``scenario`` through ``node`` (from make_commander), spinning ``executor`` (which may
    hold other nodes too).  Returns the sim time of the end.  Raises CommanderError on timeouts."""
    from std_srvs.srv import Trigger
    log = log or node.get_logger().info

    def spin_until(pred, what, limit=timeout, while_clock_moves=False):
        """Spin until pred(); give up after ``limit`` s (of no /clock progress, if
        ``while_clock_moves``: a slow sim may take long but must keep going)."""
        deadline = time.monotonic() + limit
        last = node._clock_msgs
        while not pred():
            if should_stop():
                raise CommanderError('stopped')
            if while_clock_moves and node._clock_msgs != last:
                last, deadline = node._clock_msgs, time.monotonic() + limit
            if time.monotonic() > deadline:
                raise CommanderError(f'timed out after {limit:g} s waiting for {what}')
            executor.spin_once(timeout_sec=0.01)

    needed = sorted(scenario.topics())
    spin_until(lambda: all(node.pubs[k].get_subscription_count() > 0 for k in needed),
               'the balloon_sim node to subscribe to ' + ', '.join(node.pubs[k].topic_name for k in needed))
    spin_until(lambda: node.sim_time is not None, '/clock from the balloon_sim node')
    uses_reset = reset or any('reset' in e.commands for e in scenario.entries)
    if uses_reset:
        spin_until(node.reset_client.service_is_ready, f'the {node.reset_client.srv_name} service')

    def do_reset():
        before = node.sim_time
        count = node._clock_msgs
        future = node.reset_client.call_async(Trigger.Request())
        spin_until(future.done, 'the reset response')
        res = future.result()
        if not res.success:
            raise CommanderError(f'reset failed: {res.message}')
        # Wait for /clock from after the reset (it restarts at 0).
        spin_until(lambda: node._clock_msgs > count and (before < 0.05 or node.sim_time < before),
                   '/clock after the reset')

    if reset:
        do_reset()
        log(f'{scenario.source}: reset the simulation; playing {len(scenario.entries)} entries '
            f'over {scenario.duration:g} s of sim time')
    t_end = scenario.duration
    for e in scenario.entries:
        spin_until(lambda: node.sim_time + 1e-6 >= e.t, f'sim time {e.t:g} s (the /clock stopped)',
                   limit=min(timeout, 10.0), while_clock_moves=True)
        if 'reset' in e.commands:
            do_reset()
        node.send(e)
        log(f't = {node.sim_time:7.3f} s  (entry {e.index}, line {e.line}, due {e.t:g} s): {e.describe()}')
        if 'end' in e.commands:
            break
    return t_end


def main(args=None) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    argv = remove_ros_args(sys.argv if args is None else args)[1:]
    ap = argparse.ArgumentParser(prog='balloon_commander', description=__doc__.split('\n\n')[0])
    ap.add_argument('scenario', nargs='?', default=None,
                    help=f'scenario YAML (default: {DEFAULT_SCENARIO} of this package)')
    ap.add_argument('--no-reset', action='store_true',
                    help='do not reset the sim first: times are then absolute sim times')
    ap.add_argument('--timeout', type=float, default=60.0,
                    help='seconds to wait for the node (discovery, /clock)')
    ap.add_argument('--check', action='store_true', help='only validate the scenario and exit')
    opts = ap.parse_args(argv)
    try:
        scenario = load_scenario(find_scenario(opts.scenario))
    except ScenarioError as e:
        print(f'balloon_commander: {e}', file=sys.stderr)
        return 2
    if opts.check:
        for e in scenario.entries:
            print(f'{e.t:8.3f} s  {e.describe()}')
        return 0

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    import signal
    stop = {'flag': False}

    def on_signal(signum, _frame):
        stop['flag'] = True
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = make_commander()
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    status = 0
    try:
        play(node, executor, scenario, reset=not opts.no_reset, timeout=opts.timeout,
             should_stop=lambda: stop['flag'])
        # Let the last messages leave before the publishers go away.
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    except CommanderError as e:
        if str(e) != 'stopped':
            node.get_logger().error(str(e))
            status = 1
    finally:
        executor.shutdown(timeout_sec=0.5)
        node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
