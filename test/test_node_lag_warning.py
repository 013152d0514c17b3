"""The node's falling-behind warning: the achieved and requested real-time factors, and on the first
warning of a shell simulation the settings that buy the time back (a CPU user's first demo on a
slow host is where it appears)."""
from conftest import REPO  # noqa: F401  (conftest sets the network environment first)

from balloon_sim_ros.node import _lag_warning  # noqa: E402
from solver import SimConfig  # noqa: E402


def test_the_first_warning_names_the_cheaper_settings_and_later_ones_do_not():
    shell = SimConfig.from_dict({"solver": {"substeps": 4, "iterations": 10}}).solver
    first = _lag_warning(0.614, 1.0, shell, first=True)
    assert first.startswith("falling behind real time: achieved real-time factor 0.61 (requested 1)")
    assert "4 substeps x 10 iterations" in first and "solver.fidelity: auto" in first and "frame_budget_ms" in first
    later = _lag_warning(0.66, 0.5, shell, first=False)
    assert "(requested 0.5)" in later and "substeps" not in later
    auto = SimConfig.from_dict({"solver": {"fidelity": "auto"}}).solver
    assert "substeps" not in _lag_warning(0.5, 1.0, auto, first=True)  # (auto already chose for the budget)
