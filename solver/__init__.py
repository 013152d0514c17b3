"""ROS-free balloon solver: Position-Based Dynamics on NVIDIA Warp (see README)."""
from .config import ConfigError, SimConfig
from .guards import DivergenceError
from .mesh import MeshError, ShellMesh, load_mesh
from .sim import BalloonSim, BalloonState, CommandError

__all__ = ["BalloonSim", "BalloonState", "CommandError", "ConfigError", "DivergenceError", "MeshError", "ShellMesh",
           "SimConfig", "load_mesh"]
