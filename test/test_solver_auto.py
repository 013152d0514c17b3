"""fidelity auto: the cheapest measured setting that meets the tolerance within the budget."""
import pytest

from solver import RigidBalloon, SimConfig, make_simulator
from solver.auto import TABLES, choose, load_table

TABLE = TABLES / "speed_accuracy_cpu.csv"
needs_table = pytest.mark.skipif(not TABLE.is_file(), reason="no measured CPU table in bench/results")


def test_choice_rules_on_a_small_table():
    rows = [{"fidelity": "rigid", "subdiv": 3, "method": "-", "iterations": 1, "substeps": 1, "ms": 0.3, "error": 0.12},
            {"fidelity": "rigid", "subdiv": 3, "method": "-", "iterations": 1, "substeps": 4, "ms": 1.4, "error": 0.05},
            {"fidelity": "shell", "subdiv": 3, "method": "gauss_seidel", "iterations": 3, "substeps": 16,
             "ms": 13.0, "error": 0.026},
            {"fidelity": "shell", "subdiv": 2, "method": "gauss_seidel", "iterations": 3, "substeps": 4,
             "ms": 2.3, "error": 0.36}]
    assert choose(rows, 0.06, 16.0)[0]["ms"] == 1.4  # cheapest meeting the tolerance
    assert choose(rows, 0.03, 16.0)[0]["error"] == 0.026  # only the fine shell does
    assert choose(rows, 0.06, 16.0, shape_needed=True)[0]["error"] == 0.026  # no rigid allowed
    row, why = choose(rows, 0.01, 5.0)  # impossible: most accurate within budget, and it says so
    assert row["ms"] == 1.4 and "no measured setting" in why
    row, why = choose(rows, 0.01, 0.1)
    assert row["ms"] == 0.3 and "nothing measured fits" in why


@needs_table
def test_auto_builds_the_chosen_simulator_and_says_why():
    rows, _ = load_table(TABLE)
    cfg = SimConfig.from_dict({"mesh": {"path": "icosphere:4", "size": 0.12},
                               "solver": {"device": "cpu", "fidelity": "auto", "error_tolerance": 0.1,
                                          "auto_margin": 2.0, "frame_budget_ms": 16.0}})
    sim = make_simulator(cfg)
    # the margin: the table's error must be within 0.1 / 2
    best = min((r for r in rows if r["error"] <= 0.05 and r["ms"] <= 16.0), key=lambda r: r["ms"])
    assert sim.cfg.solver.fidelity == best["fidelity"] and sim.cfg.solver.substeps == best["substeps"]
    assert "fidelity auto chose" in sim.auto_reason and "cheapest" in sim.auto_reason
    if best["fidelity"] == "rigid":
        assert isinstance(sim, RigidBalloon)
    sim.inflate(0.1)
    sim.step()
    assert sim.state().moles > 0


def test_auto_on_cuda_reads_the_committed_gpu_table():
    """The GPU's own table (bench/results/speed_accuracy_cuda-<card>.csv, measured on the device)
    is what fidelity auto reads for a cuda config; no GPU is needed to choose."""
    from solver.auto import device_kind, resolve

    tables = sorted(TABLES.glob("speed_accuracy_cuda-*.csv"))
    assert tables, "the measured GPU table is committed in bench/results"
    rows, meta = load_table(tables[0])
    assert "H100" in meta["device_name"] or "H200" in meta["device_name"]
    cfg = SimConfig.from_dict({"mesh": {"path": "icosphere:4", "size": 0.28},
                               "solver": {"device": "cuda", "fidelity": "auto", "error_tolerance": 0.2,
                                          "frame_budget_ms": 1.0}})
    chosen, why = resolve(cfg, device_kind(meta["device_name"]))  # that card: its own table
    tol = 0.2 / cfg.solver.auto_margin  # the default margin keeps the table's error well inside
    best = min((r for r in rows if r["error"] <= tol and r["ms"] <= 1.0), key=lambda r: r["ms"])
    assert (chosen.solver.fidelity, chosen.solver.substeps) == (best["fidelity"], best["substeps"])
    assert chosen.mesh.path == f"icosphere:{best['subdiv']}" and tables[0].name in why
    assert meta["device_name"] in why
    assert "another GPU" not in why
    other, why_other = resolve(cfg, device_kind("NVIDIA B200"))  # a card with no table: another's, said so
    assert other == chosen and "measured on another GPU" in why_other and tables[0].name in why_other
    assert device_kind("NVIDIA H100 80GB HBM3") == "cuda-nvidia-h100-80gb-hbm3" and device_kind(None) == "cpu"


def test_auto_applies_the_whole_measured_setting(tmp_path):
    """The chosen row's reaction distribution and PBD limit (compliances 0) are part of its
    setting: the simulator auto builds is the one that was measured."""
    from solver.auto import resolve

    table = tmp_path / "t.csv"
    table.write_text(
        "# device_name: test\n"
        "series,subdiv,method,reaction,iterations,substeps,n_vertices,ms_frame,stable,error,pbd,fidelity\n"
        "base,3,gauss_seidel,geodesic,3,4,642,4.0,True,0.05,,\n"
        "uniform,3,gauss_seidel,uniform,3,4,642,3.0,True,0.05,,\n"
        "pbd,3,gauss_seidel,geodesic,2,4,642,2.0,True,0.05,True,\n"
        "pbd,3,gauss_seidel,geodesic,1,1,642,0.5,False,inf,True,\n")
    base = {"mesh": {"path": "icosphere:2", "size": 0.2},
            "solver": {"fidelity": "auto", "error_tolerance": 0.1, "auto_margin": 1.0, "frame_budget_ms": 3.5,
                       "auto_table": str(table)}}
    chosen, why = resolve(SimConfig.from_dict(base), "cpu")  # the PBD row: cheapest within 0.1
    assert chosen.shell.structural_compliance == chosen.shell.bending_compliance == chosen.shell.volume_compliance == 0
    assert chosen.solver.iterations == 2 and "PBD limit" in why
    base["shell"] = {"structural_compliance": 1e-4}
    lines = table.read_text().splitlines()
    table.write_text("\n".join(lines[:4]) + "\n")  # no PBD rows: the uniform reaction is the cheapest
    chosen, why = resolve(SimConfig.from_dict(base), "cpu")
    assert chosen.forces.reaction_distribution == "uniform" and chosen.shell.structural_compliance == 1e-4
    assert "uniform reaction" in why


TABLE_HEAD = ("# device_name: test\n"
              "series,subdiv,method,reaction,iterations,substeps,n_vertices,ms_frame,stable,error,pbd,fidelity,"
              "predicted_volume,volume_every\n")


def resolve_from(tmp_path, rows: str, head: str = TABLE_HEAD):
    """fidelity auto on a 3.5 ms budget (error 0.1, no margin) over a GPU table of these rows."""
    from solver.auto import resolve

    table = tmp_path / "t.csv"
    table.write_text(head + rows)
    base = {"mesh": {"path": "icosphere:2", "size": 0.2},
            "solver": {"fidelity": "auto", "error_tolerance": 0.1, "auto_margin": 1.0, "frame_budget_ms": 3.5,
                       "auto_table": str(table)}}
    return resolve(SimConfig.from_dict(base), "cuda")


def test_auto_applies_a_predicted_volume_row(tmp_path):
    """A row measured with the predicted volume step (the GPU sweep's jacobi_predicted series)
    builds a sim with it on at any size; a plain Jacobi row with it off, as it was measured."""
    chosen, why = resolve_from(tmp_path, "jacobi,3,jacobi,geodesic,3,4,642,2.0,True,0.05,,,,\n"
                                         "jacobi_predicted,3,jacobi,geodesic,3,4,642,1.9,True,0.05,,,True,\n")
    assert chosen.solver.predicted_volume_max_vertices >= 10**9 and chosen.solver.method == "jacobi"
    assert "predicted volume" in why
    chosen, why = resolve_from(tmp_path, "jacobi,3,jacobi,geodesic,3,4,642,2.0,True,0.05,,,,\n"
                                         "jacobi_predicted,3,jacobi,geodesic,3,4,642,2.1,True,0.05,,,True,\n")
    assert chosen.solver.predicted_volume_max_vertices == 0 and "predicted" not in why


def test_auto_applies_a_volume_every_row(tmp_path):
    """A row of the sweep's jacobi_volume2 series builds a sim with a volume step every 2nd pass,
    as it was measured; a table without the column (older sweeps) means every pass."""
    chosen, why = resolve_from(tmp_path, "jacobi,3,jacobi,geodesic,4,4,642,2.0,True,0.05,,,,\n"
                                         "jacobi_volume2,3,jacobi,geodesic,4,4,642,1.8,True,0.05,,,,2\n")
    assert chosen.solver.volume_every == 2 and chosen.solver.method == "jacobi"
    assert "every 2 passes" in why
    chosen, why = resolve_from(tmp_path, "jacobi,3,jacobi,geodesic,4,4,642,2.0,True,0.05,,,\n",
                               head=TABLE_HEAD.replace(",volume_every", ""))
    assert chosen.solver.volume_every == 1 and "every" not in why
