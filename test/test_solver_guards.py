"""The stability guards: each test shows the failure with the guard off and its fix with it on.
The failures are shown on the paper's springs alone (shell.shape_frequency 0): the default's
whole-body shape spring avoids most of them by itself (README, stability)."""
import math

import numpy as np
import pytest

from solver import DivergenceError, SimConfig
from solver.config import GASES, P_ATM, R_GAS

from solver_scenes import inflate_then_release, make_sim, still_air


def violent_release(guards: bool, dp: float = 10000.0):
    """10 kPa through a 16 mm hole at dt = 1/15 s in one substep: far too large a step for the
    paper's springs alone (shape_frequency 0; the default's whole-body shape spring survives it)."""
    sim = make_sim(gas={"initial_excess_pressure": dp, "excess_pressure": dp}, shell={"shape_frequency": 0.0},
                   solver={"dt": 1 / 15, "substeps": 1, "iterations": 5, "guards": guards},
                   outlet={"area": 2e-4})
    sim.open_outlet(1.0)
    return sim


def test_without_guards_the_violent_release_blows_up():
    sim = violent_release(guards=False)
    for _ in range(30):
        sim.step()
    assert not np.all(np.isfinite(sim.vertices()))  # the failure the guards exist for


def test_guards_roll_back_and_substep_through_it():
    sim = violent_release(guards=True)
    for _ in range(30):
        sim.step()
        st = sim.state()
        assert np.all(np.isfinite(sim.vertices())) and math.isfinite(st.pressure)
    assert sim.rejections > 0 and sim.substeps_used > 1
    assert any(why in sim.last_rejection for why in ("per substep", "non-finite", "edges strained"))


def test_hopeless_frame_is_refused_and_the_state_kept():
    sim = make_sim(gas={"initial_excess_pressure": 2e5, "excess_pressure": 2e5}, shell={"shape_frequency": 0.0},
                   solver={"dt": 1 / 15, "substeps": 1, "iterations": 3, "max_substeps": 8},
                   outlet={"area": 1e-3, "flow_model": "bernoulli"})
    sim.open_outlet(1.0)
    x0 = sim.vertices()
    p0 = sim.state().pressure
    with pytest.raises(DivergenceError, match="substeps"):
        sim.step()
    assert np.array_equal(sim.vertices(), x0)
    assert sim.state().pressure == p0
    assert sim.time == 0.0


def test_compressible_outlet_chokes_where_bernoulli_goes_supersonic():
    """At 100 kPa over ambient (P_atm/P = 0.503 < 0.528 for air) the jet is choked:
    mdot = Cd A P0 sqrt(gamma / (R_s T)) (2 / (gamma + 1))^((gamma + 1) / (2 (gamma - 1))),
    exit speed = the speed of sound at the throat. Bernoulli ignores choking and over-predicts
    the mass flow (by ~45% here), so a violent release drains and kicks far too hard."""
    dp = 1.0e5
    gamma, M = GASES["air"].gamma, GASES["air"].molar_mass
    T = 293.15
    rs = R_GAS / M
    p0 = P_ATM + dp
    mdot_choked = 1e-6 * p0 * math.sqrt(gamma / (rs * T)) * (2 / (gamma + 1)) ** ((gamma + 1) / (2 * (gamma - 1)))
    c_throat = math.sqrt(gamma * rs * T * 2 / (gamma + 1))
    results = {}
    for model in ("isentropic", "bernoulli"):
        sim = make_sim(gas={"species": "air", "initial_excess_pressure": dp, "rest_volume_follows_gas": False},
                       shell={"rest_shape_follows_gas": False},
                       outlet={"area": 1e-6, "flow_model": model},
                       forces={"gravity": [0, 0, 0], "buoyancy": False, "drag_coefficient": 0.0,
                               "skin_friction": 0.0},
                       solver={"substeps": 1, "dt": 1e-4})
        sim.open_outlet(1.0)
        sim.step()
        results[model] = sim.state()
    iso = results["isentropic"]
    assert iso.mass_flow == pytest.approx(mdot_choked, rel=2e-3)
    assert iso.jet_speed == pytest.approx(c_throat, rel=2e-3)
    assert results["bernoulli"].mass_flow > 1.3 * mdot_choked


def folded_faces(x0, x1, faces):
    """Faces whose normal turned by more than 90 degrees between two frames (host, independent)."""
    e = lambda x: np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]])  # noqa: E731
    return int(((e(x0) * e(x1)).sum(1) < 0).sum())


@pytest.mark.parametrize("guards", [False, True])
def test_folding_guard(guards):
    """A 30 kPa release through a 36 mm hole at the default step folds hundreds of triangles
    within single frames without the guards; with them those frames are redone finer and none fold."""
    sim = make_sim(gas={"initial_excess_pressure": 3e4, "excess_pressure": 3e4}, outlet={"area": 1e-3},
                   shell={"shape_frequency": 0.0},
                   solver={"guards": guards})
    sim.open_outlet(1.0)
    folded = 0
    for _ in range(60):
        x0 = sim.vertices()
        sim.step()
        folded += folded_faces(x0, sim.vertices(), sim.mesh.faces)
    if guards:
        assert folded == 0 and sim.rejections > 0
    else:
        assert folded > 50


def smallest_area_ratio(min_area_fraction, iterations):
    """Balloon dog (thin legs): inflate, then a full release at few iterations, no guards; the
    smallest triangle area seen, over its rest area (host, from the vertices)."""
    sim = make_sim(mesh={"path": "meshes/dog_2k5.obj", "size": 0.2},
                   shell={"min_area_fraction": min_area_fraction, "shape_frequency": 0.0},
                   solver={"iterations": iterations, "substeps": 1, "guards": False})
    f = sim.mesh.faces
    area = lambda x: 0.5 * np.linalg.norm(np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]), axis=1)  # noqa: E731
    a0 = area(sim.vertices())
    ratios = []
    inflate_then_release(sim, 0.2, 20, 40, lambda _frame: ratios.append(float((area(sim.vertices()) / a0).min())))
    return min(1.0, *ratios)


@pytest.mark.parametrize("floor", [0.0, 0.05])
def test_area_floor(floor):
    """Without the floor a dog's triangle collapses to ~1% of its rest area or less in one of four
    releases (3, 4, 5 and 6 iterations); with shell.min_area_fraction 0.05 none goes below ~0.05
    in any (measured 8.1-8.4%, asserted 4%). Which release collapses furthest is chaotic: on the
    CPU at 4 / 5 / 6 iterations 0.60 / 1.74 / 0.27% before the drag's arithmetic was simplified
    (session 23), 0.82 / 1.22 / 3.33% after; 2.46 / 2.89 / 2.61% with only the volume gradient's
    triangles added in walk order (session 27, 0.19% at 3 iterations), 0.89 / 1.84 / 1.29% (0.81%
    at 3) with every gather in walk order; at 2 substeps 1.7% on the CPU but 3.6% on an H200
    (session 5). So the smallest of the four is asserted, not one release's."""
    worst = min(smallest_area_ratio(floor, iterations) for iterations in (3, 4, 5, 6))
    if floor == 0.0:
        assert worst < 0.02
    else:
        assert worst > 0.8 * floor


def floor_ratios(passes):
    """The smallest triangle area over the floor (min_area_fraction x rest area x rest_scale^2,
    what the floor holds to) seen in each of nine fast inflate-then-release runs of the dog at
    1 substep, Gauss-Seidel, guards off: 3, 5 and 8 iterations x 0.1, 0.2 and 0.4 mol/s."""
    out = []
    for iterations in (3, 5, 8):
        for rate in (0.1, 0.2, 0.4):
            sim = make_sim(mesh={"path": "meshes/dog_2k5.obj", "size": 0.2},
                           shell={"min_area_fraction": 0.05, "min_area_passes": passes, "shape_frequency": 0.0},
                           solver={"iterations": iterations, "substeps": 1, "guards": False,
                                   "method": "gauss_seidel"})
            f = sim.mesh.faces
            a0 = 0.5 * np.linalg.norm(np.cross(*(sim.vertices()[f[:, k]] - sim.vertices()[f[:, 0]] for k in (1, 2))),
                                      axis=1)
            worst = [np.inf]

            def each(_frame):
                x, rs = sim.vertices(), float(sim.body.numpy()[0]["rest_scale"])
                a = 0.5 * np.linalg.norm(np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]), axis=1)
                ratio = float((a / (a0 * rs * rs)).min()) / 0.05
                worst[0] = min(worst[0], ratio) if np.isfinite(ratio) else np.nan  # (NaN stays: a blow-up)
            inflate_then_release(sim, rate, 20, 40, each)
            out.append(worst[0])
    return np.array(out)


def test_area_floor_second_pass():
    """One Jacobi pass of the floor can push a face next to a collapsing one under it (their shared
    corners move), a second pass puts it back (shell.min_area_passes, default 2). Measured: one pass
    leaves the worst face at 0.14-1.0 of the floor (median 0.65) on the CPU and 0.62-1.0 (median
    0.98) on an H100, two passes 0.83-1.0 and 0.80-1.0 (medians 1.0); the H100 at one pass left
    test_area_floor's dog at 0.53 (frame 57 at 6 iterations), one more pass took it to 1.66. Which
    run collapses furthest is chaotic, so asserted over the nine: one pass falls below 0.8 of the
    floor in some run (the scene probes the case), two passes do better than one, stay above 0.7 in
    all and reach the floor in most."""
    one, two = floor_ratios(1), floor_ratios(2)
    assert np.all(np.isfinite(one)) and np.all(np.isfinite(two))
    assert one.min() < 0.8 and two.min() > one.min()
    assert two.min() > 0.7 and np.median(two) > 0.95


def test_skipping_the_second_floor_pass_gives_the_state_of_always_running_it():
    """The floor's second pass runs only in a substep whose first pass acted (sim.floor_stamp =
    body.substeps of that substep): where the first moved nothing, a second one reads what the
    first evaluated and moves nothing either. A dog collapsing at 1 substep a frame, once as it
    runs and once with the stamp set to each substep's count before it starts, so the second pass
    runs in every substep: positions, velocities and the body come out the same (as values: the
    sign of a zero may differ where a skipped pass would have added +0; a chaotic release would
    amplify any other difference). The floor must have acted in some substeps (the release) and
    not in others (the inflation). The writer not writing fails here; the reader never running
    fails test_area_floor_second_pass."""
    runs = []
    for always in (False, True):
        sim = make_sim(mesh={"path": "meshes/dog_2k5.obj", "size": 0.2},
                       shell={"min_area_fraction": 0.05, "min_area_passes": 2, "shape_frequency": 0.0},
                       solver={"iterations": 5, "substeps": 1, "guards": False, "method": "gauss_seidel"})
        acted = []
        sim.inflate(0.2)
        for frame in range(60):
            if frame == 20:
                sim.inflate(0.0)
                sim.open_outlet(1.0)
            substep = int(sim.body.numpy()[0]["substeps"])
            sim.floor_stamp.fill_(substep if always else -1)  # (-1: so a stamp after the step is this frame's own)
            sim.step()
            acted.append(int(sim.floor_stamp.numpy()[0]) == substep)
        runs.append((sim.x.numpy(), sim.v.numpy(), sim.body.numpy()[0], acted))
    (x0, v0, b0, acted), (x1, v1, b1, _) = runs
    assert 3 <= sum(acted) <= len(acted) - 20, acted
    assert np.all(np.isfinite(x0))
    np.testing.assert_array_equal(x1, x0)
    np.testing.assert_array_equal(v1, v0)
    for field in ("moles", "volume", "pressure", "com", "com_velocity", "angular_momentum", "orientation"):
        np.testing.assert_array_equal(b1[field], b0[field], err_msg=field)


def test_area_floor_pass_keeps_momentum():
    """One pass of the floor on a shell with a pinched patch: triangles pushed open, and the
    mass-weighted sum of the corrections is zero (each face's gradients sum to zero), to float32
    rounding: |sum m dp| < 1e-5 sum m |dp|."""
    import warp as wp

    from solver import constraints

    sim = make_sim(mesh={"path": "icosphere:2", "size": 0.2})
    x = sim.vertices() - sim.state().com
    nb = sim.mesh.faces[sim.mesh.faces[:, 0] == 0][0, 1]
    x[0] = 0.95 * x[nb] + 0.05 * x[0]  # vertex 0 almost onto a neighbour: two triangles become slivers
    p_in = wp.array(x.astype(np.float32), dtype=wp.vec3, device=sim.device)
    p_out = wp.zeros_like(p_in)
    wp.launch(constraints.area_floor, sim.n_vertices, device=sim.device,
              inputs=[sim.d_inv_mass, sim.d_face_offsets, sim.d_face_pair, sim.d_pair_area, 0.5, sim.body, p_in],
              outputs=[p_out])
    dp = p_out.numpy().astype(np.float64) - x.astype(np.float32)
    m = sim.mass_rest[:, None]
    moved = (m * np.abs(dp)).sum()
    assert moved > 0  # the floor acted
    assert np.linalg.norm((m * dp).sum(0)) < 1e-5 * moved


def test_rollback_restores_every_input_of_the_next_try():
    """A rejected frame may leave non-finite scratch state behind (here: grad V, which the rubber's
    pressure force reads first thing); the rollback recomputes it from the restored shape, so the
    retry starts clean: one rejection, then a finite frame (before the fix every retry failed)."""
    import warp as wp

    sim = make_sim(shell={"material": "neo_hookean"}, solver={"method": "gauss_seidel"})
    sim.inflate(0.05)
    sim.step()
    sim.grad.assign(np.full((sim.n_vertices, 3), np.nan, dtype=np.float32))
    sim.step()
    assert sim.rejections == 1
    assert np.isfinite(sim.vertices()).all() and np.isfinite(sim.state().pressure)
    assert isinstance(sim.grad, wp.array)


def fast_deflation(max_spring_residual: float, frames: int = 60, shape_frequency: float = 0.0):
    """Inflate to 8x the slack volume in 0.5 s, then empty it through a 45 mm hole (the jet's
    reaction on the rubber near the outlet). Returns the sim, the most faces seen inverted against
    the rest mesh (the (centroid, face) tetrahedron changed sign) and per frame after the opening
    (excess pressure Pa, rest volume m^3). At the default 4 substeps x 10 iterations the step
    under-converges and over-stretches the shell (edge strain 0.49; converged, 32 x 40: 0.07),
    which folds a ring of faces around the outlet; the strain guard redoes those frames finer."""
    sim = make_sim(mesh={"path": "icosphere:3", "size": 0.28}, forces=still_air(),
                   outlet={"area": 1.6e-3}, solver={"max_spring_residual": max_spring_residual},
                   shell={"shape_frequency": shape_frequency})
    f = sim.mesh.faces
    tet = lambda x: np.einsum("ij,ij->i", x[f[:, 0]] - x.mean(0),  # noqa: E731
                              np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]]))
    rest_sign = np.sign(tet(sim.vertices()))
    st = sim.state()
    rate = (st.pressure + 3000.0) * 7.0 * st.volume / (R_GAS * 293.15) / 0.5  # 7x more moles in 0.5 s
    inverted, history = [0], []

    def record(frame):
        inverted.append(int((np.sign(tet(sim.vertices())) != rest_sign).sum()))
        if frame >= 30:
            st = sim.state()
            history.append((st.excess_pressure, st.rest_volume))

    inflate_then_release(sim, rate, 30, frames - 30, record)
    return sim, max(inverted), history


@pytest.mark.parametrize("limit", [10.0, 0.25])
def test_strain_guard_keeps_a_fast_deflation_from_folding(limit):
    _, worst, _ = fast_deflation(limit)
    if limit < 1:  # the default: frames strained past 25% are redone with more substeps
        assert worst == 0
    else:  # strain check off: over 3% of the 1280 faces fold over
        assert worst > 40


def test_an_emptied_balloon_lies_slack_at_ambient_pressure():
    """The volume floor: the release drains the gas down to ambient pressure and no further, the
    rest volume never drops below the shell's slack volume, and the emptied balloon ends at its
    slack shape: V = V_slack (1%), n = P_atm V / (R T) (to the ringing's 2e-4), no face inverted."""
    sim, worst, history = fast_deflation(0.25, frames=90, shape_frequency=SimConfig().shell.shape_frequency)
    dp = np.array([h[0] for h in history])
    v0 = np.array([h[1] for h in history])
    slack = sim.rest_volume0
    # Never drained below ambient: the outflow stops at ambient, and afterwards the slack shell's
    # volume still rings a little, which moves P = nRT/V by as much (no inflow is modelled):
    # -0.2 Pa on the CPU, -8 Pa (8e-5 P_atm) on an H200 (Gauss-Seidel in colour order there).
    assert dp.min() > -2e-4 * P_ATM
    assert v0.min() >= slack * (1 - 1e-9)
    assert dp[-1] == pytest.approx(0.0, abs=2e-4 * P_ATM) and v0[-1] == pytest.approx(slack, rel=1e-9)
    st = sim.state()
    assert st.volume == pytest.approx(slack, rel=0.01)
    # n was fixed when the outflow stopped at ambient; the ringing volume since moves n R T / V by
    # the pressure bound above (CPU 2e-6, H200 4e-5), so that bound is this one's tolerance too
    assert st.moles == pytest.approx(P_ATM * st.volume / (R_GAS * 293.15), rel=2e-4)
    assert worst == 0


def test_check_frame_counts_what_a_numpy_scan_counts():
    """guards.check_frame (a thread a structural spring, a triangle and a vertex) against NumPy on
    a scrambled, turned sphere: the triangles whose normal turned by more than 90 degrees once the
    body's own turn is taken out, the largest structural strain |L - rest_scale L0| / (rest_scale L0),
    the largest deformation speed |v - v_com|, and a non-finite vertex; one launch and two
    interleaved lanes (a CPU thread each, a row of the verdict each) give the same verdict."""
    import warp as wp
    from scipy.spatial.transform import Rotation

    from solver import guards
    from solver_scenes import TEST_DEVICE
    sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2})
    dev, f = TEST_DEVICE, sim.mesh.faces
    rng = np.random.default_rng(7)
    before = sim.vertices() - sim.state().com
    turn = Rotation.from_rotvec([0.3, -1.1, 2.0])  # the body's turn over the frame
    now = turn.apply(before + rng.normal(scale=0.02, size=before.shape))  # some triangles fold over
    v = rng.normal(size=before.shape)
    v[17] = np.nan
    body_before, body_now = sim.body.numpy().copy(), sim.body.numpy().copy()  # (on the CPU numpy() is a view)
    q0 = Rotation.from_quat(np.asarray(body_before[0]["orientation"], float))  # (x, y, z, w), as Warp's
    body_now[0]["orientation"] = (turn * q0).as_quat()
    body_now[0]["rest_scale"] = 1.07
    body_now[0]["com_velocity"] = (0.1, -0.2, 0.3)
    topo = sim.topology
    springs, rest = topo.springs[:topo.n_structural], sim.d_rest_length.numpy()[:topo.n_structural] * 1.07
    arr = lambda a, t: wp.array(np.asarray(a), dtype=t, device=dev)  # noqa: E731
    n = max(len(now), len(f), topo.n_structural)
    inputs = [arr(body_now, sim.body.dtype), arr(now.astype(np.float32), wp.vec3), arr(v.astype(np.float32), wp.vec3),
              arr(before.astype(np.float32), wp.vec3), arr(body_before, sim.body.dtype), sim.d_faces, sim.d_springs,
              sim.d_rest_length, topo.n_structural]
    verdicts = []
    for lanes in (1, 2):  # one launch (a GPU), or interleaved lanes a CPU thread each (run in turn here)
        verdict = wp.zeros((lanes, 5), dtype=float, device=dev)
        for lane in range(lanes):
            wp.launch(guards.check_frame, len(range(lane, n, lanes)), device=dev, inputs=inputs + [lane, lanes],
                      outputs=[verdict])
        rows = verdict.numpy()
        verdicts.append(np.where(np.isin(np.arange(5), [guards.NONFINITE_VERTICES, guards.FLIPPED_FACES]),
                                 rows.sum(axis=0), rows.max(axis=0)))
    assert np.array_equal(verdicts[0], verdicts[1])
    bad, speed, bad_body, flipped, strain = verdicts[0]
    normal = lambda x: np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])  # noqa: E731
    expected_flipped = int((np.einsum("ij,ij->i", normal(now), turn.apply(normal(before))) < 0).sum())
    assert 0 < expected_flipped < len(f) // 2
    assert flipped == expected_flipped
    lengths = np.linalg.norm(now[springs[:, 0]] - now[springs[:, 1]], axis=1)
    assert strain == pytest.approx(np.max(np.abs(lengths - rest) / rest), rel=1e-5)
    finite = np.isfinite(v).all(axis=1)
    assert bad == 1 and bad_body == 0
    assert speed == pytest.approx(np.linalg.norm(v[finite] - [0.1, -0.2, 0.3], axis=1).max(), rel=1e-5)


def test_the_frame_check_reads_the_state_each_time_it_runs():
    """sim._check_frame records guards.check_frame's launches once and replays them: each replay
    must read the arrays' contents then (a NaN put in after the first check is found, and gone
    once taken out), and the record is made again if an array it names is replaced."""
    import warp as wp
    sim = make_sim(mesh={"path": "icosphere:3", "size": 0.2})
    sim.step(1 / 60)
    assert sim._check_frame(1 / 240, False) is None
    first = sim._check_launches()
    good = sim.x.numpy().copy()
    bad = good.copy()
    bad[5] = np.nan
    wp.copy(sim.x, wp.array(bad, dtype=wp.vec3, device=sim.device))
    assert sim._check_launches() is first  # replayed, not recorded again
    assert sim._check_frame(1 / 240, False) == "1 vertices got non-finite positions or velocities"
    wp.copy(sim.x, wp.array(good, dtype=wp.vec3, device=sim.device))
    assert sim._check_frame(1 / 240, False) is None
    sim.verdict = wp.zeros_like(sim.verdict)  # an array it names replaced: recorded afresh, into the new one
    assert sim._check_launches() is not first
    wp.copy(sim.x, wp.array(bad, dtype=wp.vec3, device=sim.device))
    assert sim._check_frame(1 / 240, False) == "1 vertices got non-finite positions or velocities"
