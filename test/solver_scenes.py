"""Small scenes shared by the solver tests (coarse meshes so the suite stays fast).

The tests run on the CPU in CI; BALLOON_TEST_DEVICE=cuda runs the same tests on a GPU.
"""
import os

import numpy as np

from solver import BalloonSim, SimConfig

TEST_DEVICE = os.environ.get("BALLOON_TEST_DEVICE", "cpu")
SHARED_MESHES = __import__("pathlib").Path(__file__).resolve().parents[2] / "shared" / "meshes"


def make_sim(**sections) -> BalloonSim:
    base = {"mesh": {"path": "icosphere:3", "size": 0.2}, "solver": {"device": TEST_DEVICE}}
    for name, values in sections.items():
        base.setdefault(name, {}).update(values)
    return BalloonSim(SimConfig.from_dict(base))


def still_air(**extra):
    """No gravity, buoyancy or drag: only what the test turns on."""
    forces = {"gravity": [0.0, 0.0, 0.0], "buoyancy": False, "drag_coefficient": 0.0, "skin_friction": 0.0}
    forces.update(extra)
    return forces


def inflate_then_release(sim: BalloonSim, rate: float, inflate_frames: int, release_frames: int,
                         each=None) -> None:
    """The tests' common command sequence: inflate at `rate` mol/s for `inflate_frames`, then stop
    the inflow and open the outlet fully for `release_frames`; `each(frame)` after every step."""
    sim.inflate(rate)
    for frame in range(inflate_frames + release_frames):
        if frame == inflate_frames:
            sim.inflate(0.0)
            sim.open_outlet(1.0)
        sim.step()
        if each is not None:
            each(frame)


def mesh_volume(x: np.ndarray, faces: np.ndarray) -> float:
    """Divergence theorem, float64 on the host: independent of the solver's reduction."""
    v = x[faces]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def momenta(sim: BalloonSim):
    """Linear and angular momentum (about the CoM) from the vertices, on the host."""
    st = sim.state()
    m = sim.mass_rest * st.mass / sim.cfg.shell.mass
    x = sim.vertices()
    v = sim.velocities()
    c = (m[:, None] * x).sum(0) / m.sum()
    p = (m[:, None] * v).sum(0)
    L = (m[:, None] * np.cross(x - c, v)).sum(0)
    return p, L
