"""bench.volume_pass, in blocks of 256 (the CPU's fibers: the GPU's block code path): one tile sum
of (share, weight) a block gives the bits of two tile sums, and the solver's walk around the
one-ring the bits of the gather over face_pair's rows (in walk order: the same triangles in the
same order, each neighbour loaded once), as does the rows' gather with the last k carried; every
variant is timed."""
import json

import warp as wp

from bench import volume_pass


def test_the_solvers_volume_sums_match_face_pairs_and_one_tile_sum_is_two(tmp_path, monkeypatch):
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)  # (a no-op for a GPU's blocks)
    assert volume_pass.main(["--device", "cpu", "--meshes", "icosphere:3", "--rounds", "1",
                             "--out", str(tmp_path)]) == 0
    (row,) = json.loads((tmp_path / "volume_pass_cpu_cpu.json").read_text())["rows"]
    assert row["n_vertices"] == 642  # 3 blocks of 256, the last one partial
    assert row["pairs_sums_vs_two_sums"] == 0.0
    assert row["partials_sums_vs_two_sums"] == 0.0
    assert row["rows_carry_sums_vs_two_sums"] == 0.0  # the carry reuses a loaded k: the same products
    assert row["sliced_sums_vs_two_sums"] == 0.0  # the walk in slices of a warp: the same walk
    assert all(row[f"ms_{k}"] > 0 for k in ("partials", "sliced", "pairs", "rows_carry", "two_sums", "gradient"))
