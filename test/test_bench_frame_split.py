"""bench.frame_split: the line ms = fixed + n * per_iteration through frame times at several
iteration counts. The fit against exact lines and a curve that is not one; the runner against
the sims it builds (each at the count it reports)."""
import pytest

from bench import frame_split


def test_fit_line_recovers_an_exact_line_and_flags_a_curve():
    line = frame_split.fit_line([1, 2, 5, 10, 20], [0.075 + 0.0089 * n for n in (1, 2, 5, 10, 20)])
    assert line["fixed_ms"] == pytest.approx(0.075, rel=1e-9)
    assert line["per_iteration_ms"] == pytest.approx(0.0089, rel=1e-9)
    assert line["max_residual_ms"] < 1e-12 and line["fit_ok"]
    kinked = frame_split.fit_line([1, 2, 5, 10, 20], [0.1, 0.1, 0.1, 0.1, 1.0])  # flat, then a jump
    assert not kinked["fit_ok"]
    with pytest.raises(ValueError):
        frame_split.fit_line([10, 10], [0.1, 0.2])


def test_split_times_a_sim_at_each_count_it_reports(monkeypatch):
    from bench import perf

    seen = []

    def fake_time_frames(sim, device, frames, warmup=10, per_frame=True):
        seen.append(sim.cfg.solver.iterations)
        return {"ms_mean": 1.0 + 0.5 * sim.cfg.solver.iterations}  # a known line

    monkeypatch.setattr(perf, "time_frames", fake_time_frames)
    rows, summary = frame_split.split("icosphere:2", "jacobi", "cpu", [1, 3, 6], frames=2, rounds=2)
    assert seen == [1, 3, 6, 1, 3, 6]  # interleaved rounds, each sim at its count
    assert [r["iterations"] for r in rows] == [1, 3, 6] and rows[0]["n_vertices"] == 162
    assert summary["fixed_ms"] == pytest.approx(1.0) and summary["per_iteration_ms"] == pytest.approx(0.5)


def test_the_cli_refuses_a_single_count(tmp_path):
    with pytest.raises(SystemExit):
        frame_split.main(["--device", "cpu", "--iterations", "10", "--out", str(tmp_path)])


def test_split_sweep_fits_each_series_at_one_substep_only(tmp_path):
    csv = tmp_path / "speed_accuracy_x.csv"
    lines = ["# device: cpu", "series,method,n_vertices,iterations,substeps,ms_frame"]
    for n in (1, 5, 10):
        lines.append(f"a,jacobi,642,{n},1,{0.2 + 0.01 * n}")
        lines.append(f"a,jacobi,642,{n},4,{9.0 * n}")  # 4 substeps: not on the line
    lines.append("b,gauss_seidel,642,10,1,0.5")  # one count: no line
    csv.write_text("\n".join(lines) + "\n")
    (a,) = frame_split.split_sweep(csv)
    assert a["series"] == "a" and a["iterations"] == [1, 5, 10]
    assert a["fixed_ms"] == pytest.approx(0.2) and a["per_iteration_ms"] == pytest.approx(0.01)


def test_the_cli_writes_csv_json_and_a_chart_that_make_all_redraws(tmp_path, monkeypatch):
    import json

    from bench import charts, perf

    monkeypatch.setattr(perf, "time_frames", lambda sim, device, frames, warmup=10, per_frame=True:
                        {"ms_mean": 0.3 + 0.02 * sim.cfg.solver.iterations})
    assert frame_split.main(["--device", "cpu", "--meshes", "icosphere:1", "--methods", "jacobi,gauss_seidel",
                             "--iterations", "1,4", "--rounds", "1", "--out", str(tmp_path)]) == 0
    (js,) = tmp_path.glob("frame_split_*.json")
    data = json.loads(js.read_text())
    assert [s["method"] for s in data["summary"]] == ["jacobi", "gauss_seidel"]
    assert data["summary"][0]["per_iteration_ms"] == pytest.approx(0.02)
    assert js.with_suffix(".csv").is_file() and js.with_suffix(".png").stat().st_size > 1000
    js.with_suffix(".png").unlink()
    assert charts.make_all(tmp_path) == [js.with_suffix(".png")] and js.with_suffix(".png").is_file()
