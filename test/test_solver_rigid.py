"""The `rigid` fidelity against the full shell: same gas, forces and commands, no membrane."""
import time

import numpy as np
import pytest

from solver import RigidBalloon, SimConfig, make_simulator

from solver_scenes import TEST_DEVICE


def run(fidelity, frames=240, release_at=None):
    cfg = SimConfig.from_dict({"mesh": {"path": "icosphere:4", "size": 0.12},
                               "solver": {"device": TEST_DEVICE, "fidelity": fidelity}})
    sim = make_simulator(cfg)
    sim.inflate(0.15)
    traj = []
    t0 = time.perf_counter()
    for k in range(frames):
        if k == 180:
            sim.inflate(0.0)
        if release_at is not None and k == release_at:
            sim.open_outlet(1.0)
        sim.step()
        traj.append(sim.state())
    return sim, traj, time.perf_counter() - t0


def test_rigid_and_shell_agree_through_inflate_and_hold(capsys):
    """A round balloon inflated for 3 s and held for 1 s rises ~5 m: both levels agree on the
    CoM within 10 cm (2% of the rise; measured 7 cm: the shell flattens a little in the drag and
    rises slightly slower) and on the volume within 1%. (On release they part: the shell's jet tilts
    off the CoM as it deforms and the balloon tumbles, which a rigid body cannot do; bench
    charts that.)"""
    shell, a, ta = run("shell")
    rigid, b, tb = run("rigid")
    assert isinstance(rigid, RigidBalloon)
    com_a = np.array([s.com for s in a])
    com_b = np.array([s.com for s in b])
    assert com_a[-1, 2] > 4.0
    assert np.abs(com_a - com_b).max() < 0.10
    vol_a = np.array([s.volume for s in a])
    vol_b = np.array([s.volume for s in b])
    assert np.abs(vol_a / vol_b - 1).max() < 0.01
    with capsys.disabled():
        print(f"\n  rigid vs shell over 4 s: max CoM gap {np.abs(com_a - com_b).max() * 100:.2f} cm, "
              f"cost {ta:.2f} s vs {tb:.2f} s ({ta / tb:.0f}x)")


def test_rigid_vertices_are_the_rest_shape_scaled_and_moved():
    rigid, traj, _ = run("rigid", frames=60)
    x = rigid.vertices()
    st = traj[-1]
    r = np.linalg.norm(x - st.com, axis=1)
    radius = (3 * st.volume / (4 * np.pi)) ** (1 / 3)
    assert r.mean() == pytest.approx(radius, rel=0.02)  # the icosphere's volume is a bit less than the sphere's
    assert rigid.state().spring_residual == 0.0
