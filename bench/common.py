"""Shared pieces of the benchmarks: run metadata, progress lines, output files, sim construction.

Every output file carries the same metadata (device name, Warp version, date, git commit): CSVs
as leading `# key: value` lines (pandas: `read_csv(path, comment="#")`), JSONs under "meta",
PNGs in a footer line.
"""
from __future__ import annotations

import argparse
import csv
import datetime as _dt
import importlib.util
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
T_START = time.perf_counter()


# ---- progress ---------------------------------------------------------------------------------
def log(msg: str) -> None:
    print(f"[{time.perf_counter() - T_START:7.1f}s] {msg}", flush=True)


class Budget:
    """Wall-clock budget of the whole run: optional points are skipped once it runs low."""

    def __init__(self, seconds: float | None):
        self.seconds = seconds
        self.reserve = 0.0  # seconds kept for the parts still to come
        self.skipped: list[str] = []

    def elapsed(self) -> float:
        return time.perf_counter() - T_START

    def left(self) -> float:
        return math.inf if self.seconds is None else self.seconds - self.elapsed()

    def allows(self, cost_s: float, what: str) -> bool:
        """True if an estimated `cost_s` still fits; otherwise records `what` as skipped."""
        if self.left() - self.reserve > cost_s:
            return True
        self.skipped.append(what)
        log(f"budget: skipping {what} (est. {cost_s:.0f} s, {self.left():.0f} s left)")
        return False


# ---- metadata ---------------------------------------------------------------------------------
def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def git_commit() -> str:
    env = os.environ.get("BENCH_COMMIT")
    if env:
        return env
    try:
        sha = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=REPO, capture_output=True,
                             text=True, timeout=10).stdout.strip()
        if not sha:
            return "unknown (no git here; set BENCH_COMMIT)"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown (no git here; set BENCH_COMMIT)"


def device_name(device: str) -> str:
    import warp as wp

    d = wp.get_device(device)
    return cpu_model() if d.is_cpu else d.name


def device_tag(device: str) -> str:
    """Short file-name tag: 'cpu' or 'cuda-<gpu slug>' (e.g. cuda-nvidia-h100-80gb-hbm3)."""
    import warp as wp

    from solver.auto import device_kind  # the tag fidelity auto looks its table up by

    d = wp.get_device(device)
    return device_kind(None if d.is_cpu else d.name)


_META: dict | None = None


def _cpu_threads_auto():
    try:
        from solver import block_loop

        return block_loop.cpu_threads(0, 10**9)
    except (ImportError, AttributeError):  # an older solver (BENCH_COMMIT runs of old trees)
        return None


def metadata(device: str, quick: bool) -> dict:
    global _META
    if _META is None:
        import warp as wp

        d = wp.get_device(device)
        _META = {
            "device": str(d.alias if hasattr(d, "alias") else device),
            "device_name": device_name(device),
            "device_tag": device_tag(device),
            "host_cpu": cpu_model(),
            "host_cores": os.cpu_count(),
            # threads a CPU sim uses from 2000 vertices on (solver.cpu_threads: 0, automatic)
            "cpu_threads_auto": _cpu_threads_auto(),
            "warp": wp.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
            "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "commit": git_commit(),
            "quick": bool(quick),
            "command": shlex.join([Path(sys.executable).name, "-m", entry_module()] + sys.argv[1:]),
        }
    return _META


def entry_module(argv0: str | None = None) -> str:
    """The module `python -m` ran: bench for bench/__main__.py, bench.ab for bench/ab.py (so a
    result file's command can be run again as written)."""
    script = Path(sys.argv[0] if argv0 is None else argv0)
    if script.parent.name == "bench" and script.stem not in ("__main__", "__init__"):
        return f"bench.{script.stem}"
    return "bench"


def meta_line(meta: dict) -> str:
    return (f"{meta['device_name']} | warp {meta['warp']} | {meta['date']} | commit {meta['commit']}"
            + (" | --quick" if meta.get("quick") else ""))


# ---- output files -----------------------------------------------------------------------------
def _clean(value):
    """JSON-safe: numpy scalars to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_json(out: Path, name: str, meta: dict, payload: dict) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}_{meta['device_tag']}.json"
    path.write_text(json.dumps(_clean({"meta": meta, **payload}), indent=1))
    log(f"wrote {path.relative_to(REPO) if path.is_relative_to(REPO) else path}")
    return path


def chart_beside(json_path: Path, chart) -> None:
    """`chart(payload, png_path)` drawn from a written result JSON, as the PNG beside it; where
    matplotlib is missing (the GPU machine) it says so and skips it."""
    try:
        log(f"wrote {chart(json.loads(json_path.read_text()), json_path.with_suffix('.png'))}")
    except ImportError as exc:
        log(f"chart skipped ({exc})")


def _fmt(v):
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            return "" if math.isnan(f) else str(f)
        return f"{f:.6g}"
    return v


def write_csv(out: Path, name: str, meta: dict, rows: list[dict]) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}_{meta['device_tag']}.csv"
    keys: list[str] = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    with open(path, "w", newline="") as f:
        for k in ("device_name", "device", "warp", "date", "commit", "quick", "host_cpu"):
            f.write(f"# {k}: {meta[k]}\n")
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(r.get(k, "")) for k in keys})
    log(f"wrote {path.relative_to(REPO) if path.is_relative_to(REPO) else path}")
    return path


def print_table(rows: list[dict], cols: list[str], title: str = "") -> None:
    if title:
        print(f"\n{title}", flush=True)
    cells = [[_fmt(r.get(c, "")) for c in cols] for r in rows]
    cells = [[f"{c:.4g}" if isinstance(c, float) else str(c) for c in row] for row in cells]
    widths = [max(len(c), *(len(row[i]) for row in cells)) if cells else len(c) for i, c in enumerate(cols)]
    print("  ".join(c.rjust(w) for c, w in zip(cols, widths)), flush=True)
    for row in cells:
        print("  ".join(c.rjust(w) for c, w in zip(row, widths)), flush=True)


# ---- command line -----------------------------------------------------------------------------
RESULTS = REPO / "bench" / "results"


def bench_parser(module: str, doc: str, device: str = "cuda", meshes: str | None = None, out: bool = True,
                 device_help: str = "cpu | cuda | cuda:N") -> argparse.ArgumentParser:
    """The parser most benches start from: `python -m bench.<module>` with the module doc as its
    help, --device (default `device`), --meshes when the bench takes a mesh list (comma-separated
    specs: icosphere:N, sphere:N or a path) and --out (default bench/results in this checkout,
    wherever it is run from)."""
    ap = argparse.ArgumentParser(prog=f"python -m bench.{module}", description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default=device, help=device_help)
    if meshes is not None:
        ap.add_argument("--meshes", default=meshes,
                        help="comma-separated mesh specs (icosphere:N, sphere:N, a path)")
    if out:
        ap.add_argument("--out", default=str(RESULTS), help="results folder")
    return ap


# ---- sims -------------------------------------------------------------------------------------
def init_cuda_only(device: str, bench: str, why: str) -> bool:
    """Warp initialised quietly for a GPU-only bench: True on a CUDA device, else it says why not."""
    import warp as wp

    wp.config.quiet = True
    wp.init()
    if wp.get_device(device).is_cuda:
        return True
    log(f"{bench}: CUDA only ({why})")
    return False


def has_module(name: str) -> bool:
    return importlib.util.find_spec(name) is not None


def geodesic_method(n_vertices: int) -> str:
    """The solver's default ("exact", MMP) where it is installed and affordable; else Dijkstra
    (scipy). Only the one-off host set-up depends on it: the per-frame work is the same."""
    if has_module("pygeodesic") and n_vertices <= 12000:
        return "exact"
    return "dijkstra"


_MESHES: dict = {}


def load_mesh_cached(path: str, size: float, fill_holes: bool = False):
    from solver import load_mesh

    key = (path, size, fill_holes)
    if key not in _MESHES:
        if len(_MESHES) > 4:
            _MESHES.clear()
        _MESHES[key] = load_mesh(path, size, fill_holes)
    return _MESHES[key]


def make_sim(cfg: dict):
    """Simulator from a config dict (solver.make_simulator where it exists: shell or rigid
    fidelity), reusing the loaded mesh (the solver memoises its topology)."""
    import solver
    from solver import SimConfig

    c = SimConfig.from_dict(cfg)
    mesh = load_mesh_cached(c.mesh.path, c.mesh.size, c.mesh.fill_holes)
    factory = getattr(solver, "make_simulator", None) or solver.BalloonSim
    return factory(c, mesh)


def csr_springs(sim):
    """(offsets, other, index): the sim's spring entries as CSR rows on its device, for a bench's
    own kernels that walk rows by offsets (the sim's entries may be sliced: sim.sliced_springs)."""
    import warp as wp

    t = sim.topology
    return tuple(wp.array(a, dtype=int, device=sim.device) for a in (t.spring_offsets, t.spring_other, t.spring_index))


def deep_update(base: dict, extra: dict) -> dict:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for k, v in extra.items():
        if isinstance(v, dict):
            out.setdefault(k, {}).update(v)
        else:
            out[k] = v
    return out


def sim_device_bytes(sim) -> int:
    """Bytes of every Warp array the sim (and its reducers) holds on its device."""
    import warp as wp

    seen: set[int] = set()
    total = 0

    def visit(obj, depth=0):
        nonlocal total
        if isinstance(obj, wp.array):
            if id(obj) not in seen:
                seen.add(id(obj))
                total += int(obj.capacity)
            return
        if depth > 2:
            return
        if isinstance(obj, (list, tuple)):
            for o in obj:
                visit(o, depth + 1)
        elif hasattr(obj, "__dict__") and type(obj).__module__.startswith("solver"):
            for o in vars(obj).values():
                visit(o, depth + 1)

    for value in vars(sim).values():
        visit(value)
    return total


def positions_finite(sim) -> bool:
    x = sim.x.numpy() if hasattr(sim, "x") else sim.vertices()
    return bool(np.isfinite(x).all())


def shared_meshes_dir() -> Path | None:
    for p in (REPO / ".baselines" / "meshes", SHARED / "meshes", REPO / "shared" / "meshes"):
        if p.is_dir():
            return p
    return None


def ensure_baselines() -> Path | None:
    """The CEO's probes (and the two real meshes the scaling part uses) in REPO/.baselines/, a
    git-ignored folder that can be carried to the GPU machine (../shared does not travel)."""
    import shutil

    dst = REPO / ".baselines"
    src = SHARED / "baselines"
    if src.is_dir():
        dst.mkdir(exist_ok=True)
        for f in src.iterdir():
            if f.is_file() and not (dst / f.name).exists():
                shutil.copy2(f, dst / f.name)
        meshes = SHARED / "meshes"
        if meshes.is_dir():
            (dst / "meshes").mkdir(exist_ok=True)
            for name in ("fandisk.obj", "stanford-bunny.obj"):
                if (meshes / name).is_file() and not (dst / "meshes" / name).exists():
                    shutil.copy2(meshes / name, dst / "meshes" / name)
    return dst if (dst / "pbd_probe.py").is_file() else None


def config_has(section: str, field_name: str) -> bool:
    """Whether this solver version's SimConfig has `section.field_name` (the bench runs against a
    moving solver: optional features are used only where they exist)."""
    import dataclasses

    from solver.config import SimConfig

    sec = {f.name: f for f in dataclasses.fields(SimConfig)}.get(section)
    if sec is None:
        return False
    return field_name in {f.name for f in dataclasses.fields(sec.default_factory())}


def solver_has(field_name: str) -> bool:
    return config_has("solver", field_name)


def still_air(**extra) -> dict:
    """No gravity, buoyancy, drag or skin friction: only what the caller turns on."""
    f = {"gravity": [0.0, 0.0, 0.0], "buoyancy": False, "drag_coefficient": 0.0}
    if config_has("forces", "skin_friction"):
        f["skin_friction"] = 0.0
    f.update(extra)
    return f


def set_guards(cfg: dict, on: bool) -> dict:
    """solver.guards (roll back a bad frame and redo it with more substeps) where the solver has
    it. The benchmarks time and compare fixed settings, so they switch it off except where a row
    says 'guards on'."""
    if solver_has("guards"):
        cfg.setdefault("solver", {})["guards"] = on
    return cfg
