"""ROS-free balloon solver: Position-Based Dynamics on NVIDIA Warp (see README)."""
from .config import ConfigError, SimConfig
from .mesh import MeshError, ShellMesh, load_mesh
from .sim import BalloonSim, BalloonState, CommandError

__all__ = ["BalloonSim", "BalloonState", "CommandError", "ConfigError", "MeshError", "ShellMesh",
           "SimConfig", "load_mesh"]
