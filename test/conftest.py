"""Fixtures for the node tests: network isolation, node subprocesses and a client node.

Hard network rule: every rclpy in this process and in its children discovers on this host only
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), in a domain of its own per test session (derived from
the pid, 100..199; BALLOON_TEST_DOMAIN_ID overrides), so parallel sessions do not cross-talk.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = os.environ.get('BALLOON_TEST_DOMAIN_ID') or str(100 + os.getpid() % 100)
os.environ.pop('ROS_LOCALHOST_ONLY', None)  # deprecated; would conflict with the range above

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

# A coarse, fast scene: ~640 vertices, cheap solver settings, as fast as possible.
COARSE = {
    'mesh.path': 'icosphere:3',
    'mesh.size': 0.12,
    'solver.device': 'cpu',
    'solver.substeps': 2,
    'solver.iterations': 5,
    'real_time_factor': 0.0,
}


def child_env() -> dict:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = os.environ['ROS_DOMAIN_ID']
    env['PYTHONPATH'] = os.pathsep.join(p for p in (str(REPO), env.get('PYTHONPATH', '')) if p)
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return env


def ros_value(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(ros_value(v) for v in value) + ']'
    return str(value)


class NodeProcess:
    """``python -m balloon_sim_ros.node --ros-args -p k:=v ...`` with its output in a file."""

    def __init__(self, params: dict, log_path: Path):
        self.log_path = Path(log_path)
        args = [sys.executable, '-m', 'balloon_sim_ros.node', '--ros-args']
        for k, v in params.items():
            args += ['-p', f'{k}:={ros_value(v)}']
        self.args = args
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=child_env(), cwd=REPO, start_new_session=True)

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors='replace')

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig=signal.SIGINT, timeout: float = 10.0) -> float:
        """Send ``sig``, wait for the exit; returns the seconds it took (inf if it did not)."""
        t0 = time.monotonic()
        if self.alive():
            self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return float('inf')
        return time.monotonic() - t0

    def kill(self):
        if self.alive():
            self.proc.kill()
            self.proc.wait(5)
        self._log.close()


@pytest.fixture(scope='session')
def warm_kernels():
    """Compile (or load) Warp's kernels once, so node start-ups in the tests take seconds."""
    import warp as wp
    wp.config.log_level = getattr(wp, 'LOG_WARNING', 30)
    from balloon_sim_ros import params as P
    from solver import BalloonSim
    values = {**P.default_values(), **COARSE}
    sim = BalloonSim(P.sim_config_from_values(values))
    sim.step()
    return True


@pytest.fixture
def launch_node(tmp_path, warm_kernels):
    """Factory: launch_node(params) -> NodeProcess (killed at teardown)."""
    procs = []

    def launch(params=None, name='node'):
        p = NodeProcess({**COARSE, **(params or {})}, tmp_path / f'{name}_{len(procs)}.log')
        procs.append(p)
        return p

    yield launch
    for p in procs:
        p.kill()


@pytest.fixture(scope='session')
def ros_context():
    import rclpy
    context = rclpy.context.Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


@pytest.fixture(scope='module')
def client_factory(ros_context):
    """Factory for client nodes (module-scoped: DDS discovery is paid once per module)."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    made = []

    def make(name='balloon_test_client'):
        node = Node(name, context=ros_context)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(node)
        made.append((node, executor))
        return node, executor

    yield make
    for node, executor in made:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
