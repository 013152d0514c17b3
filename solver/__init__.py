"""ROS-free balloon solver: Position-Based Dynamics on NVIDIA Warp (see README)."""
from .config import ConfigError, SimConfig
from .guards import DivergenceError
from .mesh import MeshError, ShellMesh, load_mesh
from .sim import BalloonSim, BalloonState, CommandError
from .rigid import RigidBalloon


def make_simulator(cfg: SimConfig, mesh: ShellMesh | None = None):
    """BalloonSim for fidelity 'shell', RigidBalloon for 'rigid' (same commands and state)."""
    return RigidBalloon(cfg, mesh) if cfg.solver.fidelity == "rigid" else BalloonSim(cfg, mesh)


__all__ = ["make_simulator", "RigidBalloon", "BalloonSim", "BalloonState", "CommandError", "ConfigError", "DivergenceError", "MeshError", "ShellMesh",
           "SimConfig", "load_mesh"]
