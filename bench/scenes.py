"""The scenes the benchmarks run (config dicts for solver.SimConfig).

Timing scene (scaling / speed): a helium balloon, 3000 Pa above ambient at the start
(gas.initial_excess_pressure, rest_volume_follows_gas on), then held there by the regulator in a
2 m/s wind with the outlet shut (scaling.steady_scene), full model: gas, gravity, buoyancy, drag,
geodesic-weighted reaction, rigid rotation. Solver: iterations 10, substeps 1, everything else
the SimConfig defaults except solver.guards, which is off (it would redo frames with more
substeps, so the settings timed would not be the settings stated); one extra row per mesh times
the default (guards on).

Physics scenes (METHOD.md section 8), shared by bench/physics.py and test/test_solver_physics.py:
`rigid_vessel` and `helium_balloon` return config sections for a make_sim of either.

Accuracy scene: see accuracy.py.
"""
from __future__ import annotations

import math
from pathlib import Path

from .common import REPO, SHARED, geodesic_method, load_mesh_cached, set_guards, still_air

TIMING_ITERATIONS = 10
TIMING_SUBSTEPS = 1
SIZE = 0.28  # m, the default balloon size


def timing_cfg(mesh_path: str, method: str, reaction: str, device: str, graph: bool = True,
               fill_holes: bool = False, guards: bool = False) -> dict:
    mesh = load_mesh_cached(mesh_path, SIZE, fill_holes)
    return set_guards({
        "mesh": {"path": mesh_path, "size": SIZE, "fill_holes": fill_holes},
        "gas": {"initial_excess_pressure": 3000.0, "rest_volume_follows_gas": True},
        "forces": {"reaction_distribution": reaction, "geodesic_method": geodesic_method(len(mesh.vertices))},
        "solver": {"device": device, "iterations": TIMING_ITERATIONS, "substeps": TIMING_SUBSTEPS,
                   "method": method, "cuda_graph": graph},
    }, guards)


def mesh_file(name: str) -> Path | None:
    """A real test mesh: from .baselines/meshes (carried to the GPU machine) or ../shared/meshes."""
    for d in (REPO / ".baselines" / "meshes", SHARED / "meshes", REPO / "shared" / "meshes"):
        if (d / name).is_file():
            return d / name
    return None


def scaling_meshes(is_cuda: bool, quick: bool) -> list[dict]:
    """Icospheres 4.. (2.5k, 10k, 41k; on CUDA also 164k and 655k, and Fibonacci spheres of
    exactly 100k and 1M vertices for the targets), then fandisk and the bunny."""
    subs = [4, 5, 6, 7, 8] if is_cuda else [4, 5, 6]
    meshes = [{"name": f"icosphere:{s}", "path": f"icosphere:{s}", "fill_holes": False, "subdiv": s} for s in subs]
    if is_cuda:
        meshes.insert(3, {"name": "sphere:100000", "path": "sphere:100000", "fill_holes": False})
        if not quick:
            meshes.append({"name": "sphere:1000000", "path": "sphere:1000000", "fill_holes": False})
    fandisk = mesh_file("fandisk.obj")
    meshes.append({"name": "fandisk", "path": str(fandisk) if fandisk else None, "fill_holes": False,
                   "note": None if fandisk else "fandisk.obj not found (.baselines/meshes or ../shared/meshes)"})
    bunny = mesh_file("stanford-bunny.obj")
    meshes.append({"name": "stanford-bunny", "path": str(bunny) if bunny else None, "fill_holes": True,
                   "note": None if bunny else "stanford-bunny.obj not found"})
    return meshes


G = 9.80665  # m/s^2


def rigid_vessel(dp0: float, area: float, cd: float, species: str = "air", substeps: int = 4,
                 flow: str = "bernoulli") -> dict:
    """10 L vessel that cannot change volume: V0 fixed, hard volume constraint, no motion forces;
    dp0 Pa above ambient, outlet area m^2, discharge coefficient cd."""
    size = 2 * (3 * 0.010 / (4 * math.pi)) ** (1 / 3)
    return {"mesh": {"path": "icosphere:3", "size": size},
            "gas": {"species": species, "initial_excess_pressure": dp0, "rest_volume_follows_gas": False},
            "shell": {"rest_shape_follows_gas": False},
            "outlet": {"area": area, "discharge_coefficient": cd, "flow_model": flow},
            "forces": still_air(reaction_distribution="uniform"),
            "solver": {"dt": 1 / 240, "substeps": substeps}}


def helium_balloon(**forces) -> dict:
    """An 11-inch helium balloon (METHOD.md section 8): 11.4 L of helium, 3 g shell, slack start
    shape. Skin friction off: the references use the sphere's total C_d (friction included)."""
    size = 2 * (3 * 0.0114 / (4 * math.pi)) ** (1 / 3)
    f = {"gravity": [0.0, 0.0, -G], "buoyancy": True, "drag_coefficient": 0.47, "skin_friction": 0.0}
    f.update(forces)
    return {"mesh": {"path": "icosphere:3", "size": size}, "shell": {"mass": 0.003},
            "gas": {"species": "helium", "initial_excess_pressure": 0.0}, "forces": f,
            "solver": {"dt": 1 / 120, "substeps": 4}}
