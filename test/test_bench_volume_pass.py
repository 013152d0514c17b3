"""bench.volume_pass: constraints.volume_partials' one tile sum of (share, weight) a block gives
the block sums of two tile sums, in blocks of 256 (the CPU's fibers: the GPU's block
code path), and every variant is timed."""
import json

import warp as wp

from bench import volume_pass


def test_one_pair_sum_gives_the_block_sums_of_two_and_every_variant_is_timed(tmp_path, monkeypatch):
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)  # (a no-op for a GPU's blocks)
    assert volume_pass.main(["--device", "cpu", "--meshes", "icosphere:3", "--rounds", "1",
                             "--out", str(tmp_path)]) == 0
    (row,) = json.loads((tmp_path / "volume_pass_cpu_cpu.json").read_text())["rows"]
    assert row["n_vertices"] == 642  # 3 blocks of 256, the last one partial
    assert row["partials_sums_vs_two_sums"] == 0.0
    assert all(row[f"ms_{k}"] > 0 for k in ("partials", "two_sums", "gradient"))
