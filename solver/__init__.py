"""ROS-free balloon solver: Position-Based Dynamics on NVIDIA Warp (see README)."""
from .config import ConfigError, SimConfig
from .guards import DivergenceError
from .mesh import MeshError, ShellMesh, load_mesh
from .sim import BalloonSim, BalloonState, CommandError
from .rigid import RigidBalloon


def make_simulator(cfg: SimConfig, mesh: ShellMesh | None = None):
    """BalloonSim for fidelity 'shell', RigidBalloon for 'rigid' (same commands and state);
    'auto' first picks one from the measured table (the simulator's `auto_reason` says why)."""
    reason = ""
    if cfg.solver.fidelity == "auto":
        import warp as wp

        from .auto import device_kind, resolve
        from .sim import pick_device

        device = pick_device(cfg.solver.device)
        cfg, reason = resolve(cfg, device_kind(wp.get_device(device).name if device.startswith("cuda") else None))
        mesh = None  # the resolution may have changed
    sim = RigidBalloon(cfg, mesh) if cfg.solver.fidelity == "rigid" else BalloonSim(cfg, mesh)
    sim.auto_reason = reason
    return sim


__all__ = ["make_simulator", "RigidBalloon", "BalloonSim", "BalloonState", "CommandError", "ConfigError", "DivergenceError", "MeshError", "ShellMesh",
           "SimConfig", "load_mesh"]
