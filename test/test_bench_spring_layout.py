"""bench.spring_layout: the Jacobi spring pass with its CSR rows stored slot-major in slices of 32
(SELL-32), with the rest length and scale per entry, and with the multiplier per entry too (a
copy at each end), gives the CSR pass's positions and multipliers bit for bit; every layout is
timed. sliced_layout puts entry k of row i at its slice's offset + 32 k + i % 32."""
import json

import numpy as np

from bench import spring_layout


def test_sliced_layout_places_each_entry_slot_major_in_its_slice():
    offsets = np.array([0, 2, 5, 6] + [6 + k for k in range(1, 34)])  # 36 rows: two slices
    slice_offsets, degree, pos = spring_layout.sliced_layout(offsets)
    assert list(slice_offsets) == [0, 32 * 3, 32 * 3 + 32 * 1]  # widths 3 (rows 0-31) and 1 (rows 32-35)
    assert list(degree[:4]) == [2, 3, 1, 1]
    assert list(pos[:6]) == [0, 32, 1, 33, 65, 2]  # row 0: slots 0, 1; row 1: 0, 1, 2; row 2: slot 0
    assert len(set(pos.tolist())) == len(pos) and pos.max() < slice_offsets[-1]
    assert pos[-1] == 96 + 35 % 32  # row 35, slot 0, in the second slice


def test_every_layout_gives_the_csr_pass_bits(tmp_path):
    assert spring_layout.main(["--device", "cpu", "--meshes", "icosphere:3", "--rounds", "1",
                               "--out", str(tmp_path)]) == 0
    (row,) = json.loads((tmp_path / "spring_layout_cpu_cpu.json").read_text())["rows"]
    assert row["n_vertices"] == 642 and 0 < row["padding"] < 0.2
    for k in ("sliced", "sliced_entries", "sliced_all"):
        assert row[f"{k}_bits_of_csr"] is True
        assert row[f"ms_{k}"] > 0
