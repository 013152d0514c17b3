"""Simulation configuration: plain dataclasses in SI units, loadable from YAML.

Every field has a unit in its comment. Unknown keys are refused (a typo must not silently fall
back to a default), and values are range-checked by `validate()`.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

R_GAS = 8.314462618  # J/(mol K)
# The shell section of the PBD limit of the XPBD solver: every compliance 0 (the multipliers then
# only accumulate); the benchmarks' PBD variants and fidelity auto's PBD rows
PBD_LIMIT = {"structural_compliance": 0.0, "bending_compliance": 0.0, "volume_compliance": 0.0}
P_ATM = 101325.0  # Pa


class ConfigError(ValueError):
    """A configuration value is unknown, of the wrong type or out of range."""


@dataclass
class GasPreset:
    molar_mass: float  # kg/mol
    gamma: float  # heat capacity ratio cp/cv (isentropic outlet flow)


GASES = {
    "helium": GasPreset(molar_mass=0.0040026, gamma=5.0 / 3.0),
    "air": GasPreset(molar_mass=0.0289647, gamma=1.4),
}


@dataclass
class MeshConfig:
    path: str = "icosphere:4"  # file (OBJ/STL/PLY/GLB) or "icosphere:SUBDIV"
    size: float = 0.28  # m, largest extent of the shape the mesh is scaled to (start shape)
    fill_holes: bool = False  # try to close small holes instead of refusing an open mesh


@dataclass
class ShellConfig:
    mass: float = 0.003  # kg, rubber shell mass (lumped per vertex by area)
    structural_compliance: float = 1.0e-4  # m/N, XPBD compliance of edge springs
    bending_compliance: float = 1.0e-2  # m/N, XPBD compliance of bending springs
    volume_compliance: float = 0.0  # m^3/Pa, XPBD compliance of the global volume constraint
    rest_shape_follows_gas: bool = True  # spring rest lengths scale with (V0/V_rest)^(1/3)
    min_area_fraction: float = 0.05  # 1, no triangle's area below this share of its rest area (0: off)
    min_area_passes: int = 2  # Jacobi passes of that floor a substep, at most: one pass can push
    #                           a face next to a collapsing one under the floor (2.7% seen on an
    #                           H100), the second puts it back; it runs only in a substep where
    #                           the first acted somewhere on the mesh; 1: one launch fewer
    prestrain: float = 0.02  # 1, springs rest this much shorter than the inflated shape: the
    #                          membrane tension that keeps a pressurised balloon taut
    shape_frequency: float = 40.0  # Hz, the whole-body shape is held to the springs' own
    #                                equilibrium (the rest shape scaled to V0) by an XPBD spring of
    #                                this natural frequency per vertex (0: off, the paper's springs
    #                                alone; see rotation.predict for why)
    material: str = "springs"  # "springs" (paper), "neo_hookean" or "mooney_rivlin" rubber (membrane.py)
    shear_modulus: float = 3.0e5  # Pa, mu = 2 c1 of the rubber (latex ~0.3 MPa)
    mooney_alpha: float = 0.0  # c2 / c1 (mooney_rivlin); > 0.214 removes the pressure peak
    thickness: float = 2.0e-4  # m, wall thickness of the slack balloon (rubber materials)
    density: float = 1100.0  # kg/m^3 of the rubber; with a rubber material the shell mass is
    #                          density x thickness x area and `mass` is ignored


@dataclass
class GasConfig:
    species: str = "helium"  # "helium" or "air"
    temperature: float = 293.15  # K
    ambient_pressure: float = P_ATM  # Pa
    excess_pressure: float = 3000.0  # Pa, pressure the rubber holds once stretched (METHOD.md §3)
    initial_excess_pressure: float = 0.0  # Pa at start; 0 = slack balloon at ambient pressure
    rest_volume_follows_gas: bool = True  # False holds V0 fixed (rigid vessel)
    ambient_density: float = 1.204  # kg/m^3 (air at 20 C), for buoyancy and drag


@dataclass
class OutletConfig:
    area: float = 2.0e-5  # m^2 (5 mm diameter neck)
    discharge_coefficient: float = 1.0  # C_d of the orifice (paper: 1)
    flow_model: str = "isentropic"  # "isentropic" (compressible, chokes) or "bernoulli" (paper, Mach < 0.3)
    vertex: int = -1  # start outlet vertex; -1 = lowest vertex (-z) of the start mesh


@dataclass
class ForceConfig:
    gravity: tuple = (0.0, 0.0, -9.80665)  # m/s^2, world frame (z up, REP 103)
    buoyancy: bool = True
    drag_coefficient: float = 0.47  # sphere C_d (paper 0.5)
    skin_friction: float = 0.005  # C_f of the tangential flow over each face (damps spin; a
    #                               spinning sphere's moment coefficient is about 7.4 C_f)
    wind: tuple = (0.0, 0.0, 0.0)  # m/s, ambient air velocity
    reaction_distribution: str = "geodesic"  # "geodesic" (METHOD.md §6) or "uniform" (simple PBD)
    geodesic_method: str = "exact"  # "exact" (MMP), "heat" (large meshes) or "dijkstra" (edges)
    geodesic_sigma: float = 0.3  # fraction of the equivalent radius
    geodesic_power: float = 1.2  # exponent p of exp(-(d/sigma)^p)
    geodesic_radius: float = 1.5  # fraction of the equivalent radius; weights are 0 beyond it


# solver.predicted_volume_max_vertices for "at every size" (the largest value ROS and Warp's int32 hold)
PREDICTED_VOLUME_ALWAYS = 2**31 - 1


@dataclass
class SolverConfig:
    fidelity: str = "shell"  # "shell" (the PBD membrane), "rigid" (one rigid body, rigid.py) or
    #                          "auto" (the cheapest measured setting for the two numbers below, auto.py)
    error_tolerance: float = 0.1  # auto: max relative error against the converged reference
    frame_budget_ms: float = 16.0  # auto: wall ms per frame on this device
    auto_shape_needed: bool = False  # auto: the scene needs the shell (no rigid body)
    auto_margin: float = 2.0  # auto: a table error must be <= error_tolerance / auto_margin; on a
    #                          held-out scene errors were up to 2.5x the table's (bench/auto_eval.py)
    auto_table: str = ""  # auto: speed/accuracy CSV ('' = bench/results/speed_accuracy_<device>.csv)
    device: str = "auto"  # "auto", "cuda", "cuda:N" or "cpu"
    dt: float = 1.0 / 60.0  # s, one frame
    substeps: int = 4
    iterations: int = 10
    method: str = "gauss_seidel"  # spring projection: "gauss_seidel" (graph-coloured) or "jacobi"
    relaxation: float = 1.5  # Jacobi over-relaxation of the averaged spring corrections
    damping: float = 0.0  # 1/s, decay rate of deformation velocities (0 = none; quasi-static runs)
    cuda_graph: bool = True  # capture a frame as a CUDA graph on cuda devices
    fused_iterations: bool = True  # GPU: volume step fused into the spring pass (fewer launches;
    #                               matches the unfused sequence, but for Jacobi's predicted step
    #                               below; H200: Jacobi 9-11% faster up to 100k vertices, 3% slower
    #                               at 1M, Gauss-Seidel 2.5-3% faster)
    predicted_volume_max_vertices: int = 20_000  # GPU, Jacobi, fused_iterations: up to this many
    #                                vertices each spring pass also forms the next volume step's sums
    #                                (V after the pass to first order, the gradient at its input): no
    #                                volume_partials launch an iteration (constraints.py); 0 = never.
    #                                H100 (session 13): 11-13% faster at 2.6k and 10k vertices, 12%
    #                                slower at 41k, 27% at 164k. Only at volume_every 1: Jacobi's
    #                                default cadence, 2, was faster still (H100, session 18: 0.1599
    #                                against 0.1729 ms at 2.6k, 0.1782 against 0.1865 at 10k)
    block_loop_max_vertices: int = 1024  # CUDA, Gauss-Seidel: up to this many vertices a substep runs
    #                                     as one launch of one block (block_loop.py; the CPU always, both
    #                                     methods). H100: 1.56x faster at 642 vertices, slower from 2.6k on
    #                                     (one multiprocessor does all the work); Jacobi's split pass
    #                                     is faster without it (0.181 against 0.229 ms at 642)
    volume_every: int = 0  # a volume step after every this many spring passes (and after the
    #                        last); 0 = by method: 2 for Jacobi, 1 for Gauss-Seidel (volume_cadence).
    #                        Jacobi at 2 (session 18): its 304 CPU stability verdicts all unchanged,
    #                        its error against the converged reference within 3% (session 17), and
    #                        0.82-0.95x the GPU frame from 2.6k to 1M vertices (H100). Gauss-Seidel
    #                        at 2 lost the default variant's hardest release (200 kPa) to a
    #                        transient inversion, so it stays 1. At 5 Jacobi's CoM error rose up to
    #                        ~20% in a fast inflation. GPU Jacobi's predicted volume step needs 1
    cpu_threads: int = 0  # CPU: threads that share each substep (the block loop); 0 = one per usable
    #                       core, at most 2 (what was measured: 2 cores), from 2000 vertices on. Sums
    #                       are added in an order that depends on the count: results agree to rounding
    guards: bool = True  # check every frame; roll back and retry with more substeps
    max_substeps: int = 64  # the guards' retry limit
    max_edge_fraction: float = 1.0  # a vertex may deform at most this share of an edge per substep
    max_spring_residual: float = 0.25  # |C| / L0 above this rejects the frame (an under-converged
    #                                    step over-stretches the shell long before it goes non-finite)
    max_folded_fraction: float = 0.01  # share of triangles allowed to fold over within a frame


VOLUME_EVERY_BY_METHOD = {"jacobi": 2, "gauss_seidel": 1}  # solver.volume_every 0 (see SolverConfig)


def volume_cadence(solver: SolverConfig) -> int:
    """Spring passes a volume step: solver.volume_every, or for 0 the method's default."""
    return solver.volume_every or VOLUME_EVERY_BY_METHOD[solver.method]


def volume_step_after(it: int, iterations: int, every: int) -> bool:
    """Whether a volume step follows spring pass `it` (0-based) of `iterations` at a cadence of
    `every` (volume_cadence): after every `every`-th pass and after the last. The multi-launch
    sequence (sim._iterate) and the bench's byte count take it from here; the block loop's kernel
    has the same test inline (a Warp function called from Python costs ~60 us), held to this one
    bit for bit by test_solver_block_loop.py's volume_every cases."""
    return it == iterations - 1 or (it + 1) % every == 0


@dataclass
class SimConfig:
    mesh: MeshConfig = field(default_factory=MeshConfig)
    shell: ShellConfig = field(default_factory=ShellConfig)
    gas: GasConfig = field(default_factory=GasConfig)
    outlet: OutletConfig = field(default_factory=OutletConfig)
    forces: ForceConfig = field(default_factory=ForceConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)

    # ---- construction -------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> "SimConfig":
        cfg = cls()
        for section, values in (data or {}).items():
            if not hasattr(cfg, section) or section.startswith("_"):
                raise ConfigError(f"unknown config section '{section}' "
                                  f"(known: {', '.join(f.name for f in dataclasses.fields(cls))})")
            target = getattr(cfg, section)
            if not isinstance(values, dict):
                raise ConfigError(f"section '{section}' must be a mapping, got {type(values).__name__}")
            for key, value in values.items():
                set_field(target, section, key, value)
        cfg.validate()
        return cfg

    @classmethod
    def from_yaml(cls, path: str | Path) -> "SimConfig":
        with open(path) as f:
            return cls.from_dict(yaml.safe_load(f))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **sections: dict[str, Any]) -> "SimConfig":
        """A copy with some fields changed: cfg.replace(solver={"iterations": 5})."""
        merged = self.to_dict()
        for section, values in sections.items():
            if section not in merged:
                raise ConfigError(f"unknown config section '{section}'")
            merged[section].update(values)
        return SimConfig.from_dict(merged)

    # ---- checks ---------------------------------------------------------------------------
    def validate(self) -> None:
        def positive(section, name, value, allow_zero=False):
            ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
            if not ok:
                raise ConfigError(f"{section}.{name} must be {'>= 0' if allow_zero else '> 0'} "
                                  f"and finite, got {value!r}")

        positive("mesh", "size", self.mesh.size)
        positive("shell", "mass", self.shell.mass)
        if self.shell.material not in ("springs", "neo_hookean", "mooney_rivlin"):
            raise ConfigError("shell.material must be 'springs', 'neo_hookean' or 'mooney_rivlin', "
                              f"got {self.shell.material!r}")
        for name in ("shear_modulus", "thickness", "density"):
            positive("shell", name, getattr(self.shell, name))
        positive("shell", "mooney_alpha", self.shell.mooney_alpha, allow_zero=True)
        positive("solver", "damping", self.solver.damping, allow_zero=True)
        if not 0.0 <= self.shell.min_area_fraction < 1.0:
            raise ConfigError(f"shell.min_area_fraction must be in [0, 1), got {self.shell.min_area_fraction!r}")
        passes = self.shell.min_area_passes
        if isinstance(passes, bool) or not isinstance(passes, int) or passes not in (1, 2):
            raise ConfigError(f"shell.min_area_passes must be 1 or 2, got {self.shell.min_area_passes!r}")
        positive("shell", "shape_frequency", self.shell.shape_frequency, allow_zero=True)
        if not 0.0 <= self.shell.prestrain < 0.5:
            raise ConfigError(f"shell.prestrain must be in [0, 0.5), got {self.shell.prestrain!r}")
        for name in ("structural_compliance", "bending_compliance", "volume_compliance"):
            positive("shell", name, getattr(self.shell, name), allow_zero=True)
        if self.gas.species not in GASES:
            raise ConfigError(f"gas.species must be one of {sorted(GASES)}, got {self.gas.species!r}")
        positive("gas", "temperature", self.gas.temperature)
        positive("gas", "ambient_pressure", self.gas.ambient_pressure)
        positive("gas", "excess_pressure", self.gas.excess_pressure, allow_zero=True)
        positive("gas", "initial_excess_pressure", self.gas.initial_excess_pressure, allow_zero=True)
        positive("gas", "ambient_density", self.gas.ambient_density, allow_zero=True)
        positive("outlet", "area", self.outlet.area)
        if not 0.0 < self.outlet.discharge_coefficient <= 1.0:
            raise ConfigError("outlet.discharge_coefficient must be in (0, 1], "
                              f"got {self.outlet.discharge_coefficient!r}")
        if self.outlet.flow_model not in ("bernoulli", "isentropic"):
            raise ConfigError("outlet.flow_model must be 'bernoulli' or 'isentropic', "
                              f"got {self.outlet.flow_model!r}")
        for name in ("gravity", "wind"):
            vec = getattr(self.forces, name)
            if len(vec) != 3 or not all(math.isfinite(float(c)) for c in vec):
                raise ConfigError(f"forces.{name} must be three finite numbers, got {vec!r}")
        positive("forces", "drag_coefficient", self.forces.drag_coefficient, allow_zero=True)
        positive("forces", "skin_friction", self.forces.skin_friction, allow_zero=True)
        if self.forces.reaction_distribution not in ("geodesic", "uniform"):
            raise ConfigError("forces.reaction_distribution must be 'geodesic' or 'uniform', "
                              f"got {self.forces.reaction_distribution!r}")
        if self.forces.geodesic_method not in ("exact", "heat", "dijkstra"):
            raise ConfigError("forces.geodesic_method must be 'exact', 'heat' or 'dijkstra', "
                              f"got {self.forces.geodesic_method!r}")
        for name in ("geodesic_sigma", "geodesic_power", "geodesic_radius"):
            positive("forces", name, getattr(self.forces, name))
        positive("solver", "dt", self.solver.dt)
        for name in ("substeps", "iterations"):
            value = getattr(self.solver, name)
            if not isinstance(value, int) or value < 1 or value > 1000:
                raise ConfigError(f"solver.{name} must be an integer in 1..1000, got {value!r}")
        if not self.solver.substeps <= self.solver.max_substeps <= 4096:
            raise ConfigError("solver.max_substeps must be in substeps..4096, "
                              f"got {self.solver.max_substeps!r}")
        value = self.solver.block_loop_max_vertices
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ConfigError("solver.block_loop_max_vertices must be an integer >= 0, "
                              f"got {self.solver.block_loop_max_vertices!r}")
        value = self.solver.predicted_volume_max_vertices
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ConfigError("solver.predicted_volume_max_vertices must be an integer >= 0 (0: never), "
                              f"got {value!r}")
        value = self.solver.volume_every
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 1000:
            raise ConfigError(f"solver.volume_every must be an integer in 0..1000 (0: by method), got {value!r}")
        value = self.solver.cpu_threads
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 256:
            raise ConfigError(f"solver.cpu_threads must be an integer in 0..256 (0: automatic), got {value!r}")
        positive("solver", "max_edge_fraction", self.solver.max_edge_fraction)
        positive("solver", "max_spring_residual", self.solver.max_spring_residual)
        positive("solver", "max_folded_fraction", self.solver.max_folded_fraction, allow_zero=True)
        if self.solver.fidelity not in ("shell", "rigid", "auto"):
            raise ConfigError(f"solver.fidelity must be 'shell', 'rigid' or 'auto', got {self.solver.fidelity!r}")
        positive("solver", "error_tolerance", self.solver.error_tolerance)
        positive("solver", "frame_budget_ms", self.solver.frame_budget_ms)
        if not 1.0 <= self.solver.auto_margin <= 100.0:
            raise ConfigError(f"solver.auto_margin must be in 1..100, got {self.solver.auto_margin!r}")
        if self.shell.material != "springs" and self.solver.method != "gauss_seidel":
            raise ConfigError("a rubber shell.material needs solver.method 'gauss_seidel'")
        if self.solver.method not in ("gauss_seidel", "jacobi"):
            raise ConfigError("solver.method must be 'gauss_seidel' or 'jacobi', "
                              f"got {self.solver.method!r}")
        if not 0.0 < self.solver.relaxation < 2.0:
            raise ConfigError(f"solver.relaxation must be in (0, 2), got {self.solver.relaxation!r}")
        dev = self.solver.device
        if not (dev in ("auto", "cpu", "cuda") or (dev.startswith("cuda:") and dev[5:].isdigit())):
            raise ConfigError(f"solver.device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got {dev!r}")


def set_field(target: Any, section: str, key: str, value: Any) -> None:
    """Set one field with a type check; unknown names are an error, not a silent default."""
    fields = {f.name: f for f in dataclasses.fields(target)}
    if key not in fields:
        raise ConfigError(f"unknown parameter '{section}.{key}' (known in '{section}': "
                          f"{', '.join(sorted(fields))})")
    current = getattr(target, key)
    try:
        if isinstance(current, bool):
            if not isinstance(value, bool):
                raise TypeError
        elif isinstance(current, int):
            if isinstance(value, bool) or int(value) != value:
                raise TypeError
            value = int(value)
        elif isinstance(current, float):
            if isinstance(value, bool):
                raise TypeError
            value = float(value)
        elif isinstance(current, tuple):
            value = tuple(float(c) for c in value)
        elif isinstance(current, str):
            if not isinstance(value, str):
                raise TypeError
    except (TypeError, ValueError, OverflowError):  # (OverflowError: int(inf))
        raise ConfigError(f"{section}.{key} must be of type {type(current).__name__}, "
                          f"got {value!r}") from None
    setattr(target, key, value)
