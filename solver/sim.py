"""BalloonSim: the public API. Owns the Model (rest data), the State and the Control on one Warp
device and runs a frame as a fixed sequence of kernels (captured as a CUDA graph on GPUs).

    sim = BalloonSim.from_config(SimConfig())
    sim.inflate(0.15)          # mol/s
    for _ in range(180): sim.step()
    sim.inflate(0.0); sim.open_outlet(1.0)
    print(sim.state().com)
"""
from __future__ import annotations

import concurrent.futures
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from . import block_loop, constraints, forces, gas, guards, membrane, reduce, rotation
from .config import GASES, R_GAS, SimConfig, volume_cadence, volume_step_after
from .guards import DivergenceError
from .geodesic import equivalent_radius, geodesic_distances, geodesic_factor
from .mesh import SLICE_ROWS, ShellMesh, build_topology, load_mesh, lumped_masses, spring_rows
from .commands import CommandError, Commands, finite as _finite
from .reduce import ColumnSum, block_width, n_blocks
from .types import (FLOW_BERNOULLI, FLOW_ISENTROPIC, MOMENT_COLUMNS, REACTION_GEODESIC,
                    REACTION_UNIFORM, VOLUME_COLUMNS, Body, Control, Params)

# see fold_volume_sums; H100 (bench/results/gpu/h100_run6b): folding was 2.5-4.6% faster at 11
# blocks (2.6k vertices), 1.5-2.4% at 20 (5k), 3% slower for Jacobi at 41 (10k)
FOLD_MAX_BLOCKS = 32
# solver.predicted_volume_max_vertices: its split pass's partials are one a 64-vertex block (2.6k vertices: 41),
# added by their consumers up to this many (a condense launch is one phase more an iteration)
PREDICTED_FOLD_MAX_BLOCKS = 64
# see moment_partials; H100, one interleaved A/B (bench/results/gpu/h100_run12): 1M vertices 1.6% (Jacobi)
# and 0.9% (Gauss-Seidel) faster, 100k +0.3% / -1.2%, but 2.6k Jacobi 3.2% slower (22 tile sums in a
# row lengthen a latency-bound pass); and 176 B a vertex less memory
MOMENT_PARTIALS_FROM = 50_000
# see jacobi_split; the split pass alone (bench.load_chain, H200, session 8): 4.2 against 6.7 us a
# launch at 2.6k vertices, 4.8 / 7.0 at 10k, 8.7 / 8.9 at 41k, 15.3 / 11.2 (slower) at 100k; in the
# sim (bench.ab, H200) Jacobi frames 1.24x / 1.26x / 1.02x faster at 2.6k / 10k / 41k than with the
# one-thread pass (both with solver.approx)
JACOBI_SPLIT_MAX_VERTICES = 50_000


def sliced_springs(is_cpu: bool, n: int) -> bool:
    """Whether the Jacobi pass's spring entries lie in slices of a warp (mesh.spring_rows) rather
    than CSR rows: on a GPU above JACOBI_SPLIT_MAX_VERTICES, where the pass runs a thread a vertex
    and a warp's threads then load neighbouring words. The bare pass (bench.spring_layout, H100,
    session 28) took 0.81x the CSR layout's time at 1M vertices and 0.98x at 100k, but 1.13x at
    2.6k; the same bits (each vertex adds its springs in one order). The CPU's threads read a row
    each: CSR."""
    return not is_cpu and n > JACOBI_SPLIT_MAX_VERTICES


@dataclass
class BalloonState:
    """Host copy of the balloon's scalar state after a frame (SI units, world frame, z up)."""
    time: float  # s
    com: np.ndarray  # m
    orientation: np.ndarray  # quaternion (x, y, z, w), body -> world
    linear_velocity: np.ndarray  # m/s of the CoM
    angular_velocity: np.ndarray  # rad/s, world frame
    angular_momentum: np.ndarray  # kg m^2/s about the CoM
    inertia: np.ndarray  # (3,3) kg m^2 about the CoM, world frame
    mass: float  # kg, shell + gas
    moles: float  # mol
    volume: float  # m^3
    rest_volume: float  # m^3
    pressure: float  # Pa absolute
    excess_pressure: float  # Pa above ambient
    thrust: np.ndarray  # N on the balloon
    torque: np.ndarray  # N m about the CoM
    mass_flow: float  # kg/s out of the outlet
    jet_speed: float  # m/s
    outlet_vertex: int
    outlet_position: np.ndarray  # m
    outlet_normal: np.ndarray  # jet direction, unit
    spring_residual: float  # max |C| / L0 at the last iteration
    volume_residual: float  # |V - V0| / V0 after the frame


def pick_device(name: str) -> str:
    if name == "auto":
        return "cuda" if wp.is_cuda_available() else "cpu"
    if name.startswith("cuda") and not wp.is_cuda_available():
        raise RuntimeError(f"device '{name}' requested but no CUDA device is available")
    return name


class LostLaneError(RuntimeError):
    """A CPU thread of the block loop never reached a barrier (solver.cpu_threads)."""


class BalloonSim(Commands):
    def __init__(self, cfg: SimConfig, mesh: ShellMesh | None = None):
        cfg.validate()
        self.cfg = cfg
        wp.init()
        self.device = pick_device(cfg.solver.device)
        self.mesh = mesh or load_mesh(cfg.mesh.path, cfg.mesh.size, cfg.mesh.fill_holes)
        self._build_model()
        self._graphs = {}
        self._recorded = {}  # CPU: (dt, substeps, fused, block_loop) -> the frame's recorded launches
        self._recording = None
        self.replay = True  # CPU: replay recorded frames (False: launch each one afresh; tests)
        self.rejections = 0  # frames the guards rolled back
        self.last_rejection = ""
        self.warnings = 0  # frames kept at the substep limit although a soft check failed
        self.last_warning = ""
        self.substeps_used = cfg.solver.substeps
        self.reset()

    @classmethod
    def from_config(cls, cfg: SimConfig | dict | None = None, mesh: ShellMesh | None = None) -> "BalloonSim":
        if cfg is None or isinstance(cfg, dict):
            cfg = SimConfig.from_dict(cfg or {})
        return cls(cfg, mesh)

    # ---- model ------------------------------------------------------------------------------
    def _build_model(self):
        cfg, dev = self.cfg, self.device
        v, f = self.mesh.vertices, self.mesh.faces
        self.n_vertices, self.n_faces = len(v), len(f)
        topo = build_topology(f, len(v))
        self.topology = topo
        self.rubber = cfg.shell.material != "springs"
        tri = v[f]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        # kg: rubber's mass follows from its density and thickness; the paper's springs take shell.mass
        self.shell_mass = (cfg.shell.density * cfg.shell.thickness * area.sum()) if self.rubber else cfg.shell.mass
        mass = lumped_masses(v, f, self.shell_mass)
        self.mass_rest = mass
        # The rubber's forces are explicit: its stable step is ~2 sqrt(m / k) with k ~ 25 mu H0 per
        # vertex (measured on icospheres); stay at 60% of it.
        self.substeps_floor = 1
        if self.rubber:
            h_stable = 0.6 * 2.0 * np.sqrt(mass.min() / (25.0 * cfg.shell.shear_modulus * cfg.shell.thickness))
            self.substeps_floor = int(np.ceil(cfg.solver.dt / h_stable))
        rest = np.linalg.norm(v[topo.springs[:, 0]] - v[topo.springs[:, 1]], axis=1)
        self.rest_volume0 = self.mesh.volume
        if self.rest_volume0 <= 0:
            raise ValueError("mesh encloses no positive volume (inward-facing?)")
        arr = lambda a, dt: wp.array(np.ascontiguousarray(a), dtype=dt, device=dev)  # noqa: E731
        self.d_mass = arr(mass.astype(np.float32), float)
        self.d_inv_mass = arr((1.0 / mass).astype(np.float32), float)
        self.d_rest_length = arr(rest.astype(np.float32), float)
        self.d_rest_offset = wp.zeros(len(v), dtype=wp.vec3, device=dev)  # set by reset() (mass-weighted CoM)
        self.d_jacobi_scale = arr(topo.jacobi_scale, float)
        # each vertex's spring entries (first, end, stride) and the entries in that layout
        self.sliced_springs = sliced_springs(wp.get_device(dev).is_cpu, len(v))
        rows, pos, total = spring_rows(topo.spring_offsets, SLICE_ROWS if self.sliced_springs else 1)
        other, index = np.zeros(total, np.int32), np.zeros(total, np.int32)  # (padding: never read)
        other[pos], index[pos] = topo.spring_other, topo.spring_index
        self.d_spring_rows = arr(rows, wp.vec3i)
        self.d_spring_other = arr(other, int)
        self.d_spring_index = arr(index, int)
        self.d_face_offsets = arr(topo.face_offsets, int)
        self.d_face_pair = arr(topo.face_pair, wp.vec2i)
        self.d_ring_offsets = arr(topo.ring_offsets, int)
        self.d_ring = arr(topo.ring, int)
        self.d_faces = arr(np.asarray(f, dtype=np.int32), wp.vec3i)  # (the guards check each triangle once)
        self.d_springs = arr(topo.springs, wp.vec2i)
        self.colour_offsets = topo.colour_offsets.tolist()  # (C+1) x [structural, bending] run starts
        # Rubber: each vertex's incident triangles with that vertex as corner 0 (the CSR order of
        # face_pair), so the membrane force is a gather. One dummy entry when unused.
        if self.rubber:
            corner = np.repeat(np.arange(len(v)), np.diff(topo.face_offsets))
            tri = np.concatenate([corner[:, None], topo.face_pair], axis=1)
            dm_inv, area0 = membrane.rest_frames(v, tri)
        else:
            dm_inv, area0 = np.eye(2)[None], np.ones(1)
        # rest area of each (vertex, incident face) entry, for the triangle-area floor
        corner_v = v[np.repeat(np.arange(len(v)), np.diff(topo.face_offsets))]
        pair_area = 0.5 * np.linalg.norm(np.cross(v[topo.face_pair[:, 0]] - corner_v,
                                                  v[topo.face_pair[:, 1]] - corner_v), axis=1)
        self.d_pair_area = arr(pair_area.astype(np.float32), float)
        self.d_corner_dm_inv = arr(dm_inv.astype(np.float32), wp.mat22)
        self.d_corner_area0 = arr(area0.astype(np.float32), float)
        self.d_geo = wp.zeros(len(v), dtype=float, device=dev)
        self.params = make_params(cfg, self.rest_volume0, topo.n_structural, self.shell_mass)
        # State
        n, s = len(v), len(topo.springs)
        self.x = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.v = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.p = [wp.zeros(n, dtype=wp.vec3, device=dev) for _ in range(2)]
        self.p_pred = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.v_forced = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.lam = [wp.zeros(s, dtype=float, device=dev) for _ in range(2)]
        self.normal = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.grad = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.weight_cols = wp.zeros((1, n), dtype=wp.float64, device=dev)
        self.volume_cols = wp.zeros((VOLUME_COLUMNS, n), dtype=wp.float64, device=dev)
        # sums are (K, 1) (what the reducers write); kernels that read them take the (K,) view
        self.weight_sum2 = wp.zeros((1, 1), dtype=wp.float64, device=dev)
        self.moment_sums2 = wp.zeros((MOMENT_COLUMNS, 1), dtype=wp.float64, device=dev)
        self.volume_sums2 = wp.zeros((VOLUME_COLUMNS, 1), dtype=wp.float64, device=dev)
        self.weight_sum = self.weight_sum2.reshape((1,))
        self.moment_sums = self.moment_sums2.reshape((MOMENT_COLUMNS,))
        self.volume_sums = self.volume_sums2.reshape((VOLUME_COLUMNS,))
        # fused volume projection: per-block partials, the multiplier after each iteration
        self.width = block_width(dev)
        self.blocks = n_blocks(n, self.width)
        self.volume_partials = wp.zeros((VOLUME_COLUMNS, self.blocks), dtype=wp.float64, device=dev)
        # Up to FOLD_MAX_BLOCKS blocks the fused iteration's consumers add the block partials of the
        # volume sums themselves: one launch (reduce.condense) fewer an iteration (a GPU; the CPU's
        # width-1 blocks are one vertex each, so there only meshes of <= 32 vertices, which run
        # the block loop anyway unless a test turns it off)
        self.fold_volume_sums = self.blocks <= FOLD_MAX_BLOCKS
        # Up to JACOBI_SPLIT_MAX_VERTICES a Jacobi pass takes constraints.SPLIT_LANES threads a
        # vertex (project_springs_split: tile sums over a block, so GPUs and the CPU's fibers)
        self.jacobi_split = self.width == reduce.TILE and n <= JACOBI_SPLIT_MAX_VERTICES
        self.volume_lambda = wp.zeros(2 * cfg.solver.iterations + 2, dtype=wp.float64, device=dev)
        # Fused iterations (constraints.py) save launches on a GPU (the default since session 5:
        # H200, bench/results/gpu/h200_run5); on the CPU launches are cheap and the fused kernels'
        # extra gathers are not. The tests run both paths.
        is_cpu = wp.get_device(dev).is_cpu
        self.fused = bool(cfg.solver.fused_iterations) and not is_cpu
        # solver.predicted_volume_max_vertices: the fused Jacobi pass forms the next volume step itself
        # (its gradients and block partials alternate between two buffers: a pass reads one, writes
        # the other). This says the mesh qualifies; a frame takes it on the fused multi-launch path
        # only (a GPU's; on the CPU when a test switches that on), which allocates its buffers.
        self.volume_every = volume_cadence(cfg.solver)  # spring passes a volume step (solver.volume_every)
        self.predicted_volume = (cfg.solver.method == "jacobi" and n <= cfg.solver.predicted_volume_max_vertices
                                 and self.volume_every == 1)  # (it forms a step every pass)
        self.grad_next, self.predicted_partials = None, None
        # A whole substep (forces, rigid step, predict, the constraint loop, area floor, finish,
        # volume and pressure) in one launch of one block (block_loop.py): on the CPU always
        # (bitwise the multi-launch sequence, ~60 launches fewer a substep); on a GPU while one
        # multiprocessor outruns those launches, for Gauss-Seidel only: its colour sweeps are ~14
        # launches an iteration, Jacobi's split pass one (H100, 642 vertices: block loop 0.229 ms a
        # frame, multi-launch 0.181; Gauss-Seidel 0.317 / 0.495; bench/results/gpu/h100_run9).
        # The tests set it False to run the multi-launch path.
        gauss_seidel = cfg.solver.method == "gauss_seidel"
        self.block_loop = not self.rubber and (is_cpu or (gauss_seidel and n <= cfg.solver.block_loop_max_vertices))
        # On the CPU the block loop's lanes can be OS threads, each launching the kernel once
        # (Warp runs a CPU launch on the calling thread, without the GIL): the second core.
        fibers = is_cpu and wp.config.enable_cpu_blocks  # (tests: the GPU's block code path)
        self.cpu_lanes = is_cpu and not fibers  # the block loop's variant without tile ops
        self.cpu_threads = block_loop.cpu_threads(cfg.solver.cpu_threads, n) if self.cpu_lanes else 1
        self.block_loop_width = (self.cpu_threads if self.cpu_threads > 1 else block_width(dev)) if is_cpu \
            else block_loop.WIDTH
        self._team_sync = wp.zeros(3, dtype=wp.int32, device=dev)
        # each thread's shares of up to MOMENT_COLUMNS sums posted at once (block_loop.post)
        self._team_scratch = wp.zeros(MOMENT_COLUMNS * max(self.cpu_threads, 1), dtype=wp.float64, device=dev)
        self._team_pool = None  # the threads after the caller's, made at the first threaded substep
        self.d_colour_offsets = arr(topo.colour_offsets.astype(np.int32), wp.vec2i)
        self.outlet_frame = wp.zeros(2, dtype=wp.vec3d, device=dev)
        self.residual = wp.zeros(1, dtype=float, device=dev)
        # body.substeps of the last substep whose area floor acted: the floor's second pass runs
        # only then (rotation.area_floor_again, block_loop.finish_phase)
        self.floor_stamp = wp.full(1, -1, dtype=wp.int64, device=dev)
        self.shift = wp.zeros(1, dtype=wp.vec3, device=dev)
        self.verdict = wp.zeros((self.cpu_threads, 5), dtype=float, device=dev)  # a row a CPU thread
        self._check_cmds = None  # (n_structural, the arrays named, guards.check_frame's launches): _check_launches
        self.mean_edge = float(rest[: topo.n_structural].mean())
        self.body = wp.zeros(1, dtype=Body, device=dev)
        self.control = wp.zeros(1, dtype=Control, device=dev)
        self.backup = (wp.zeros_like(self.x), wp.zeros_like(self.v), wp.zeros_like(self.body))
        self._sum_weights = ColumnSum(1, n, dev)
        self._sum_moments = ColumnSum(MOMENT_COLUMNS, n, dev)
        # From MOMENT_PARTIALS_FROM vertices in blocks wider than a thread (GPUs, the CPU's fibers):
        # apply_forces adds the moment table's block partials itself, and surface_pass the reaction
        # weights' (the same tile sums as ColumnSum's, so the same bits): no table, two launches
        # fewer a substep
        self.moment_partials = self.width > 1 and n >= MOMENT_PARTIALS_FROM
        # the table itself: for the block loop and the CPU's one-thread blocks only (176 B a vertex)
        self.moment_cols = wp.zeros((MOMENT_COLUMNS, n if self.block_loop or not self.moment_partials else 1),
                                    dtype=wp.float64, device=dev)
        self._sum_volume = ColumnSum(VOLUME_COLUMNS, n, dev)

    # ---- state ------------------------------------------------------------------------------
    def reset(self):
        """Back to the loaded mesh at rest, gas at its initial pressure, controls off."""
        cfg = self.cfg
        v = self.mesh.vertices
        self.x.assign(v.astype(np.float32))
        self.v.zero_()
        self.time = 0.0
        self.frames = 0
        rt = R_GAS * cfg.gas.temperature
        body = Body()
        body.volume = self.rest_volume0
        body.moles = (cfg.gas.ambient_pressure + cfg.gas.initial_excess_pressure) * self.rest_volume0 / rt
        body.pressure = body.moles * rt / body.volume
        if cfg.gas.rest_volume_follows_gas:
            body.rest_volume = max(self.rest_volume0,
                                   body.moles * rt / (cfg.gas.ambient_pressure + cfg.gas.excess_pressure))
        else:
            body.rest_volume = self.rest_volume0
        growth = (body.rest_volume / self.rest_volume0) ** (1 / 3)
        body.rest_scale = max(growth / (1.0 + cfg.shell.prestrain), 1.0) if cfg.shell.rest_shape_follows_gas else 1.0
        body.shape_scale = growth
        gas_mass = body.moles * GASES[cfg.gas.species].molar_mass
        body.mass_scale = 1.0 + gas_mass / self.shell_mass
        com = (self.mass_rest[:, None] * v).sum(0) / self.mass_rest.sum()
        body.com = wp.vec3d(*com)
        r = v - com
        self.d_rest_offset.assign(r.astype(np.float32))
        m = self.mass_rest * body.mass_scale
        inertia = np.einsum("i,ij->", m, r * r) * np.eye(3) - np.einsum("i,ij,ik->jk", m, r, r)
        body.inertia = wp.mat33d(*inertia.ravel())
        body.orientation = wp.quatd(0.0, 0.0, 0.0, 1.0)
        body.rotation_step = wp.quatd(0.0, 0.0, 0.0, 1.0)
        self.body.assign([body]) if False else wp.copy(self.body, wp.array([body], dtype=Body, device="cpu"))
        self._control = {"inflow": 0.0, "opening": 0.0, "wind": tuple(cfg.forces.wind), "hold_pressure": None,
                         "jet_direction": (0.0, 0.0, 0.0),
                         "outlet_vertex": self._default_outlet_vertex()}
        self._control_dirty = True
        self._geo_radius = None
        self._upload_control()
        # grad V at the start shape (rubber: the first substep's pressure force needs it)
        self._volume_sums(self.x)

    def _default_outlet_vertex(self) -> int:
        idx = self.cfg.outlet.vertex
        if idx < 0:
            return int(np.argmin(self.mesh.vertices[:, 2]))
        if idx >= self.n_vertices:
            raise CommandError(f"outlet.vertex {idx} is out of range (mesh has {self.n_vertices} vertices)")
        return idx

    def _upload_control(self):
        if not self._control_dirty:
            return
        c = Control()
        c.inflow = self._control["inflow"]
        c.opening = self._control["opening"]
        c.outlet_vertex = self._control["outlet_vertex"]
        c.jet_direction = wp.vec3d(*self._control["jet_direction"])
        c.wind = wp.vec3d(*self._control["wind"])
        c.hold_pressure = int(self._control["hold_pressure"] is not None)
        c.target_excess_pressure = self._control["hold_pressure"] or 0.0
        wp.copy(self.control, wp.array([c], dtype=Control, device="cpu"))
        if self.cfg.forces.reaction_distribution == "geodesic" and self._geo_radius is None:
            self.refresh_geodesics()
        self._control_dirty = False

    # ---- commands: validated in commands.Commands --------------------------------------------
    def _set(self, **values):
        if values.get("outlet_vertex", self._control["outlet_vertex"]) != self._control["outlet_vertex"]:
            self._geo_radius = None  # geodesics are from the old outlet
        self._control.update(values)
        self._control_dirty = True

    # ---- geodesics ------------------------------------------------------------------------
    def refresh_geodesics(self):
        """Distances from the outlet on the current shape; factor cached until the outlet moves
        or the balloon's size changes by more than 10% (sigma and radius scale with it)."""
        fc = self.cfg.forces
        x = self.x.numpy().astype(np.float64)
        volume = abs(ShellMesh(x, self.mesh.faces, "").volume)
        radius = equivalent_radius(volume)
        d = geodesic_distances(x, self.mesh.faces, self._control["outlet_vertex"], fc.geodesic_method,
                               limit=fc.geodesic_radius * radius)
        factor = geodesic_factor(d, fc.geodesic_sigma * radius, fc.geodesic_power)
        self.d_geo.assign(factor.astype(np.float32))
        self._geo_radius = radius
        self.geodesic_distance = d

    # ---- stepping ---------------------------------------------------------------------------
    def step(self, dt: float | None = None):
        """Advance one frame of `dt` seconds (default solver.dt) in solver.substeps substeps.

        With solver.guards on, a frame that produces non-finite or non-physical numbers, or
        deforms faster than the step can resolve, is rolled back and redone with twice the
        substeps (up to solver.max_substeps); if even that fails the state from before the
        frame is kept and DivergenceError says what diverged."""
        dt = self.cfg.solver.dt if dt is None else _finite(dt, "dt")
        if not dt > 0:
            raise CommandError(f"dt must be > 0, got {dt}")
        self._upload_control()
        substeps = max(self.cfg.solver.substeps, int(np.ceil(self.substeps_floor * dt / self.cfg.solver.dt)))
        guard = self.cfg.solver.guards
        if guard:
            for dst, src in zip(self.backup, (self.x, self.v, self.body)):
                wp.copy(dst, src)
        while True:
            try:
                self._launch_frame(dt, substeps)
            except LostLaneError:  # the CPU threads' substep is not valid: back to before the frame
                if guard:
                    for dst, src in zip((self.x, self.v, self.body), self.backup):
                        wp.copy(dst, src)
                    self._volume_sums(self.x)
                raise
            limit = max(self.cfg.solver.max_substeps, 4 * self.substeps_floor)
            problem = self._check_frame(dt / substeps, substeps * 2 > limit) if guard else None
            if problem is None:
                break
            for dst, src in zip((self.x, self.v, self.body), self.backup):
                wp.copy(dst, src)
            self._volume_sums(self.x)  # grad V of the restored shape (the rejected one may be NaN)
            self.rejections += 1
            self.last_rejection = f"frame at t={self.time:.4f} s with {substeps} substeps: {problem}"
            if substeps * 2 > limit:
                raise DivergenceError(self.last_rejection + "; kept the state from before the frame")
            substeps *= 2
        self.substeps_used = substeps
        self.time += dt
        self.frames += 1
        # Geodesics follow the shape every 30 frames (a fixed cadence, so the trajectory does
        # not depend on how often anyone reads the state).
        if self.frames % 30 == 0 and self.cfg.forces.reaction_distribution == "geodesic":
            self._maybe_refresh_geodesics(float(self.body.numpy()[0]["volume"]))

    def force_pass_inputs(self, h: float) -> tuple[list, list]:
        """forces.apply_forces's inputs for a substep of h seconds, as (Model, Control + State in):
        apply_forces_partials takes its block width between the two."""
        model = [self.params, h, self.d_mass, self.d_face_offsets, self.d_face_pair]
        state = [self.control, self.body, self.x, self.weight_cols, self.grad, self.d_corner_dm_inv,
                 self.d_corner_area0, self.v]
        return model, state

    def _ensure_moment_table(self):
        """The (22, N) moment table for the paths that write it (the block loop; apply_forces
        without block partials), allocated here when a path was switched on after construction
        (a sim that sums over blocks keeps a one-column stand-in)."""
        if (self.block_loop or not self.moment_partials) and self.moment_cols.shape[1] != self.n_vertices:
            self.moment_cols = wp.zeros((MOMENT_COLUMNS, self.n_vertices), dtype=wp.float64, device=self.device)

    def _takes_predicted_step(self) -> bool:
        """Whether the multi-launch constraint loop forms its volume steps in the spring passes
        (fused Jacobi on a qualifying mesh, with a volume target: not a rubber shell)."""
        return self.predicted_volume and self.fused and not self.rubber

    def _ensure_predicted_buffers(self):
        """The predicted volume step's second gradient and its two pairs of block partials (one
        pair for each Jacobi pass layout), ~12.6 B a vertex, once a frame will take that step."""
        if self._takes_predicted_step() and not self.block_loop and self.grad_next is None:
            n, dev = self.n_vertices, self.device
            self.grad_next = wp.zeros(n, dtype=wp.vec3, device=dev)
            self.predicted_partials = [wp.zeros((VOLUME_COLUMNS, n_blocks(n, w)), dtype=wp.float64, device=dev)
                                       for w in (self.width, constraints.SPLIT_VERTICES) for _ in range(2)]

    def _launch_frame(self, dt: float, substeps: int):
        # a graph / recording replays the path it captured
        key = (dt, substeps, self.fused, self.block_loop, self.fold_volume_sums, self.jacobi_split,
               self.moment_partials, self.predicted_volume)
        self._ensure_moment_table()  # (before a capture: these may allocate)
        self._ensure_predicted_buffers()
        with wp.ScopedDevice(self.device):
            if self.cfg.solver.cuda_graph and wp.get_device(self.device).is_cuda:
                if key not in self._graphs:
                    with wp.ScopedCapture(device=self.device) as capture:
                        self._frame(dt, substeps)
                    self._graphs[key] = capture.graph
                wp.capture_launch(self._graphs[key])
            elif wp.get_device(self.device).is_cpu and self.replay:
                # The CPU's counterpart of a CUDA graph: the frame's launches recorded once with
                # their arguments packed (wp.launch(record_cmd=True)) and replayed, which skips
                # most of the Python cost of a launch (~half a small mesh's frame).
                if key not in self._recorded:
                    self._recording = []
                    try:
                        self._frame(dt, substeps)
                        self._recorded[key] = self._recording
                    finally:
                        self._recording = None
                else:
                    for run in self._recorded[key]:
                        run()
            else:
                self._frame(dt, substeps)

    def _launch(self, kernel, dim, **kwargs):
        """wp.launch, recorded for replay while a CPU frame is being recorded."""
        if self._recording is None:
            wp.launch(kernel, dim, **kwargs)
            return
        cmd = wp.launch(kernel, dim, record_cmd=True, **kwargs)
        cmd.launch()
        self._recording.append(cmd.launch)

    def _in_threads(self, cmds):
        """Run recorded launches at once, one a CPU thread (this thread runs the first), and wait
        for all: every one has returned before anything is raised, then a launch's own error."""
        others = [self._pool(len(cmds)).submit(c.launch) for c in cmds[1:]]
        try:
            cmds[0].launch()
        finally:
            concurrent.futures.wait(others)
        for f in others:
            f.result()

    def _pool(self, lanes: int):
        """The threads after the caller's, made once."""
        if self._team_pool is None and lanes > 1:
            self._team_pool = concurrent.futures.ThreadPoolExecutor(lanes - 1, thread_name_prefix="balloon-lane")
        return self._team_pool

    def _run_team(self, cmds):
        """The block loop's lanes, one a CPU thread (_in_threads), then its barrier's verdict."""
        try:
            self._in_threads(cmds)  # a lane's own error first: it is why the others waited in vain
        finally:
            lost = bool(self._team_sync.numpy()[2])
            if lost:  # the barrier starts clean next time, whatever is raised now
                self._team_sync.zero_()
        if lost:  # a lane never reached a barrier
            raise LostLaneError("the CPU threads of a substep lost each other at a barrier (the state "
                                "is the one before the frame when solver.guards is on); set "
                                "solver.cpu_threads: 1 and report this")

    def _call(self, fn):
        """A non-kernel step of the frame (e.g. zeroing an array), recorded likewise."""
        fn()
        if self._recording is not None:
            self._recording.append(fn)

    def _check_launches(self):
        """guards.check_frame's recorded launches, a lane each, made again only when an array they
        name is replaced (recording them took ~60 us of Python a frame, 20k vertices on the CPU)."""
        n_structural = 0 if self.rubber else self.topology.n_structural
        arrays = (self.body, self.x, self.v, self.backup[0], self.backup[2], self.d_faces, self.d_springs,
                  self.d_rest_length, self.verdict)
        cached = self._check_cmds
        if cached is None or cached[0] != n_structural or any(a is not b for a, b in zip(cached[1], arrays)):
            n = max(self.n_vertices, self.n_faces, n_structural)
            lanes = self.verdict.shape[0]
            cmds = [wp.launch(guards.check_frame, len(range(lane, n, lanes)), device=self.device, record_cmd=True,
                              inputs=[*arrays[:-1], n_structural, lane, lanes], outputs=[self.verdict])
                    for lane in range(lanes)]
            self._check_cmds = cached = (n_structural, arrays, cmds)
        return cached[2]

    def _check_frame(self, h: float, last_try: bool) -> str | None:
        """What is wrong with the frame just run, or None. Non-finite or non-physical numbers
        always reject it; deforming too fast, folding triangles and a large spring residual
        reject it while more substeps are still allowed (at the limit they are only logged)."""
        self.verdict.zero_()
        self._in_threads(self._check_launches())
        rows = self.verdict.numpy()
        counts, maxima = rows.sum(axis=0), rows.max(axis=0)
        bad_vertices, flipped = counts[guards.NONFINITE_VERTICES], counts[guards.FLIPPED_FACES]
        speed, bad_body, strain = (maxima[guards.MAX_DEFORMATION_SPEED], maxima[guards.BAD_BODY],
                                   maxima[guards.FINAL_STRAIN])
        if bad_vertices > 0:
            return f"{int(bad_vertices)} vertices got non-finite positions or velocities"
        if bad_body > 0:
            b = self.body.numpy()[0]
            return (f"non-physical gas/body state (volume {b['volume']:.3g} m^3, "
                    f"pressure {b['pressure']:.6g} Pa, moles {b['moles']:.3g})")
        soft = []
        limit = self.cfg.solver.max_edge_fraction * self.mean_edge
        if speed * h > limit:
            soft.append(f"vertices deform {speed * h * 1e3:.3g} mm per substep, more than "
                        f"{limit * 1e3:.3g} mm ({self.cfg.solver.max_edge_fraction} of an edge)")
        folded = int(round(flipped))  # (a count of triangles, in a float slot)
        if folded > self.cfg.solver.max_folded_fraction * self.n_faces:
            soft.append(f"{folded} triangles folded over within the frame")
        if strain > self.cfg.solver.max_spring_residual:
            soft.append(f"edges strained {strain:.3g} (|L - L0| / L0) above {self.cfg.solver.max_spring_residual}")
        if not soft:
            return None
        if last_try:
            self.warnings += 1
            self.last_warning = f"frame at t={self.time:.4f} s kept at the substep limit: " + "; ".join(soft)
            return None
        return "; ".join(soft)

    def _frame(self, dt: float, substeps: int):
        self._launch(rotation.rebase_body, 1, device=self.device, inputs=[self.body, self.shift])
        self._launch(rotation.rebase_vertices, self.n_vertices, device=self.device, inputs=[self.shift, self.x])
        h = dt / substeps
        for _ in range(substeps):
            self._substep(h)

    def _substep(self, h: float):
        dev, prm = self.device, self.params
        n = self.n_vertices
        inv_h2 = 1.0 / (h * h)
        p_a, p_b = self.p
        l_a, l_b = self.lam
        if self.block_loop:  # the whole substep in one launch (block_loop.py)
            def inputs(team):
                return [prm, h, h, inv_h2, inv_h2, self.cfg.solver.damping, self.d_rest_offset,
                        self.d_inv_mass, self.d_spring_rows, self.d_spring_other, self.d_spring_index,
                        self.d_rest_length, self.d_jacobi_scale, self.d_springs, self.d_colour_offsets,
                        self.d_face_offsets, self.d_face_pair, self.d_ring_offsets, self.d_ring, self.d_pair_area,
                        self.cfg.shell.min_area_fraction, self.cfg.shell.min_area_passes, self.cfg.solver.iterations,
                        int(self.cfg.solver.method == "jacobi"), self.volume_every, team,
                        self.d_mass, self.d_geo,
                        self.d_corner_dm_inv, self.d_corner_area0, self.control, self.body, self.x, self.v,
                        self.normal, self.weight_cols, self.weight_sum, self.outlet_frame, self.moment_cols,
                        self.moment_sums, self.v_forced, p_a, p_b, self.p_pred, l_a, l_b, self.grad,
                        self.volume_sums, self.residual, self.floor_stamp]

            w, threads = self.block_loop_width, self.cpu_threads  # (1 off the CPU and for the fibers)
            kernel = block_loop.solve_substep_threads if self.cpu_lanes else block_loop.solve_substep
            if threads <= 1:  # one block of w lanes (a GPU, the CPU's fibers) or one CPU thread
                team = block_loop.make_team(0, w, 1, self._team_sync, self._team_scratch)
                self._launch(kernel, (1, w), block_dim=w, device=dev, inputs=inputs(team))
                return
            cmds = [wp.launch(kernel, (1, 1), block_dim=1, device=dev, record_cmd=True,  # one lane a thread
                              inputs=inputs(block_loop.make_team(lane, threads, threads, self._team_sync,
                                                                 self._team_scratch)))
                    for lane in range(threads)]
            self._call(lambda: self._run_team(cmds))
            return
        surface = [self.d_face_offsets, self.d_face_pair, self.d_geo]
        surface_out = [self.normal, self.weight_cols, self.outlet_frame]
        if self.moment_partials and prm.reaction_mode == REACTION_GEODESIC:  # the weights' block sums too
            w, part = self.width, self._sum_weights.partial
            self._launch(forces.surface_pass_partials, (self.blocks, w), block_dim=w, device=dev,
                         inputs=surface + [w, self.control, self.x], outputs=surface_out + [part])
            self._sum_weights.condense_partials(self.weight_sum2, self._launch)
        else:
            self._launch(forces.surface_pass, n, device=dev, inputs=surface + [self.control, self.x],
                         outputs=surface_out)
            if prm.reaction_mode == REACTION_GEODESIC:
                self._sum_weights(self.weight_cols, self.weight_sum2, self._launch)
        self._launch(gas.gas_step, 1, device=dev,
                  inputs=[prm, h, self.control, self.outlet_frame, self.body, self.weight_sum])
        model, state = self.force_pass_inputs(h)
        if self.moment_partials:  # the moment table summed over each block as it is formed
            w, part = self.width, self._sum_moments.partial
            self._launch(forces.apply_forces_partials, (self.blocks, w), block_dim=w, device=dev,
                         inputs=model + [w] + state, outputs=[self.v_forced, part])
            self._sum_moments.condense_partials(self.moment_sums2, self._launch)
        else:
            self._launch(forces.apply_forces, n, device=dev, inputs=model + state,
                         outputs=[self.v_forced, self.moment_cols])
            self._sum_moments(self.moment_cols, self.moment_sums2, self._launch)
        self._launch(rotation.rigid_step, 1, device=dev, inputs=[h, self.moment_sums, self.body])
        self._launch(rotation.predict, n, device=dev,
                  inputs=[prm, h, self.cfg.solver.damping, self.d_rest_offset, self.body, self.x, self.v_forced],
                  outputs=[self.v, p_a, self.p_pred, l_a, self.volume_lambda, self.residual])
        p_a, (grad, partials, count, k) = self._iterate(inv_h2, p_a, p_b, l_a, l_b)
        # the last volume step, the area floor and finish in one launch
        floor = self.cfg.shell.min_area_fraction if not self.rubber else 0.0
        p_out = self.p[1] if p_a is self.p[0] else self.p[0]
        self._launch(rotation.close_substep, n, device=dev,
                     inputs=[prm, inv_h2, h, self.d_inv_mass, self.d_face_offsets, self.d_face_pair, self.d_pair_area,
                             floor, self.body, p_a, grad, partials, count, self.volume_lambda, k, self.p_pred],
                     outputs=[p_out, self.x, self.v, self.floor_stamp])
        if floor > 0.0 and self.cfg.shell.min_area_passes > 1:
            self._launch(rotation.area_floor_again, n, device=dev,
                         inputs=[self.d_inv_mass, self.d_face_offsets, self.d_face_pair, self.d_pair_area, floor,
                                 h, self.body, p_out, self.floor_stamp],
                         outputs=[self.x, self.v])
        self._volume_sums(self.x)
        self._launch(gas.gas_finish, 1, device=dev, inputs=[prm, h, self.volume_sums, self.body])

    def _gauss_seidel_sweep(self, inv_h2, p, lam, last):
        """One coloured sweep over the springs, in place (rubber: no springs to sweep)."""
        dev, prm = self.device, self.params
        if self.rubber:
            return
        if wp.get_device(dev).is_cpu:
            self._launch(constraints.project_springs_serial, 1, device=dev,
                      inputs=[prm, inv_h2, self.d_inv_mass, self.d_springs, self.d_rest_length,
                              self.d_colour_offsets, int(last), self.body, p, lam, self.residual])
            return
        co = self.colour_offsets
        for c in range(len(co) - 1):
            n_structural, n_bending = co[c + 1][0] - co[c][0], co[c + 1][1] - co[c][1]
            self._launch(constraints.project_springs_colour, n_structural + n_bending, device=dev,
                      inputs=[prm, inv_h2, self.d_inv_mass, self.d_springs, self.d_rest_length,
                              co[c][0], n_structural, co[c][1], int(last), self.body, p, lam, self.residual])

    def _volume_partials(self, p, fold: bool = False):
        """grad V at p and the sums the volume step needs: (partials, how many). `fold`: a
        consumer that adds the block partials itself may get them unsummed (fold_volume_sums)."""
        dev, w = self.device, self.width
        self._launch(constraints.volume_partials, (self.blocks, w), block_dim=w, device=dev,
                  inputs=[self.d_inv_mass, self.d_ring_offsets, self.d_ring, w, self.body, p],
                  outputs=[self.grad, self.volume_partials])
        return self._volume_totals(self.volume_partials, self.blocks, fold and self.fold_volume_sums)

    def _volume_totals(self, partials, blocks: int, fold: bool):
        """A volume step's sums as its consumers take them: the block partials unsummed (`fold`:
        each consumer adds them itself) or condensed to one column; (sums, count)."""
        if fold:
            return partials, blocks
        w = self.width
        self._launch(reduce.condense, (VOLUME_COLUMNS, w), block_dim=w, device=self.device,
                     inputs=[partials, blocks, w], outputs=[self.volume_sums2])
        return self.volume_sums2, 1

    def _volume_sums(self, p):
        """grad V at p, and V and sum w |grad V|^2 into volume_sums."""
        if not self.fused:
            self._launch(constraints.volume_gradient, self.n_vertices, device=self.device,
                      inputs=[self.d_inv_mass, self.d_ring_offsets, self.d_ring, self.body, p],
                      outputs=[self.grad, self.volume_cols])
            self._sum_volume(self.volume_cols, self.volume_sums2, self._launch)
            return
        self._volume_partials(p)

    def _jacobi_model(self, inv_h2):
        """The Jacobi passes' model arguments (constraints.project_springs_*)."""
        return [self.params, inv_h2, self.d_inv_mass, self.d_spring_rows, self.d_spring_other,
                self.d_spring_index, self.d_rest_length, self.d_jacobi_scale]

    def _jacobi_pass(self, inv_h2, p_in, p_out, lam_in, lam_out, last, partials, count, k):
        """One Jacobi spring pass, applying first the volume step pending in `partials` (count 0: none)."""
        w = self.width
        model = self._jacobi_model(inv_h2)
        state = [self.body, p_in, self.grad, partials, count, self.volume_lambda, k, lam_in]
        if self.jacobi_split:
            blocks = n_blocks(self.n_vertices, constraints.SPLIT_VERTICES)
            self._launch(constraints.project_springs_split, (blocks, w), block_dim=w, device=self.device,
                         inputs=model + [int(last)] + state, outputs=[p_out, lam_out, self.residual])
            return
        self._launch(constraints.project_springs_fused, (self.blocks, w), block_dim=w, device=self.device,
                     inputs=model + [w, int(last)] + state, outputs=[p_out, lam_out, self.residual])

    def _predicted_pass(self, inv_h2, p_in, p_out, lam_in, lam_out, last, pending, grad_in, grad_out, it):
        """A Jacobi pass that applies the pending volume step (its sums and gradient `pending`,
        `grad_in`) and forms the next one from its own input and corrections
        (project_springs_predicted); returns that step's (sums, count)."""
        partials, count, k = pending
        model = self._jacobi_model(inv_h2) + [self.d_face_offsets, self.d_face_pair]
        state = [self.body, p_in, grad_in, partials, count, self.volume_lambda, k, lam_in]
        w = self.width
        if self.jacobi_split:
            blocks = n_blocks(self.n_vertices, constraints.SPLIT_VERTICES)
            out = self.predicted_partials[2 + it % 2]
            self._launch(constraints.project_springs_split_predicted, (blocks, w), block_dim=w, device=self.device,
                         inputs=model + [int(last)] + state, outputs=[p_out, lam_out, self.residual, grad_out, out])
        else:
            blocks = self.blocks
            out = self.predicted_partials[it % 2]
            self._launch(constraints.project_springs_predicted, (blocks, w), block_dim=w, device=self.device,
                         inputs=model + [w, int(last)] + state, outputs=[p_out, lam_out, self.residual, grad_out, out])
        return self._volume_totals(out, blocks, blocks <= PREDICTED_FOLD_MAX_BLOCKS and self.fold_volume_sums)

    def _apply_volume(self, inv_h2, partials, count, k, p):
        w = self.width
        self._launch(constraints.apply_volume, (self.blocks, w), block_dim=w, device=self.device,
                     inputs=[self.params, inv_h2, self.d_inv_mass, w, self.body, self.grad, partials, count,
                             self.volume_lambda, k, p])

    def _iterate(self, inv_h2, p_a, p_b, l_a, l_b):
        """solver.iterations constraint passes; returns the array holding the result and the
        volume step still pending, (grad, sums, count, k) (count 0: none), for close_substep.
        Fused (constraints.py): each volume step is formed from block sums and, for Jacobi,
        applied inside the next spring pass (3 launches an iteration). Unfused: the reference
        sequence springs -> volume gradient / sum / multiplier / apply."""
        fused, jacobi = self.fused, self.cfg.solver.method == "jacobi"
        volume = not self.rubber  # rubber: the gas is a pressure force, not a volume target
        iterations = self.cfg.solver.iterations
        # volume steps taken; none pending (predict zeroed the multipliers and the residual)
        k, partials, count = 0, self.volume_partials, 0
        if self._takes_predicted_step():
            grads = (self.grad, self.grad_next)
            for it in range(iterations):
                partials, count = self._predicted_pass(inv_h2, p_a, p_b, l_a, l_b, it == iterations - 1,
                                                       (partials, count, k), grads[it % 2], grads[1 - it % 2], it)
                p_a, p_b, l_a, l_b = p_b, p_a, l_b, l_a
                k += 1
            return p_a, (grads[iterations % 2], partials, count, k)
        every = self.volume_every
        for it in range(iterations):
            last = it == iterations - 1
            if jacobi:
                pending = (partials, count, k) if fused else (self.volume_partials, 0, 0)
                self._jacobi_pass(inv_h2, p_a, p_b, l_a, l_b, last, *pending)
                p_a, p_b, l_a, l_b = p_b, p_a, l_b, l_a
                k += 1
                count = 0  # (taken: the next pass applies only a step formed after this one)
            else:
                self._gauss_seidel_sweep(inv_h2, p_a, l_a, last)
            if not volume or not volume_step_after(it, iterations, every):  # solver.volume_every
                continue
            if not fused:
                self._project_volume(p_a, inv_h2)
                continue
            partials, count = self._volume_partials(p_a, fold=True)
            if not jacobi and not last:  # (Jacobi: the next pass applies it; the last: close_substep)
                self._apply_volume(inv_h2, partials, count, k, p_a)
                k += 1
        if fused and volume:
            return p_a, (self.grad, partials, count, k)
        return p_a, (self.grad, self.volume_partials, 0, 0)

    def _project_volume(self, p, inv_h2):
        dev, n = self.device, self.n_vertices
        self._launch(constraints.volume_gradient, n, device=dev,
                  inputs=[self.d_inv_mass, self.d_ring_offsets, self.d_ring, self.body, p],
                  outputs=[self.grad, self.volume_cols])
        self._sum_volume(self.volume_cols, self.volume_sums2, self._launch)
        self._launch(constraints.volume_multiplier, 1, device=dev,
                  inputs=[self.params, inv_h2, self.volume_sums, self.body])
        self._launch(constraints.project_volume, n, device=dev, inputs=[self.d_inv_mass, self.body, self.grad, p])

    # ---- output -----------------------------------------------------------------------------
    def state(self) -> BalloonState:
        """Copies the few scalars of the balloon to the host (the mesh stays on the device)."""
        b = self.body.numpy()[0]
        res = float(self.residual.numpy()[0])
        vol = float(b["volume"])
        origin = np.array(b["origin"])
        st = BalloonState(
            time=self.time, com=origin + np.array(b["com"]), orientation=np.array(b["orientation"]),
            linear_velocity=np.array(b["com_velocity"]), angular_velocity=np.array(b["omega"]),
            angular_momentum=np.array(b["angular_momentum"]), inertia=np.array(b["inertia"]).reshape(3, 3),
            mass=float(self.shell_mass * b["mass_scale"]), moles=float(b["moles"]), volume=vol,
            rest_volume=float(b["rest_volume"]), pressure=float(b["pressure"]),
            excess_pressure=float(b["pressure"]) - self.cfg.gas.ambient_pressure,
            thrust=np.array(b["thrust"]), torque=np.array(b["torque"]), mass_flow=float(b["mass_flow"]),
            jet_speed=float(b["jet_speed"]), outlet_vertex=self._control["outlet_vertex"],
            outlet_position=origin + np.array(b["outlet_position"]), outlet_normal=np.array(b["outlet_normal"]),
            spring_residual=res, volume_residual=abs(vol - float(b["rest_volume"])) / float(b["rest_volume"]))
        return st

    def _maybe_refresh_geodesics(self, volume: float):
        if self.cfg.forces.reaction_distribution != "geodesic" or self._geo_radius is None:
            return
        if abs(equivalent_radius(volume) / self._geo_radius - 1.0) > 0.10:
            self.refresh_geodesics()

    def vertices(self) -> np.ndarray:
        """(N,3) float64 vertex positions, m, world frame (copies from the device)."""
        origin = np.array(self.body.numpy()[0]["origin"])
        return self.x.numpy().astype(np.float64) + origin

    def velocities(self) -> np.ndarray:
        """(N,3) vertex velocities (m/s) including the rigid spin."""
        st = self.state()
        x = self.vertices()
        return self.v.numpy().astype(np.float64) + np.cross(st.angular_velocity, x - st.com)


    def remeshed(self, path: str) -> "BalloonSim":
        """A simulator on another mesh of the same shape (e.g. another resolution: icosphere:5,
        meshes/round_9k.obj) in this one's state: gas, pose, momentum and controls carry over
        (solver/remesh.py). The old simulator is left as it was."""
        from . import remesh

        mesh = load_mesh(path, self.cfg.mesh.size, self.cfg.mesh.fill_holes)
        outlet = self.cfg.outlet.vertex
        if outlet >= 0:  # the configured outlet (used at reset): the same point of the rest shape
            outlet = int(np.argmin(np.linalg.norm(mesh.vertices - self.mesh.vertices[outlet], axis=1)))
        new = BalloonSim(self.cfg.replace(mesh={"path": path}, outlet={"vertex": outlet}), mesh)
        new.fused, new.block_loop = new.fused and self.fused, new.block_loop and self.block_loop  # (tests turn them off)
        remesh.transfer(self, new)
        return new

    def set_motion(self, linear=(0.0, 0.0, 0.0), angular=(0.0, 0.0, 0.0)):
        """Give the whole balloon a rigid velocity (m/s) and spin (rad/s, world) - for tests/scenes."""
        self.v.assign(np.tile(np.asarray(linear, np.float32), (self.n_vertices, 1)))
        b = self.body.numpy()
        L = self.inertia_now() @ np.asarray(angular, dtype=np.float64)
        body = _body_from_numpy(b[0])
        body.angular_momentum = wp.vec3d(*L)
        body.omega = wp.vec3d(*angular)
        body.com_velocity = wp.vec3d(*linear)
        wp.copy(self.body, wp.array([body], dtype=Body, device="cpu"))

    def inertia_now(self) -> np.ndarray:
        """Inertia tensor about the CoM from the current vertices (host, float64)."""
        x = self.vertices()
        m = self.mass_rest * float(self.body.numpy()[0]["mass_scale"])
        r = x - (m[:, None] * x).sum(0) / m.sum()
        return np.einsum("i,ij->", m, r * r) * np.eye(3) - np.einsum("i,ij,ik->jk", m, r, r)


def make_params(cfg: SimConfig, shell_rest_volume: float, n_structural: int,
                shell_mass: float | None = None) -> Params:
    """The model constants every kernel reads, from the config (SI units)."""
    gas_preset = GASES[cfg.gas.species]
    p = Params()
    p.gravity = wp.vec3d(*cfg.forces.gravity)
    p.ambient_density = cfg.gas.ambient_density
    p.ambient_pressure = cfg.gas.ambient_pressure
    p.drag_coefficient = cfg.forces.drag_coefficient
    p.skin_friction = cfg.forces.skin_friction
    p.buoyancy = int(cfg.forces.buoyancy)
    p.molar_mass = gas_preset.molar_mass
    p.gamma = gas_preset.gamma
    p.temperature = cfg.gas.temperature
    p.gas_constant = R_GAS
    p.excess_pressure = cfg.gas.excess_pressure
    p.rest_volume_follows_gas = int(cfg.gas.rest_volume_follows_gas)
    p.rest_shape_follows_gas = int(cfg.shell.rest_shape_follows_gas)
    p.shell_rest_volume = shell_rest_volume
    p.prestrain = cfg.shell.prestrain
    p.shape_omega = 2.0 * np.pi * cfg.shell.shape_frequency
    p.shell_mass = cfg.shell.mass if shell_mass is None else shell_mass
    p.outlet_area = cfg.outlet.area
    p.discharge_coefficient = cfg.outlet.discharge_coefficient
    p.flow_model = FLOW_BERNOULLI if cfg.outlet.flow_model == "bernoulli" else FLOW_ISENTROPIC
    p.reaction_mode = REACTION_GEODESIC if cfg.forces.reaction_distribution == "geodesic" else REACTION_UNIFORM
    p.structural_compliance = cfg.shell.structural_compliance
    p.bending_compliance = cfg.shell.bending_compliance
    p.volume_compliance = cfg.shell.volume_compliance
    p.n_structural = n_structural
    p.relaxation = cfg.solver.relaxation
    p.damping = cfg.solver.damping
    p.material = 0 if cfg.shell.material == "springs" else 1
    p.membrane_c1 = 0.5 * cfg.shell.shear_modulus
    p.membrane_c2 = 0.5 * cfg.shell.shear_modulus * (cfg.shell.mooney_alpha if cfg.shell.material == "mooney_rivlin" else 0.0)
    p.membrane_thickness = cfg.shell.thickness
    return p


def _body_from_numpy(rec) -> Body:
    body = Body()
    for name in rec.dtype.names:
        val = rec[name]
        cur = getattr(body, name)
        if isinstance(cur, (int, float)):
            setattr(body, name, type(cur)(val))
        else:
            setattr(body, name, type(cur)(*np.asarray(val).ravel().tolist()))
    return body
