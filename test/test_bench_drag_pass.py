"""bench.drag_pass: its baseline (the drag as written before session 23) and the solver's
forces.vertex_drag give the same forces on the timed scene (they differ only in rounding), and the
runner writes one row a mesh with every variant timed."""
import json

from bench import drag_pass


def test_baseline_and_solver_drag_agree_and_every_variant_is_timed(tmp_path):
    assert drag_pass.main(["--device", "cpu", "--meshes", "icosphere:3", "--rounds", "1", "--no-charts",
                           "--out", str(tmp_path)]) == 0
    (row,) = json.loads((tmp_path / "drag_pass_cpu_cpu.json").read_text())["rows"]
    assert row["n_vertices"] == 642
    assert row["max_difference_over_largest"] < 1e-5  # float32 rounding of two orders of the same terms
    assert all(row[f"ms_{k}"] > 0 for k in ("now", "plain", "force_pass"))
