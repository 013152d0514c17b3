"""Checks for the generated balloon meshes in meshes/ (see scripts/make_meshes.py)."""

import glob
import importlib.util
import os
import re

import numpy as np
import pytest
import trimesh

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MESH_DIR = os.path.join(REPO, "meshes")
SCRIPT = os.path.join(REPO, "scripts", "make_meshes.py")
OBJS = sorted(glob.glob(os.path.join(MESH_DIR, "*.obj")))


def _load_script():
    spec = importlib.util.spec_from_file_location("make_meshes", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def mm():
    return _load_script()


def _name(path):
    return os.path.basename(path)


def test_meshes_present(mm):
    assert OBJS, "no OBJ files in meshes/ - run scripts/make_meshes.py"
    for shape in mm.SHAPES:
        files = [p for p in OBJS if re.match(r"^%s_[0-9k]+\.obj$" % shape, _name(p))]
        assert len(files) == len(mm.LEVELS), (shape, [_name(p) for p in files])


def test_total_size_small():
    assert sum(os.path.getsize(p) for p in OBJS) < 5 * 1024 * 1024


@pytest.mark.parametrize("path", OBJS, ids=_name)
def test_mesh_valid(path):
    raw = trimesh.load(path, force="mesh", process=False)
    mesh = trimesh.load(path, force="mesh", process=True)  # merges vertices by position
    mesh.merge_vertices()
    assert len(mesh.vertices) == len(raw.vertices), "duplicate vertex positions"
    assert len(mesh.faces) == len(raw.faces), "duplicate / degenerate faces removed on load"
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0, "faces must be wound outward"
    assert mesh.body_count == 1
    assert len(mesh.split(only_watertight=False)) == 1
    assert mesh.euler_number == 2, "expected genus 0"
    assert mesh.area_faces.min() > 1e-12
    # metres: every balloon is a few centimetres to under a metre across
    assert 0.04 < mesh.extents.max() < 1.0
    # name carries the (rounded) vertex count
    tag = re.match(r"^[a-z]+_([0-9k]+)\.obj$", _name(path)).group(1)
    n = len(mesh.vertices)
    approx = float(tag.replace("k", ".")) * 1000 if "k" in tag else float(tag)
    assert abs(approx - n) <= 0.05 * n


@pytest.mark.parametrize("shape", ["round", "ellipsoid", "sausage", "heart", "dog", "star"])
def test_deterministic(mm, shape):
    """Regenerating the coarse mesh in memory reproduces the file to its last written digit
    (1e-6 m). The relaxation amplifies the last bits of NumPy's trigonometry, which differ between
    CPUs (its SIMD paths), so a coordinate that falls near a rounding boundary may come out one unit
    of that digit away: 52 of the star's 7 686 did on an AMD EPYC (session 26); the machines of
    earlier sessions reproduced every digit."""
    mesh = mm.build(shape, "coarse")
    path = os.path.join(MESH_DIR, mm.file_name(shape, mesh))
    assert os.path.exists(path), path
    disk = trimesh.load(path, force="mesh", process=False)
    assert disk.faces.shape == mesh.faces.shape
    assert np.array_equal(disk.faces, mesh.faces)
    assert np.abs(disk.vertices - mesh.vertices).max() <= 1.5e-6  # one unit of the 6th decimal, and its float error


def test_fibonacci_sphere_is_a_closed_outward_sphere():
    """sphere:N (benchmark sizes between icosphere steps): N vertices, Euler characteristic 2,
    every edge shared by two faces, volume within 0.1% of 4/3 pi r^3 at 20k vertices."""
    import trimesh as tm

    from solver.mesh import load_mesh

    m = load_mesh("sphere:20000", 0.3)
    assert len(m.vertices) == 20000
    t = tm.Trimesh(m.vertices, m.faces, process=False)
    assert t.is_watertight and t.is_winding_consistent and t.euler_number == 2
    assert abs(m.volume / (4 / 3 * np.pi * 0.15 ** 3) - 1) < 1e-3
