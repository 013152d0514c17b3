"""bench.newton_peer fills Newton's ModelBuilder spring lists from NumPy (its add_spring computes
each rest length in Python): the lists must hold what add_spring would append, pair by pair:
i, j, ke, kd = 0, control = 0 and the rest length |p_i - p_j| of the initial positions."""
import types

import numpy as np

from bench.newton_peer import add_springs
from solver.mesh import fibonacci_sphere, shell_springs


def _builder():
    return types.SimpleNamespace(spring_indices=[], spring_stiffness=[], spring_damping=[],
                                 spring_control=[], spring_rest_length=[])


def test_add_springs_appends_what_add_spring_would_for_every_pair():
    v, f = fibonacci_sphere(300)
    pairs, n_structural = shell_springs(f)
    b = _builder()
    b.spring_rest_length.append(9.0)  # a spring already there stays first
    b.spring_indices += [0, 1]; b.spring_stiffness.append(1.0); b.spring_damping.append(0.5); b.spring_control.append(0.0)
    add_springs(b, pairs, v, ke=1.0e3)
    assert len(b.spring_rest_length) == len(pairs) + 1 and len(b.spring_indices) == 2 * (len(pairs) + 1)
    assert b.spring_indices[2:4] == [int(pairs[0, 0]), int(pairs[0, 1])]
    assert b.spring_indices[-2:] == [int(pairs[-1, 0]), int(pairs[-1, 1])]
    assert b.spring_stiffness[1:] == [1.0e3] * len(pairs) and set(b.spring_damping[1:]) == {0.0}
    for k in (0, n_structural - 1, n_structural, len(pairs) - 1):  # structural and bending alike
        i, j = pairs[k]
        expect = float(np.sqrt(np.sum((v[i].astype(np.float32) - v[j].astype(np.float32)) ** 2)))
        assert abs(b.spring_rest_length[1 + k] - expect) <= 1e-6 * expect
    assert min(b.spring_rest_length[1:]) > 0.0  # no spring joins a vertex to itself


def test_peer_rows_say_why_a_mesh_has_no_newton_row(monkeypatch):
    from bench import newton_peer

    monkeypatch.setattr(newton_peer, "has_module", lambda name: False)
    rows, notes = newton_peer.peer_rows(["icosphere:2"], "cpu", 5)
    assert rows == [] and "newton not installed" in notes[0]

    monkeypatch.setattr(newton_peer, "has_module", lambda name: True)
    calls = []
    monkeypatch.setattr(newton_peer, "measure", lambda mesh, *a: calls.append(mesh) or [{"mesh": mesh}])
    rows, notes = newton_peer.peer_rows(["icosphere:2", "icosphere:3"], "cpu", 5,
                                        allows=lambda mesh: mesh == "icosphere:2")
    assert calls == ["icosphere:2"] and rows == [{"mesh": "icosphere:2"}]
    assert notes == ["icosphere:3: skipped (time budget)"]

    def broken(mesh, *a):
        raise AttributeError("'ModelBuilder' object has no attribute 'spring_indices'")
    monkeypatch.setattr(newton_peer, "measure", broken)
    rows, notes = newton_peer.peer_rows(["icosphere:2"], "cpu", 5)
    assert rows == [] and "not measured: AttributeError" in notes[0]
