"""balloon_demo: the README's demo, end to end over real ROS topics.

    balloon_demo                       # config/scenarios/default.yaml, real time, out/
    balloon_demo --rtf 0 --out /tmp/o  # as fast as possible
    balloon_demo -p mesh.path:=meshes/round_2k6.obj -p solver.iterations:=20

1. starts the balloon_sim node as a subprocess (discovery on this host only), recording a bag to
   OUT/demo_bag, with ``duration`` = the scenario's end (counted from the commander's reset);
2. plays the scenario with the commander (in this process) at sim times;
3. collects pose / twist / pressure / volume / clock in a subscriber;
4. prints a summary table and writes the chart OUT/demo.png (pressure, volume, height, speed,
   spin vs sim time); the node's log goes to OUT/demo_node.log.

Exit status 0 on success (node ran to its duration, data complete and finite).
"""
from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_PARAMS = 'config/default.yaml'


def _share_file(name: str) -> Path:
    from .commander import find_scenario
    return find_scenario(name)


class Collector:
    """Subscribes to the node's state topics; keeps only data after the last reset."""

    def __init__(self, node):
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import FluidPressure
        from std_msgs.msg import Float64
        self.clear()
        qos = QoSProfile(depth=100)
        node.create_subscription(PoseStamped, 'pose', self._on_pose, qos)
        node.create_subscription(TwistStamped, 'twist', self._on_twist, qos)
        node.create_subscription(FluidPressure, 'pressure', self._on_pressure, qos)
        node.create_subscription(Float64, 'volume', self._on_volume, qos)
        node.create_subscription(Clock, '/clock', self._on_clock,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))

    def clear(self):
        self.pose, self.twist, self.pressure, self.volume, self.clock = [], [], [], [], []
        self._t = -1.0

    def _time(self, stamp) -> float:
        t = stamp.sec + stamp.nanosec * 1e-9
        if t < 0.25 and self._t > t + 0.25:  # the sim was reset: start over (topics interleave
            self.clear()                      # a little, so only a jump back to ~0 counts)
        self._t = max(self._t, t)
        return t

    def _on_pose(self, m):
        p = m.pose.position
        self.pose.append((self._time(m.header.stamp), p.x, p.y, p.z))

    def _on_twist(self, m):
        v, w = m.twist.linear, m.twist.angular
        self.twist.append((self._time(m.header.stamp), math.hypot(v.x, v.y, v.z),
                           math.hypot(w.x, w.y, w.z)))

    def _on_pressure(self, m):
        self.pressure.append((self._time(m.header.stamp), m.fluid_pressure))

    def _on_volume(self, m):  # no header: the latest sim time seen
        self.volume.append((max(self._t, 0.0), m.data))

    def _on_clock(self, m):
        t = self._time(m.clock)
        self.clock.append((time.monotonic(), t))

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: np.array(getattr(self, k), dtype=np.float64).reshape(-1, n)
               for k, n in (('pose', 4), ('twist', 3), ('pressure', 2), ('volume', 2), ('clock', 2))}
        for k in ('pose', 'twist', 'pressure', 'volume'):
            out[k] = out[k][np.argsort(out[k][:, 0], kind='stable')]
        return out


def _pump(stream, log_file, echo: bool):
    for line in iter(stream.readline, b''):
        log_file.write(line)
        log_file.flush()
        if echo:
            sys.stdout.write('[node] ' + line.decode(errors='replace'))
            sys.stdout.flush()


def summarise(data: dict, node_log: str, wall_s: float, dt: float) -> tuple[list, dict]:
    pose, twist, pressure, volume, clock = (data[k] for k in ('pose', 'twist', 'pressure', 'volume', 'clock'))
    vmax = float(volume[:, 1].max())
    d_eq = 2.0 * (3.0 * vmax / (4.0 * math.pi)) ** (1.0 / 3.0)
    t_end = float(clock[-1, 1])
    sim_span = clock[-1, 1] - clock[0, 1]
    wall_span = clock[-1, 0] - clock[0, 0]
    rtf = sim_span / wall_span if wall_span > 0 else float('nan')
    m = re.findall(r'after (\d+) frames; achieved real-time factor ([0-9.]+)', node_log)
    node_frames, node_rtf = (int(m[-1][0]), float(m[-1][1])) if m else (None, None)
    ip = int(np.argmax(pressure[:, 1]))
    iv = int(np.argmax(twist[:, 1]))
    iw = int(np.argmax(twist[:, 2]))
    stats = dict(peak_pressure=float(pressure[ip, 1]), peak_pressure_t=float(pressure[ip, 0]),
                 max_volume=vmax, d_eq=d_eq, final=pose[-1, 1:].tolist(), max_speed=float(twist[iv, 1]),
                 max_speed_t=float(twist[iv, 0]), max_spin=float(twist[iw, 2]), max_spin_t=float(twist[iw, 0]),
                 rtf=rtf, node_rtf=node_rtf, frames=round(t_end / dt), node_frames=node_frames,
                 t_end=t_end, wall=wall_s)
    rows = [
        ('peak pressure', f"{stats['peak_pressure']:.0f} Pa abs "
                          f"({stats['peak_pressure'] - pressure[0, 1]:+.0f} Pa) at t = {stats['peak_pressure_t']:.2f} s"),
        ('max volume', f"{vmax * 1e3:.2f} L (equivalent diameter {d_eq * 100:.1f} cm)"),
        ('final position', '({:.2f}, {:.2f}, {:.2f}) m'.format(*stats['final'])
                           + f' at t = {pose[-1, 0]:.2f} s'),
        ('max speed', f"{stats['max_speed']:.2f} m/s at t = {stats['max_speed_t']:.2f} s"),
        ('max spin rate', f"{stats['max_spin']:.1f} rad/s ({stats['max_spin'] / (2 * math.pi):.1f} rev/s) "
                          f"at t = {stats['max_spin_t']:.2f} s"),
        ('real-time factor', f'{rtf:.2f} during the scenario'
                             + (f' (node, whole run: {node_rtf:.2f})' if node_rtf is not None else '')),
        ('frames', f"{stats['frames']} of {dt * 1e3:.2f} ms = {t_end:.2f} s sim"
                   + (f' (node, incl. before the reset: {node_frames})'
                      if node_frames is not None and node_frames != stats['frames'] else '')),
        ('wall time', f'{wall_s:.1f} s'),
    ]
    return rows, stats


def print_table(rows, title='balloon_demo summary'):
    w = max(len(k) for k, _ in rows)
    line = '+' + '-' * (w + 2) + '+' + '-' * (max(len(v) for _, v in rows) + 2) + '+'
    print(f'\n{title}\n{line}')
    for k, v in rows:
        print(f'| {k:<{w}} | {v:<{len(line) - w - 7}} |')
    print(line)


def plot(data: dict, scenario, path: Path, ambient: float | None):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    pose, twist, pressure, volume = (data[k] for k in ('pose', 'twist', 'pressure', 'volume'))
    fig, axes = plt.subplots(5, 1, figsize=(9, 11), sharex=True)
    series = [(pressure[:, 0], pressure[:, 1] / 1e3, 'pressure (kPa, abs)'),
              (volume[:, 0], volume[:, 1] * 1e3, 'volume (L)'),
              (pose[:, 0], pose[:, 3], 'height z (m)'),
              (twist[:, 0], twist[:, 1], 'speed (m/s)'),
              (twist[:, 0], twist[:, 2], 'angular speed (rad/s)')]
    for ax, (t, y, label) in zip(axes, series):
        ax.plot(t, y, lw=1.5)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        for e in scenario.entries:
            ax.axvline(e.t, color='0.6', ls=':', lw=0.8)
    if ambient:
        axes[0].axhline(ambient / 1e3, color='tab:red', ls='--', lw=0.8, label='ambient')
        axes[0].legend(loc='upper right', fontsize=8)
    labels: dict[float, list[str]] = {}
    for e in scenario.entries:
        for k, v in e.commands.items():
            labels.setdefault(e.t, []).append(f'{k} {v:g}' if isinstance(v, float) else k)
    for t, words in labels.items():
        axes[0].annotate(', '.join(words), (t, 0.97), xycoords=('data', 'axes fraction'),
                         rotation=90, va='top', ha='right', fontsize=7, color='0.35')
    axes[-1].set_xlabel('sim time (s)')
    fig.suptitle(f'balloon_demo: {Path(scenario.source).name}')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='balloon_demo', description=__doc__.split('\n\n')[0])
    ap.add_argument('--scenario', default=None, help='scenario YAML (default: config/scenarios/default.yaml)')
    ap.add_argument('--params-file', default=None, help=f'node params file (default: {DEFAULT_PARAMS})')
    ap.add_argument('--out', default='out', help='output directory (default: out)')
    ap.add_argument('--rtf', type=float, default=1.0, help='real_time_factor of the node (0 = as fast as possible)')
    ap.add_argument('--no-record', action='store_true', help='do not record OUT/demo_bag')
    ap.add_argument('--quiet', action='store_true', help="do not echo the node's log")
    ap.add_argument('--timeout', type=float, default=60.0, help='s to wait for the node to come up')
    ap.add_argument('-p', dest='params', action='append', default=[], metavar='NAME:=VALUE',
                    help='extra node parameter (repeatable)')
    opts = ap.parse_args(argv)

    from .commander import ScenarioError, load_scenario
    try:
        scenario = load_scenario(_share_file(opts.scenario or 'config/scenarios/default.yaml'))
    except ScenarioError as e:
        print(f'balloon_demo: {e}', file=sys.stderr)
        return 2
    params_file = _share_file(opts.params_file or DEFAULT_PARAMS)
    if not params_file.exists():
        print(f'balloon_demo: params file {params_file} not found', file=sys.stderr)
        return 2
    out = Path(opts.out)
    out.mkdir(parents=True, exist_ok=True)
    bag = out / 'demo_bag'
    record = not opts.no_record and (Path(__file__).with_name('bag.py').exists())
    if record and bag.exists():
        if bag.is_dir() and all(p.suffix in ('.mcap', '.yaml', '.tmp') for p in bag.iterdir()):
            shutil.rmtree(bag)  # our previous recording
        else:
            print(f'balloon_demo: {bag} exists and does not look like a bag; remove it', file=sys.stderr)
            return 2

    # Network: this host only (a user's explicit setting wins).
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env = dict(os.environ)
    if (REPO / 'solver').is_dir():  # running from a source tree: the child must import it too
        env['PYTHONPATH'] = os.pathsep.join(p for p in (str(REPO), env.get('PYTHONPATH', '')) if p)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')

    duration = scenario.duration + 0.25
    cmd = [sys.executable, '-m', 'balloon_sim_ros.node', '--ros-args', '--params-file', str(params_file.resolve()),
           '-p', f'real_time_factor:={float(opts.rtf)!r}', '-p', f'duration:={float(duration)!r}']
    if record:
        cmd += ['-p', f'record:={bag.resolve()}']
    for p in opts.params:
        cmd += ['-p', p]

    import yaml
    try:
        defaults = yaml.safe_load(params_file.read_text())['balloon_sim']['ros__parameters']
        ambient = float(defaults['gas']['ambient_pressure'])
        dt = float(defaults['solver']['dt'])
    except Exception:  # noqa: BLE001
        ambient, dt = None, 1.0 / 60.0
    for p in opts.params:
        if p.startswith('solver.dt:='):
            dt = float(p.split(':=', 1)[1])

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from .commander import CommanderError, make_commander, play

    print(f"balloon_demo: scenario {scenario.source} ({scenario.duration:g} s), "
          f"node: {' '.join(cmd[1:])}")
    log_path = out / 'demo_node.log'
    log_file = open(log_path, 'wb')
    wall0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    pump = threading.Thread(target=_pump, args=(proc.stdout, log_file, not opts.quiet), daemon=True)
    pump.start()

    stop = {'flag': False}

    def on_signal(signum, _frame):
        stop['flag'] = True
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    collector_node = Node('balloon_demo')
    collector = Collector(collector_node)
    commander = make_commander('balloon_demo_commander')
    executor = SingleThreadedExecutor()
    executor.add_node(collector_node)
    executor.add_node(commander)
    status = 0
    try:
        try:
            play(commander, executor, scenario, reset=True, timeout=opts.timeout,
                 should_stop=lambda: stop['flag'] or proc.poll() is not None,
                 log=lambda s: print(f'[commander] {s}', flush=True))
        except CommanderError as e:
            if proc.poll() is not None:
                print(f'balloon_demo: the node exited (status {proc.returncode}) before the scenario '
                      f'finished; see {log_path}', file=sys.stderr)
            elif not stop['flag']:
                print(f'balloon_demo: {e}', file=sys.stderr)
            status = 1
        # The node stops itself at `duration`; keep collecting until then.
        limit = time.monotonic() + 30.0 + (duration / opts.rtf if opts.rtf > 0 else duration * 5)
        while proc.poll() is None and not stop['flag'] and time.monotonic() < limit:
            executor.spin_once(timeout_sec=0.05)
        for _ in range(10):  # what is still in flight
            executor.spin_once(timeout_sec=0.01)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        pump.join(5)
        log_file.close()
        executor.shutdown(timeout_sec=0.5)
        collector_node.destroy_node()
        commander.destroy_node()
        rclpy.try_shutdown()
        for s, h in old.items():
            signal.signal(s, h)
    wall = time.monotonic() - wall0
    if stop['flag']:
        print('balloon_demo: interrupted', file=sys.stderr)
        return 130
    node_log = log_path.read_text(errors='replace')
    if proc.returncode != 0:
        print(f'balloon_demo: the node failed with status {proc.returncode}; see {log_path}', file=sys.stderr)
        status = 1

    data = collector.arrays()
    if any(len(data[k]) < 2 for k in data):
        print('balloon_demo: too little data received: ' +
              ', '.join(f'{k} {len(v)}' for k, v in data.items()), file=sys.stderr)
        return 1
    if not all(np.all(np.isfinite(v)) for v in data.values()) or 'diverged' in node_log:
        print('balloon_demo: the simulation diverged (non-finite state); see ' + str(log_path), file=sys.stderr)
        status = 1
    rows, stats = summarise(data, node_log, wall, dt)
    if record and (bag / 'metadata.yaml').exists():
        from .bag import open_bag
        reader = open_bag(bag)
        counts = {}
        for topic, _type, _data, _t in reader.messages():
            counts[topic] = counts.get(topic, 0) + 1
        rows.append(('bag', f'{bag}: {sum(counts.values())} messages on {len(counts)} topics'))
    elif record:
        rows.append(('bag', f'{bag}: not closed properly (no metadata.yaml)'))
        status = 1
    png = out / 'demo.png'
    plot(data, scenario, png, ambient)
    rows.append(('chart', str(png)))
    print_table(rows)
    if stats['t_end'] < scenario.duration - 0.05:
        print(f"balloon_demo: the sim ended at {stats['t_end']:.2f} s, before the scenario's "
              f'{scenario.duration:g} s', file=sys.stderr)
        status = 1
    return status


if __name__ == '__main__':
    sys.exit(main())
