"""`fidelity: auto`: pick the cheapest measured setting that meets an error tolerance within a
frame budget, from the benchmark's speed/accuracy table (bench/results/speed_accuracy_*.csv,
written by `python -m bench accuracy` on the device in question).

The table's error is the max of the CoM, orientation, volume, pressure and spin errors against a
converged reference of the same scene (bench/README.md). What was chosen, and why, is returned
as a sentence for the log.
"""
from __future__ import annotations

import csv
import re
from pathlib import Path

from .config import PBD_LIMIT, PREDICTED_VOLUME_ALWAYS, ConfigError, SimConfig

TABLES = Path(__file__).resolve().parents[1] / "bench" / "results"


def load_table(path: Path) -> tuple[list[dict], dict]:
    meta, rows = {}, []
    with open(path) as f:
        lines = []
        for line in f:
            if line.startswith("#"):
                key, _, value = line[1:].partition(":")
                meta[key.strip()] = value.strip()
            else:
                lines.append(line)
    for row in csv.DictReader(lines):
        if row.get("stable") != "True":
            continue
        rows.append({"fidelity": "rigid" if row["series"] == "rigid" else "shell",
                     "pbd": row.get("pbd") == "True",  # the PBD limit: every compliance 0
                     "predicted_volume": row.get("predicted_volume") == "True",  # solver.predicted_volume_max_vertices
                     "volume_every": int(float(row.get("volume_every") or 1)),  # solver.volume_every (older tables: 1)
                     "subdiv": int(row["subdiv"]), "method": row["method"], "reaction": row["reaction"],
                     "iterations": int(row["iterations"]), "substeps": int(row["substeps"]),
                     "ms": float(row["ms_frame"]), "error": float(row["error"])})
    return rows, meta


def choose(rows: list[dict], tolerance: float, budget_ms: float, shape_needed: bool = False):
    """(row, why): the cheapest row with error <= tolerance and ms <= budget; else the most
    accurate within the budget; else the cheapest of all."""
    rows = [r for r in rows if not (shape_needed and r["fidelity"] == "rigid")]
    if not rows:
        raise ConfigError("fidelity auto: the speed/accuracy table has no usable rows")
    ok = [r for r in rows if r["error"] <= tolerance and r["ms"] <= budget_ms]
    if ok:
        return min(ok, key=lambda r: r["ms"]), f"the cheapest measured setting within error {tolerance:g} and {budget_ms:g} ms"
    within = [r for r in rows if r["ms"] <= budget_ms]
    if within:
        return min(within, key=lambda r: r["error"]), (f"no measured setting reaches error {tolerance:g} "
                                                        f"within {budget_ms:g} ms; the most accurate that fits")
    return min(rows, key=lambda r: r["ms"]), f"nothing measured fits {budget_ms:g} ms; the cheapest there is"


def device_kind(device_name: str | None) -> str:
    """The table tag of a device: 'cpu', or 'cuda-<card slug>' for a GPU's name (the benchmark's
    file names, bench.common.device_tag)."""
    if device_name is None:
        return "cpu"
    return "cuda-" + re.sub(r"[^a-z0-9]+", "-", device_name.lower()).strip("-")


def resolve(cfg: SimConfig, device_kind: str) -> tuple[SimConfig, str]:
    """A concrete config (fidelity shell or rigid) for cfg.solver.fidelity == 'auto', and why.
    `device_kind`: 'cpu', 'cuda' or 'cuda-<card>' (device_kind()); a GPU without a table of its
    own uses another card's, and the reason says so."""
    s = cfg.solver
    family = device_kind.split("-")[0]
    path = Path(s.auto_table) if s.auto_table else TABLES / f"speed_accuracy_{device_kind}.csv"
    if not s.auto_table and not path.is_file():  # GPU tables carry the card: speed_accuracy_cuda-<card>.csv
        tagged = sorted(TABLES.glob(f"speed_accuracy_{family}-*.csv"))
        path = tagged[0] if tagged else path
    if not path.is_file():
        raise ConfigError(f"fidelity auto needs a measured speed/accuracy table, '{path}' is missing: "
                          f"run `python -m bench accuracy --device {family}` or set solver.auto_table")
    rows, meta = load_table(path)
    row, why = choose(rows, s.error_tolerance / s.auto_margin, s.frame_budget_ms, s.auto_shape_needed)
    if s.auto_margin != 1.0:
        why += f" (tolerance {s.error_tolerance:g} / margin {s.auto_margin:g})"
    solver = {"fidelity": row["fidelity"], "substeps": row["substeps"]}
    changes = {"solver": solver}
    if row["fidelity"] == "shell":  # the row's whole setting: method, counts, reaction, compliances
        solver.update(method=row["method"], iterations=row["iterations"],
                      # the row's volume step as measured (any size: on; plain: off)
                      predicted_volume_max_vertices=PREDICTED_VOLUME_ALWAYS if row.get("predicted_volume") else 0,
                      volume_every=row.get("volume_every", 1))
        changes["forces"] = {"reaction_distribution": row["reaction"]}
        if row.get("pbd"):
            changes["shell"] = dict(PBD_LIMIT)
    mesh_note = ""
    if cfg.mesh.path.startswith("icosphere:"):
        changes["mesh"] = {"path": f"icosphere:{row['subdiv']}"}
    else:
        mesh_note = f" (mesh '{cfg.mesh.path}' kept: the table is measured on icospheres)"
    if family == "cuda" and device_kind != "cuda" and path.name != f"speed_accuracy_{device_kind}.csv":
        mesh_note += " (measured on another GPU: this one has no table of its own)"
    chosen = cfg.replace(**changes)
    variant = ((" (PBD limit)" if row.get("pbd") else "") + (" (predicted volume step)" if row.get("predicted_volume") else "")
               + (f" (a volume step every {row['volume_every']} passes)" if row.get("volume_every", 1) > 1 else ""))
    text = (f"fidelity auto chose {row['fidelity']}"
            + (f" {row['method']}{variant} {row['reaction']} reaction "
               f"icosphere:{row['subdiv']}" if row["fidelity"] == "shell" else "")
            + f", {row['substeps']} substeps" + (f" x {row['iterations']} iterations" if row["fidelity"] == "shell" else "")
            + f": {row['ms']:.3g} ms/frame, error {row['error']:.3g} on {meta.get('device_name', '?')}"
            + f" - {why}{mesh_note} [{path.name}]")
    return chosen, text
