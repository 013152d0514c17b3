"""Bad input never crashes the solver or changes its state: it is refused with a reason."""
import math

import numpy as np
import pytest

from solver import CommandError, ConfigError, SimConfig

from solver_scenes import inflate_then_release, make_sim


@pytest.mark.parametrize("bad", [math.nan, math.inf, -0.1, 1e9, "fast", None])
def test_bad_inflate_rate_is_refused_and_state_unchanged(bad):
    sim = make_sim()
    sim.inflate(0.05)
    before = dict(sim._control)
    with pytest.raises(CommandError):
        sim.inflate(bad)
    assert sim._control == before


@pytest.mark.parametrize("bad", [math.nan, -0.5, 1.5])
def test_bad_outlet_opening_is_refused(bad):
    sim = make_sim()
    with pytest.raises(CommandError):
        sim.open_outlet(bad)
    assert sim._control["opening"] == 0.0


def test_outlet_point_far_from_surface_is_refused():
    sim = make_sim()
    with pytest.raises(CommandError, match="from the surface"):
        sim.set_outlet_point([5.0, 0.0, 0.0])
    idx = sim.set_outlet_point([0.1, 0.0, 0.0])  # on the surface of the 0.2 m sphere
    assert sim.vertices()[idx][0] == pytest.approx(0.1, abs=0.01)
    with pytest.raises(CommandError):
        sim.set_outlet_vertex(10 ** 6)


def test_bad_step_is_refused():
    sim = make_sim()
    with pytest.raises(CommandError):
        sim.step(math.nan)
    with pytest.raises(CommandError):
        sim.step(-1.0)
    assert sim.time == 0.0


@pytest.mark.parametrize("cfg, match", [
    ({"solver": {"iteratons": 5}}, "unknown parameter 'solver.iteratons'"),
    ({"solverr": {}}, "unknown config section"),
    ({"solver": {"iterations": 0}}, "solver.iterations"),
    ({"solver": {"iterations": 2.5}}, "solver.iterations"),
    ({"solver": {"iterations": math.inf}}, "solver.iterations must be of type int"),
    ({"shell": {"min_area_passes": math.nan}}, "shell.min_area_passes must be of type int"),
    ({"gas": {"species": "hydrogen"}}, "gas.species"),
    ({"shell": {"mass": -1.0}}, "shell.mass"),
    ({"shell": {"min_area_passes": 3}}, "shell.min_area_passes must be 1 or 2"),
    ({"shell": {"min_area_passes": 0}}, "shell.min_area_passes must be 1 or 2"),
    ({"solver": {"dt": math.nan}}, "solver.dt"),
    ({"forces": {"gravity": [0, 0]}}, "forces.gravity"),
    ({"gas": {"rest_volume_follows_gas": "yes"}}, "must be of type bool"),
])
def test_bad_config_is_refused_with_reason(cfg, match):
    with pytest.raises(ConfigError, match=match):
        SimConfig.from_dict(cfg)


def test_state_is_always_finite_through_a_full_cycle():
    sim = make_sim()

    def finite(_frame):
        st = sim.state()
        assert np.all(np.isfinite(st.com)) and math.isfinite(st.pressure)

    inflate_then_release(sim, 0.2, 60, 60, finite)
    assert np.all(np.isfinite(sim.vertices()))
