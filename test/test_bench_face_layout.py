"""bench.face_layout: the gathers over each vertex's triangles (the normal's, and the drag's loads
of positions and velocities) over SELL-32 slices of the face rows give the CSR gathers' bits
(the same rows in the same order, the walk's carry of k intact); both are timed."""
import json

from bench import face_layout


def test_sliced_face_rows_give_the_csr_gathers_bits(tmp_path):
    assert face_layout.main(["--device", "cpu", "--meshes", "icosphere:3", "--rounds", "1",
                             "--out", str(tmp_path)]) == 0
    (row,) = json.loads((tmp_path / "face_layout_cpu_cpu.json").read_text())["rows"]
    assert row["n_vertices"] == 642 and 0 < row["padding"] < 0.2
    assert row["normal_bits_of_csr"] is True and row["drag_bits_of_csr"] is True
    assert all(row[f"ms_{k}"] > 0 for k in face_layout.VARIANTS)
