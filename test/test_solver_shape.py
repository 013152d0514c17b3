"""The whole-body shape spring (shell.shape_frequency, rotation.predict): what it fixes, and that it
is an XPBD spring whose natural frequency is the configured one whatever the step."""

import numpy as np
import pytest

from bench import shape_spring
from solver_scenes import TEST_DEVICE, make_sim, still_air


@pytest.mark.parametrize("shape_frequency", [0.0, 40.0])
def test_a_rising_balloon_keeps_its_shape(shape_frequency):
    """Converged (32 substeps x 40 iterations, springs alone) the balloon stays round to 0.03% at
    edge strain 3e-4: 3 kPa against 2 Pa of dynamic pressure. At 4 x 10 the springs alone carry
    the drag only a few edges per iteration: a dent of ~25% of the radius (strain 0.13). With the
    40 Hz shape spring: round to 0.5%."""
    m = shape_spring.rise(TEST_DEVICE, shape_frequency)  # 2.6k vertices, 1 s, 4 x 10 (bench/shape_spring.py)
    assert m["rise_speed"] > 2.0  # it rose, at close to its terminal 2.2 m/s
    if shape_frequency:
        assert m["dent"] < 0.01 and m["bulge"] < 0.01 and m["edge_strain_max"] < 0.01
    else:
        assert m["dent"] > 0.1 and m["edge_strain_max"] > 0.05


def shape_mode_quarter_period(f_hz: float, substeps: int) -> float:
    """Time (s) for a volume-preserving ellipsoidal deformation (x stretched 5%) to first reach
    the round shape under the shape spring alone (springs made negligible, still air): T / 4."""
    sim = make_sim(mesh={"path": "icosphere:2", "size": 0.28}, forces=still_air(),
                   gas={"initial_excess_pressure": 0.0},
                   shell={"shape_frequency": f_hz, "structural_compliance": 1e3, "bending_compliance": 1e3},
                   solver={"substeps": substeps, "dt": 1 / 600, "guards": False})
    x = sim.vertices()
    c = x.mean(0)
    stretch = np.array([1.05, 1.05 ** -0.5, 1.05 ** -0.5])
    sim.x.assign((c + (x - c) * stretch).astype(np.float32))  # (origin 0 at the start)

    def ellipticity():
        y = sim.vertices()
        return np.ptp(y[:, 0]) / np.ptp(y[:, 1]) - 1.0

    e_prev, t_prev = ellipticity(), 0.0
    for _ in range(600):
        sim.step()
        e = ellipticity()
        if e <= 0.0:  # linear interpolation of the crossing
            return t_prev + (sim.time - t_prev) * e_prev / (e_prev - e)
        e_prev, t_prev = e, sim.time
    raise AssertionError("the shape never came back round")


@pytest.mark.parametrize("substeps", [1, 4])
def test_shape_spring_rings_at_its_frequency_whatever_the_step(substeps):
    """XPBD: compliance 1 / (m omega^2) per vertex, so the mode's period is 1/f for any step
    (h omega = 0.1 and 0.026 here; backward-Euler-like error O((h omega)^2)): T/4 within 2%."""
    f = 10.0
    assert shape_mode_quarter_period(f, substeps) == pytest.approx(1 / (4 * f), rel=0.02)


# Momentum with the shape spring at work: test_solver_physics.py, the stretched momentum case.
