"""balloon_sim: the ROS 2 node around the solver.

    python -m balloon_sim_ros.node --ros-args -p mesh.path:=meshes/round_2k6.obj -p record:=out/bag
    ros2 run balloon_sim_ros balloon_sim --ros-args --params-file config/default.yaml

Topics (relative names, so ``--ros-args -r __ns:=/b1`` puts them under /b1):

  in   inflate           std_msgs/Float64           gas inflow, mol/s (0..100; held until the next)
  in   release           std_msgs/Float64           outlet opening 0..1 (0 closes)
  in   outlet            geometry_msgs/PointStamped outlet point, body frame ('' or child_frame_id)
                                                    or world frame (frame_id); snapped to a vertex
  in   outlet_direction  geometry_msgs/Vector3Stamped jet direction, body (or world) frame;
                                                    zero vector = the surface normal
  out  pose, twist, pressure, volume, markers (publish_rate), mesh (mesh_rate), /clock (each frame)
  srv  reset             std_srvs/Trigger           back to the start (applies pending parameters)

The sim advances in fixed frames of solver.dt.  With real_time_factor > 0 a steady wall-clock
timer keeps sim time at real_time_factor x wall time (stepping several frames to catch up, and
warning when it cannot keep up); with 0 the main loop steps as fast as possible and services
callbacks between frames.  A rejected command (NaN, out of range, unknown frame, point far from
the surface) is logged (at most once a second per topic) and changes nothing.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import time
from collections import deque

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped, PoseStamped, TwistStamped, Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from . import messages as M
from . import params as P

LAG_WARN_S = 0.25  # wall seconds behind schedule before warning and dropping the backlog
CALLBACK_BUDGET_S = 0.02  # most wall time one timer callback steps (commands wait at most this)
REJECT_PERIOD_S = 1.0  # a rejected command is logged at most this often per topic

CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
STATE_QOS = QoSProfile(depth=30)  # deep enough for real_time_factor 0 bursts
MESH_QOS = QoSProfile(depth=2)
COMMAND_QOS = QoSProfile(depth=10)


def _quiet_warp():
    """Warp prints a banner and a line per module load on stdout; keep the node's log clean
    (BALLOON_SIM_WARP_VERBOSE=1 brings them back)."""
    import warp as wp
    if not os.environ.get('BALLOON_SIM_WARP_VERBOSE'):
        if hasattr(wp, 'LOG_WARNING'):  # warp >= 1.19
            wp.config.log_level = wp.LOG_WARNING
        wp.config.quiet = True  # older warp


class BalloonNode(Node):
    """The simulated balloon.  Construct, then ``run(executor)``; ``close()`` at the end."""

    def __init__(self, **kwargs):
        super().__init__(P.NODE_NAME, **kwargs)
        _quiet_warp()
        self.values = P.declare_all(self)  # raises on bad overrides (main() reports it)
        cfg = P.sim_config_from_values(self.values)
        t0 = time.monotonic()
        self.sim = _make_simulator(cfg)  # MeshError / ConfigError / RuntimeError (device)
        self._build_s = time.monotonic() - t0
        if getattr(self.sim, 'auto_reason', ''):
            self.get_logger().info(self.sim.auto_reason)  # what fidelity auto chose, and why
        self._pending: set[str] = set()  # solver params changed since the build (apply on reset)
        self._remeshed = None  # simulator on a new mesh.path, between check and apply
        self._shown = None  # the display mesh, when a coarser one is shown
        if self.values['display_mesh']:
            from solver.mesh import load_mesh

            self._shown = load_mesh(self.values['display_mesh'], self.values['mesh.size'])  # MeshError: start-up fails
        self._setup_display()

        # Sim time bookkeeping (exact ns from a frame counter; reset sets it back to 0).
        self.frame = 0
        self.total_frames = 0  # across resets
        self._bag_offset_ns = 0  # bag log time = sim time since start, monotonic over resets
        self._next_state_ns = 0
        self._next_mesh_ns = 0
        self._trail: deque = deque(maxlen=max(1, self.values['trail_length']))
        self.diverged = False
        self.finished = False  # duration reached
        self.stop_requested = False
        self._rejects: dict[str, tuple[float, int]] = {}
        self._setpoints: dict[str, float] = {'inflate': 0.0, 'release': 0.0}
        self._state = None  # last published BalloonState

        # Wall-clock pacing.
        self._steady = RclClock(clock_type=ClockType.STEADY_TIME)
        self._timer = None
        self._anchor = None  # (wall s, total_frames) the schedule counts from
        self._run_wall0 = None
        self._run_frames0 = 0
        self._lag_warned_at = -1e9  # (< 0: not warned yet)
        self._retry_warned_at = -1e9

        # Bag (after the solver: a bad mesh must not leave an empty bag behind).
        self.bag = None
        if self.values['record']:
            from .bag import BagWriter  # noqa: F401  (BagError raised to main())
            self.bag = BagWriter(self.values['record'], chunk_seconds=1.0)

        # Publishers.
        self.pub_pose = self.create_publisher(PoseStamped, 'pose', STATE_QOS)
        self.pub_twist = self.create_publisher(TwistStamped, 'twist', STATE_QOS)
        self.pub_pressure = self.create_publisher(FluidPressure, 'pressure', STATE_QOS)
        self.pub_volume = self.create_publisher(Float64, 'volume', STATE_QOS)
        self.pub_mesh = self.create_publisher(Marker, 'mesh', MESH_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, 'markers', STATE_QOS)
        self.pub_clock = self.create_publisher(Clock, '/clock', CLOCK_QOS)
        self._types = {}  # resolved topic -> type name (for the bag)
        for pub, cls in ((self.pub_pose, PoseStamped), (self.pub_twist, TwistStamped),
                         (self.pub_pressure, FluidPressure), (self.pub_volume, Float64),
                         (self.pub_mesh, Marker), (self.pub_markers, MarkerArray),
                         (self.pub_clock, Clock)):
            self._register(pub.topic_name, M.TYPE_NAMES[cls],
                           {'reliability': 'best_effort'} if cls is Clock else None)

        # Commands.
        self.sub_inflate = self.create_subscription(Float64, 'inflate', self._on_inflate, COMMAND_QOS)
        self.sub_release = self.create_subscription(Float64, 'release', self._on_release, COMMAND_QOS)
        self.sub_outlet = self.create_subscription(PointStamped, 'outlet', self._on_outlet, COMMAND_QOS)
        self.sub_direction = self.create_subscription(Vector3Stamped, 'outlet_direction',
                                                      self._on_direction, COMMAND_QOS)
        for sub, name in ((self.sub_inflate, 'std_msgs/msg/Float64'),
                          (self.sub_release, 'std_msgs/msg/Float64'),
                          (self.sub_outlet, 'geometry_msgs/msg/PointStamped'),
                          (self.sub_direction, 'geometry_msgs/msg/Vector3Stamped')):
            self._register(sub.topic_name, name)
        self.srv_reset = self.create_service(Trigger, 'reset', self._on_reset)

        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._store_params()
        self._configure_pacing()
        self._publish_all(force=True)  # t = 0

        v = self.values
        self.get_logger().info(
            f"ready: mesh '{v['mesh.path']}' ({self.sim.n_vertices} vertices, "
            f"{self.sim.n_faces} faces, {v['mesh.size']} m), {v.get('solver.fidelity', 'shell')} model "
            f"on {self.sim.device}"
            + (f" ({self.sim.cpu_threads} threads)" if getattr(self.sim, 'cpu_threads', 1) > 1 else '') + ", "
            f"dt {v['solver.dt']:.4g} s x {v['solver.substeps']} substeps x "
            f"{v['solver.iterations']} iterations, real_time_factor {v['real_time_factor']:g}"
            + (f", duration {v['duration']:g} s" if v['duration'] > 0 else '')
            + (f", recording to {v['record']}" if self.bag else '')
            + f' (solver built in {self._build_s:.2f} s)')

    # ---- bag ------------------------------------------------------------------------------------
    def _register(self, topic, type_name, qos=None):
        self._types[topic] = type_name
        if self.bag is not None:
            self.bag.register(topic, type_name, qos)

    def _record(self, topic: str, data: bytes, ns: int | None = None):
        if self.bag is not None:
            self.bag.write(topic, self._types[topic], data,
                           self._bag_offset_ns + (self.stamp_ns if ns is None else ns))

    def _record_msg(self, topic: str, msg):
        if self.bag is not None:
            self._record(topic, serialize_message(msg))

    def _store_params(self):
        if self.bag is not None:
            self.bag.add_metadata('balloon_sim_ros/params', {
                'node': self.get_fully_qualified_name(),
                'params_yaml': P.params_yaml(self.values, self.get_name()),
                # when it took effect, so balloon_replay --resimulate can apply mid-run changes
                'log_time_ns': str(self._bag_offset_ns + self.stamp_ns)})

    # ---- time -----------------------------------------------------------------------------------
    @property
    def stamp_ns(self) -> int:
        return M.sim_time_ns(self.frame, self.sim.cfg.solver.dt)

    @property
    def sim_seconds(self) -> float:
        return self.stamp_ns / M.NS_PER_S

    def achieved_rtf(self) -> float:
        if self._run_wall0 is None:
            return 0.0
        wall = time.monotonic() - self._run_wall0
        sim = (self.total_frames - self._run_frames0) * self.sim.cfg.solver.dt
        return sim / wall if wall > 0 else 0.0

    # ---- stepping -------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return not (self.finished or self.stop_requested or self.diverged)

    def step_frames(self, n: int = 1, deadline: float | None = None) -> int:
        """Step up to n frames (stopping early at ``deadline`` wall time); returns frames done."""
        done = 0
        if self._run_wall0 is None:
            self._run_wall0, self._run_frames0 = time.monotonic(), self.total_frames
        while done < n and self.running:
            rejections = getattr(self.sim, 'rejections', 0)
            try:
                self.sim.step()
            except _divergence_error() as e:  # the solver kept the last good state
                self.diverged = True
                self.get_logger().error(
                    f'the simulation diverged at t = {self.sim_seconds:.3f} s: {e}; stepping '
                    'stopped (the last good state stays published) - call the reset service')
                break
            if getattr(self.sim, 'rejections', 0) > rejections:
                now = time.monotonic()
                if now - self._retry_warned_at > 5.0:
                    self._retry_warned_at = now
                    self.get_logger().warning(
                        f'solver guard redid a frame with {getattr(self.sim, "substeps_used", "?")} '
                        f'substeps ({self.sim.rejections} so far): {self.sim.last_rejection}')
            self.frame += 1
            self.total_frames += 1
            done += 1
            self._publish_all()
            duration = self.values['duration']
            if duration > 0 and self.stamp_ns >= M.ns_from_seconds(duration):
                self.finished = True
                self.get_logger().info(f'duration {duration:g} s reached')
            if deadline is not None and time.monotonic() >= deadline:
                break
        return done

    def _configure_pacing(self):
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        self._anchor = None
        rtf = self.values['real_time_factor']
        if rtf > 0:
            period = max(self.sim.cfg.solver.dt / rtf, 0.001)
            self._timer = self.create_timer(period, self._on_timer, clock=self._steady)

    def _on_timer(self):
        if not self.running:
            return
        now = time.monotonic()
        rtf, dt = self.values['real_time_factor'], self.sim.cfg.solver.dt
        if self._anchor is None:
            self._anchor = (now, self.total_frames)
        due = math.floor((now - self._anchor[0]) * rtf / dt + 1e-9) - (self.total_frames - self._anchor[1])
        if due <= 0:
            return
        self.step_frames(due, deadline=now + CALLBACK_BUDGET_S)
        now = time.monotonic()
        behind = (self._anchor[1] + (now - self._anchor[0]) * rtf / dt - self.total_frames) * dt / rtf
        if behind > LAG_WARN_S:
            if now - self._lag_warned_at > 5.0:
                first = self._lag_warned_at < 0.0
                self._lag_warned_at = now
                self.get_logger().warning(_lag_warning(self.achieved_rtf(), rtf, self.sim.cfg.solver, first))
            self._anchor = (now, self.total_frames)  # no sprint to catch up

    def run(self, executor):
        """Spin until duration, a stop request (signal) or an rclpy shutdown."""
        while not (self.finished or self.stop_requested) and rclpy.ok(context=self.context):
            if self.values['real_time_factor'] == 0 and self.running:
                executor.spin_once(timeout_sec=0)
                self.step_frames(1)
            else:
                executor.spin_once(timeout_sec=0.05)

    # ---- publishing -----------------------------------------------------------------------------
    def _publish_all(self, force: bool = False):
        ns = self.stamp_ns
        clock = M.clock(ns)
        self.pub_clock.publish(clock)
        self._record_msg(self.pub_clock.topic_name, clock)
        if force or ns >= self._next_state_ns:
            self._next_state_ns = _next_tick(self._next_state_ns, ns, self.values['publish_rate'])
            self._publish_state(ns)
        rate = self.values['mesh_rate']
        if rate > 0 and (force or ns >= self._next_mesh_ns) and not self.diverged:
            self._next_mesh_ns = _next_tick(self._next_mesh_ns, ns, rate)
            self._publish_mesh(ns)

    def _publish_state(self, ns: int):
        st = self.sim.state()
        finite = all(np.all(np.isfinite(a)) for a in (st.com, st.orientation, st.linear_velocity,
                                                       st.angular_velocity)) \
            and math.isfinite(st.volume) and math.isfinite(st.pressure)
        if not finite:
            if not self.diverged:
                self.diverged = True
                self.get_logger().error(
                    f'the simulation diverged at t = {ns / M.NS_PER_S:.3f} s (non-finite state); '
                    'stepping stopped - call the reset service to start again')
            return
        self._state = st
        world, body = self.values['frame_id'], self.values['child_frame_id']
        if self.values['trail_length'] > 0:
            self._trail.append(np.array(st.com))
        for pub, msg in ((self.pub_pose, M.pose_stamped(st, ns, world)),
                         (self.pub_twist, M.twist_stamped(st, ns, world)),
                         (self.pub_pressure, M.fluid_pressure(st, ns, body)),
                         (self.pub_volume, M.volume(st))):
            pub.publish(msg)
            self._record_msg(pub.topic_name, msg)
        markers = M.marker_array_cdr(
            st, ns, world, self._trail if self.values['trail_length'] > 0 else (),
            thrust_scale=self.values['thrust_scale'], outlet_diameter=0.1 * self.values['mesh.size'])
        self.pub_markers.publish(markers)
        self._record(self.pub_markers.topic_name, markers)

    def _publish_mesh(self, ns: int):
        x = self.sim.vertices()
        if self._display is not None:
            x = self._display.apply(x)
        colors = None
        if self.values['mesh_colors']:
            if self.values['mesh_color_mode'] == 'normal':
                colors = M.normal_colors(x, self._faces)
            else:
                colors = M.stretch_colors(x, self._faces, self._rest_areas,
                                          self.values['mesh_stretch_max'])
        data = M.mesh_marker_cdr(x, self._faces, ns, self.values['frame_id'], colors)
        self.pub_mesh.publish(data)
        self._record(self.pub_mesh.topic_name, data, ns)

    # ---- commands -------------------------------------------------------------------------------
    def _reject(self, topic: str, reason: str):
        now = time.monotonic()
        last, suppressed = self._rejects.get(topic, (-1e9, 0))
        if now - last >= REJECT_PERIOD_S:
            more = f' ({suppressed} more rejected since the last warning)' if suppressed else ''
            self.get_logger().warning(f'{topic}: command rejected at t = {self.sim_seconds:.3f} s, '
                                      f'state unchanged: {reason}{more}')
            self._rejects[topic] = (now, 0)
        else:
            self._rejects[topic] = (last, suppressed + 1)

    def _command(self, sub, msg, action):
        from solver import CommandError
        self._record_msg(sub.topic_name, msg)
        try:
            return action()
        except CommandError as e:
            self._reject(sub.topic_name, str(e))
        except _FrameError as e:
            self._reject(sub.topic_name, str(e))
        return None

    def _setpoint(self, name: str, value: float, apply, unit: str):
        apply(value)  # raises CommandError: nothing changes, nothing logged here
        if self._setpoints.get(name) != value:  # log changes only (publishers may repeat)
            self._setpoints[name] = value
            self.get_logger().info(f't = {self.sim_seconds:.3f} s: {name} {value:g}{unit}')

    def _on_inflate(self, msg: Float64):
        self._command(self.sub_inflate, msg,
                      lambda: self._setpoint('inflate', msg.data, self.sim.inflate, ' mol/s'))

    def _on_release(self, msg: Float64):
        self._command(self.sub_release, msg,
                      lambda: self._setpoint('release', msg.data, self.sim.open_outlet, ' (outlet opening)'))

    def _frame_kind(self, frame: str) -> str:
        world, body = self.values['frame_id'], self.values['child_frame_id']
        if frame in ('', body):
            return 'body'
        if frame == world:
            return 'world'
        raise _FrameError(f"frame_id '{frame}' is neither the body frame '{body}' (or '') "
                          f"nor the world frame '{world}'")

    def _on_outlet(self, msg: PointStamped):
        def act():
            p = np.array([msg.point.x, msg.point.y, msg.point.z], dtype=np.float64)
            if self._frame_kind(msg.header.frame_id) == 'world':
                if not np.all(np.isfinite(p)):
                    from solver import CommandError
                    raise CommandError(f'outlet point must be finite, got {p.tolist()}')
                p = M.world_to_body(self.sim.state(), p)
            index = self.sim.set_outlet_point(p)
            self.get_logger().info(f't = {self.sim_seconds:.3f} s: outlet moved to vertex {index} '
                                   f'(asked for {msg.point.x:.3f}, {msg.point.y:.3f}, '
                                   f"{msg.point.z:.3f} in '{msg.header.frame_id or 'body'}')")
        self._command(self.sub_outlet, msg, act)

    def _on_direction(self, msg: Vector3Stamped):
        def act():
            d = np.array([msg.vector.x, msg.vector.y, msg.vector.z], dtype=np.float64)
            if not np.all(np.isfinite(d)):
                from solver import CommandError
                raise CommandError(f'jet direction must be finite, got {d.tolist()}')
            if self._frame_kind(msg.header.frame_id) == 'world':
                d = M.quat_rotate_inverse(self.sim.state().orientation, d)
            if np.linalg.norm(d) < 1e-12:
                self.sim.set_jet_direction(None)
                self.get_logger().info(f't = {self.sim_seconds:.3f} s: jet direction: the surface normal')
            else:
                self.sim.set_jet_direction(d)
                self.get_logger().info(f't = {self.sim_seconds:.3f} s: jet direction (body frame): '
                                       f'{np.round(d / np.linalg.norm(d), 3).tolist()}')
        self._command(self.sub_direction, msg, act)

    def _on_reset(self, request, response):
        rebuilt = sorted(self._pending)
        if self._pending:
            try:
                cfg = P.sim_config_from_values(self.values)
                self.sim = _make_simulator(cfg, mesh=self.sim.mesh)
            except Exception as e:  # noqa: BLE001 - the old sim stays; say why
                response.success = False
                response.message = f'reset failed, solver not rebuilt: {e}'
                self.get_logger().error(response.message)
                return response
            self._pending.clear()
        else:
            self.sim.reset()
        self.sim.set_wind(self.values['forces.wind'])  # live parameter
        self._bag_offset_ns += self.stamp_ns
        self.frame = 0
        self._next_state_ns = self._next_mesh_ns = 0
        self._trail.clear()
        self._setpoints = {'inflate': 0.0, 'release': 0.0}  # reset turns the controls off
        self.diverged = self.finished = False
        self._anchor = None
        self._publish_all(force=True)
        response.success = True
        response.message = 'reset to t = 0' + (f" (applied {', '.join(rebuilt)})" if rebuilt else '')
        self.get_logger().info(response.message)
        return response

    def _setup_display(self):
        """What the mesh marker shows: the simulated mesh, or the display mesh carried on it."""
        self._display = None  # SurfaceMap when a coarser display mesh is shown
        if self._shown is not None:
            from solver.mesh import SurfaceMap

            self._display = SurfaceMap(self.sim.mesh.vertices, self.sim.mesh.faces, self._shown)
        rest = self.sim.mesh if self._display is None else self._display
        rest_v = rest.vertices if self._display is None else rest.rest_vertices
        self._rest_areas = M.vertex_areas(rest_v, rest.faces)
        self._faces = np.ascontiguousarray(rest.faces)

    # ---- parameters -----------------------------------------------------------------------------
    def _on_set_parameters(self, parameters):
        changes = {p.name: p.value for p in parameters}
        self._remeshed = None  # a simulator prepared for an earlier request is never used later
        reason = P.check_update(self.values, changes)
        if reason is None and changes.get('mesh.path', self.values['mesh.path']) != self.values['mesh.path']:
            reason = self._prepare_remesh(str(changes['mesh.path']))
        if reason:
            self.get_logger().warning(f'parameter change refused: {reason}')
        return SetParametersResult(successful=reason is None, reason=reason or '')

    def _prepare_remesh(self, path: str) -> str | None:
        """Build the simulator on the new mesh in the running balloon's state (applied once the
        parameter is set); a reason when it cannot be."""
        if not hasattr(self.sim, 'remeshed'):
            return 'mesh.path can change at runtime only with solver.fidelity shell'
        try:
            self._remeshed = (path, self.sim.remeshed(path))
        except Exception as e:  # noqa: BLE001 - MeshError, ConfigError...: the reason goes back
            return f'mesh.path {path!r}: {e}'
        return None

    def _switch_mesh(self):
        old_n, self.sim, self._remeshed = self.sim.n_vertices, self._remeshed[1], None
        self._setup_display()
        self.get_logger().info(f't = {self.sim_seconds:.3f} s: mesh {self.values["mesh.path"]} '
                               f'({old_n} -> {self.sim.n_vertices} vertices), gas, pose and momentum kept')

    def _on_parameters_set(self, parameters):
        known = P.spec_map()
        for p in parameters:
            spec = known.get(p.name)
            if spec is None:
                continue
            self.values[p.name] = P.normalise(p.value)
            if p.name == 'mesh.path':
                if self._remeshed is not None and self._remeshed[0] == self.values['mesh.path']:
                    self._switch_mesh()
            elif spec.sim and not spec.live:
                self._pending.add(p.name)
                self.get_logger().info(f'{p.name} = {self.values[p.name]!r}: takes effect at the next reset')
            elif p.name == 'forces.wind':
                self.sim.set_wind(self.values[p.name])
            elif p.name == 'real_time_factor':
                self._configure_pacing()
            elif p.name == 'trail_length':
                self._trail = deque(self._trail, maxlen=max(1, self.values['trail_length']))
            elif p.name == 'publish_rate':
                self._next_state_ns = self.stamp_ns
            elif p.name == 'mesh_rate':
                self._next_mesh_ns = self.stamp_ns
        self._store_params()

    # ---- shutdown -------------------------------------------------------------------------------
    def close(self):
        """Log the achieved real-time factor, close the bag (idempotent)."""
        self.get_logger().info(
            f'stopped at t = {self.sim_seconds:.3f} s after {self.total_frames} frames; '
            f'achieved real-time factor {self.achieved_rtf():.2f}')
        if self.bag is not None:
            bag, self.bag = self.bag, None
            bag.close()
            s = bag.stats()
            self.get_logger().info(f"bag {bag.path}: {s['messages_written']} messages, "
                                   f"{s['file_bytes']} bytes, {s['dropped']} dropped")


class _FrameError(ValueError):
    pass


def _make_simulator(cfg, mesh=None):
    """The solver for cfg.solver.fidelity (make_simulator where the solver has it)."""
    import solver
    if hasattr(solver, 'make_simulator'):
        return solver.make_simulator(cfg, mesh)
    return solver.BalloonSim(cfg, mesh)


def _divergence_error():
    import solver
    return getattr(solver, 'DivergenceError', ())


def _lag_warning(achieved: float, requested: float, solver_cfg, first: bool) -> str:
    """The falling-behind warning; the first one also names the settings that buy the time back."""
    text = (f'falling behind real time: achieved real-time factor {achieved:.2f} (requested {requested:g}); '
            'sim time now runs slower than requested')
    if first and solver_cfg.fidelity == 'shell':  # (auto chose its setting for the budget already)
        text += (f' (this device at {solver_cfg.substeps} substeps x {solver_cfg.iterations} iterations: '
                 'fewer solver.substeps or solver.iterations, a coarser mesh.path, or solver.fidelity: auto '
                 'with solver.frame_budget_ms choose a cheaper setting; README "Which setting for which '
                 'frame budget")')
    return text


def _next_tick(previous_target: int, now_ns: int, rate_hz: float) -> int:
    """Next publish time: keeps the average rate when frames do not divide the period."""
    period = max(1, round(M.NS_PER_S / rate_hz))
    target = previous_target + period
    return target if target > now_ns else now_ns + period


# ---- entry point ------------------------------------------------------------------------------------
def _startup_error(e: BaseException) -> str:
    from rclpy.exceptions import ParameterException
    from solver import ConfigError, MeshError
    if isinstance(e, MeshError):
        return f'cannot load the balloon mesh: {e}'
    if isinstance(e, (ConfigError, ParameterException)):
        return f'invalid parameter: {e}'
    if type(e).__name__ == 'BagError':
        return f'cannot record: {e}'
    if isinstance(e, ImportError):
        return f'cannot start: {e} (recording needs balloon_sim_ros.bag and the mcap package)'
    return f'cannot start: {e}'


def main(args=None) -> int:
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    logger = rclpy.logging.get_logger(P.NODE_NAME)
    node = None
    state = {'signals': 0}

    def on_signal(signum, _frame):
        state['signals'] += 1
        if node is not None:
            node.stop_requested = True
        if state['signals'] > 1:  # second signal: give up waiting, keep the bag readable
            if node is not None and node.bag is not None:
                node.bag.close()
            os._exit(128 + signum)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        from rclpy.exceptions import ParameterException
        from solver import ConfigError, MeshError
        from .bag import BagError
        startup_errors = (MeshError, ConfigError, ParameterException, BagError, RuntimeError,
                          ValueError, OSError, ImportError)
    except ImportError:  # bag.py missing: recording then fails at start-up with its own error
        startup_errors = (ValueError, RuntimeError, OSError, ImportError)
    try:
        node = BalloonNode()
    except startup_errors as e:
        logger.error(_startup_error(e))
        rclpy.try_shutdown()
        return 1
    if state['signals']:
        node.stop_requested = True
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    status = 0
    try:
        node.run(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.close()
        executor.shutdown(timeout_sec=0.5)
        node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
