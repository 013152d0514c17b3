"""bench.force_pass: the solver's force pass (one tile sum of each thread's moment row a block),
its baseline (one tile sum a column, as before session 26) and the table path (the columns written,
then reduce.block_sums) give the same moment sums bit for bit, in blocks of 256 (the CPU's fibers:
the GPU's block code path), and every variant is timed."""
import json

import warp as wp

from bench import force_pass


def test_one_row_sum_gives_the_bits_of_22_column_sums_and_of_the_table(tmp_path, monkeypatch):
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)  # (a no-op for a GPU's blocks)
    assert force_pass.main(["--device", "cpu", "--meshes", "icosphere:3", "--rounds", "1",
                            "--out", str(tmp_path)]) == 0
    (row,) = json.loads((tmp_path / "force_pass_cpu_cpu.json").read_text())["rows"]
    assert row["n_vertices"] == 642  # 3 blocks of 256, the last one partial
    assert row["table_sums_vs_partials"] == 0.0 and row["columns_sums_vs_partials"] == 0.0
    assert all(row[f"ms_{k}"] > 0 for k in ("partials", "columns", "table", "velocity"))
