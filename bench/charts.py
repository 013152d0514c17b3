"""PNG charts from the JSON results (matplotlib, Agg): `python -m bench chart bench/results`.

scaling_<tag>.png         ms/frame against vertices (log-log) per variant, the probes dashed;
                          right: share of the memory-bandwidth limit (access model)
speed_accuracy_<tag>.png  error against ms/frame (log-log) of the sweep, Pareto front, budgets
accuracy_<tag>.png        the reference run's curves beside the default setting's
frame_split_<tag>.png     ms/frame against iterations per mesh, the fitted fixed + per-iteration line
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .common import meta_line  # noqa: E402


def _footer(fig, meta):
    fig.text(0.01, 0.005, meta_line(meta), fontsize=7, color="0.35", ha="left", va="bottom")


def save(fig, meta: dict, path: Path, dpi: int = 90, rect=(0, 0.04, 1, 1)) -> Path:
    """A chart's last steps: the footer naming the run, the layout (rect leaves the footer its
    strip), the PNG, the figure closed; the path."""
    _footer(fig, meta)
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _fin(v):
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def _graph_label(r: dict) -> str:
    """'on' / 'off' / 'n/a' (CPU), with ' unfused' for the CUDA reference rows."""
    g = r["cuda_graph"]
    if r.get("reference"):  # e.g. the multi-launch sequence beside the default block loop
        return f"{g} {r['reference']}"
    return g + " unfused" if g != "n/a" and r.get("fused") == "off" else g


def scaling_chart(data: dict, speed: dict | None, path: Path) -> Path:
    meta = data["meta"]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5))
    series: dict = {}
    others = []
    for r in data["rows"]:
        if not _fin(r.get("ms_mean")):
            continue
        if not str(r["mesh"]).startswith(("icosphere", "sphere:")):
            others.append(r)
            continue
        key = (r["method"], r["reaction"], _graph_label(r), r.get("guards", "off"))
        if r.get("fidelity", "shell") != "shell":
            key = ("rigid", "-", "n/a", "off")
        series.setdefault(key, []).append(r)
    colour_of = {}
    for (method, reaction, graph, guards), rows in sorted(series.items()):
        rows = sorted(rows, key=lambda r: r["n_vertices"])
        lab = "rigid body (host, no shell)" if method == "rigid" else (
            f"{'GS' if method == 'gauss_seidel' else 'Jacobi'} {reaction}"
            + (f" graph {graph}" if graph != "n/a" else "") + (" guards on" if guards == "on" else ""))
        style = "-o" if reaction == "geodesic" and guards == "off" else (":^" if guards == "on" else "--s")
        line, = ax.plot([r["n_vertices"] for r in rows], [r["ms_mean"] for r in rows], style, ms=4, label=lab)
        colour_of[(method, reaction, graph, guards)] = line.get_color()
        if guards == "off" and reaction == "geodesic" and graph in ("on", "n/a"):
            ax2.plot([r["n_vertices"] for r in rows], [r.get("pct_of_mem_limit_access") or float("nan") for r in rows],
                     "-o", ms=4, color=line.get_color(), label=lab + " (access)")
            ax2.plot([r["n_vertices"] for r in rows],
                     [r.get("pct_of_mem_limit_compulsory") or float("nan") for r in rows], ":o", ms=3,
                     color=line.get_color(), label=lab + " (compulsory)")
    for r in others:  # real meshes: markers in their variant's colour, named once
        key = (r["method"], r["reaction"], _graph_label(r), r.get("guards", "off"))
        if r.get("fidelity", "shell") != "shell":
            key = ("rigid", "-", "n/a", "off")
        ax.plot([r["n_vertices"]], [r["ms_mean"]], "*", ms=9, color=colour_of.get(key, "k"), alpha=0.8)
    for name in sorted({r["mesh"] for r in others}):
        rs = [r for r in others if r["mesh"] == name]
        ax.annotate(name, (rs[0]["n_vertices"], max(r["ms_mean"] for r in rs)), fontsize=7,
                    xytext=(2, 4), textcoords="offset points")
    if speed:
        probe: dict = {}
        key = "ms_graph" if any(_fin(r.get("ms_graph")) for r in speed.get("probes_raw", [])) else "ms_plain"
        for r in speed.get("probes_raw", []):
            if _fin(r.get(key)):
                probe.setdefault(r["variant"], []).append((r["n_vertices"], r[key]))
        for var, pts in sorted(probe.items()):
            pts.sort()
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "k--" if var != "newton-xpbd" else "m--",
                    alpha=0.35 + 0.2 * (var == "gather"), lw=1, label=f"probe {var}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("vertices")
    ax.set_ylabel("ms / frame (10 iterations, 1 substep)")
    ax.grid(True, which="both", alpha=0.3)
    fits = {(e["method"], e["reaction"], e["cuda_graph"]): e for e in data.get("exponents", [])
            if not (e["cuda_graph"] != "n/a" and e.get("fused") == "off")}
    txt = "; ".join(f"{'GS' if m == 'gauss_seidel' else 'J'} {re_[:3]} {g}: N^{e['exponent_largest3']:.2f}"
                    for (m, re_, g), e in fits.items() if re_ == "geodesic")
    ax.set_title(f"frame time vs mesh size\n{txt}", fontsize=9)
    ax.legend(fontsize=7)
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    ax2.set_xlabel("vertices")
    ax2.set_ylabel("% of the memory-bandwidth limit")
    bw = data.get("bandwidth", {}).get("bandwidth_GBps")
    ax2.set_title(f"roofline (copy bandwidth {bw:.0f} GB/s)" if bw else "roofline", fontsize=9)
    ax2.axhline(100, color="r", lw=0.8)
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=7)
    return save(fig, meta, path, dpi=90, rect=(0, 0.03, 1, 1))


def _short(series: str) -> str:
    if series == "base":
        return ""
    if series.startswith("icosphere:"):
        return " ico" + series.split(":")[1]
    if series == "jacobi_predicted":
        return " jpv"
    if series == "jacobi_volume2":
        return " jv2"
    return " " + series[:3]


def speed_accuracy_chart(data: dict, path: Path) -> Path:
    meta = data["meta"]
    fig, ax = plt.subplots(figsize=(9, 6))
    pts = data["points"]
    colours = {}
    unstable = 0
    for p in pts:
        if not (_fin(p.get("error")) and _fin(p.get("ms_frame"))):
            unstable += 1
            continue
        s = p["series"]
        if s not in colours:
            colours[s] = f"C{len(colours)}"
    for s, c in colours.items():
        sel = [p for p in pts if p["series"] == s and _fin(p.get("error")) and _fin(p.get("ms_frame"))]
        name = {"base": f"GS geodesic icosphere:{sel[0]['subdiv']}" if sel else "base",
                "jacobi": "Jacobi geodesic", "uniform": "GS uniform (simple PBD)",
                "jacobi_predicted": "Jacobi geodesic, predicted volume step",
                "jacobi_volume2": "Jacobi geodesic, a volume step every 2nd pass",
                "pbd": "GS geodesic, PBD limit (compliance 0)",
                "rigid": "rigid body, no shell (solver.fidelity rigid)"}.get(s, f"GS geodesic {s}")
        ax.scatter([p["ms_frame"] for p in sel], [p["error"] for p in sel], s=[8 + 4 * math.log2(p["substeps"] * 2) ** 2
                                                                              for p in sel],
                   c=c, alpha=0.6, label=name)
    front = sorted([p for p in pts if p.get("pareto")], key=lambda p: p["ms_frame"])
    if front:
        ax.step([p["ms_frame"] for p in front], [p["error"] for p in front], "k-", where="post", lw=1,
                label="Pareto front")
        for p in front:
            ax.annotate(f"{p['substeps']}x{p['iterations']}" + _short(p["series"]),
                        (p["ms_frame"], p["error"]), fontsize=6, xytext=(3, 3), textcoords="offset points")
    unc = (data.get("reference") or {}).get("uncertainty")
    if _fin(unc):
        ax.axhline(unc, color="r", ls="--", lw=0.8)
        ax.text(0.99, unc, "reference uncertainty (its own step/iteration refinement)", fontsize=7, color="r",
                ha="right", va="bottom", transform=ax.get_yaxis_transform())
    shell = [p for p in pts if p.get("fidelity", "shell") == "shell" and _fin(p.get("error")) and _fin(p.get("ms_frame"))]
    sfront = sorted([p for p in shell if not any(
        q["ms_frame"] <= p["ms_frame"] and q["error"] <= p["error"] and (q["ms_frame"] < p["ms_frame"] or q["error"] < p["error"])
        for q in shell)], key=lambda p: p["ms_frame"])
    if sfront and len(sfront) != len(front):
        ax.step([p["ms_frame"] for p in sfront], [p["error"] for p in sfront], "-", color="0.5", where="post", lw=1,
                label="Pareto front, shell model only")
        for p in sfront:
            ax.annotate(f"{p['substeps']}x{p['iterations']}" + _short(p["series"]),
                        (p["ms_frame"], p["error"]), fontsize=6, color="0.3", xytext=(3, -8), textcoords="offset points")
    for b in data.get("budgets_ms", []):
        ax.axvline(b, color="0.6", ls=":", lw=0.8)
        ax.text(b, 1.0, f" {b:g} ms", fontsize=7, color="0.4", va="top", transform=ax.get_xaxis_transform())
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("ms / frame (median, synchronised)")
    ax.set_ylabel("error vs reference (max of CoM, orientation, volume, pressure, omega)")
    ref = data.get("reference", {})
    ax.set_title(f"speed vs accuracy: labels substeps x iterations; reference icosphere:{ref.get('subdiv')} "
                 f"{ref.get('method', '')} {ref.get('substeps')}x{ref.get('iterations')}" + (f"; {unstable} unstable runs not shown"
                                                                      if unstable else ""), fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right", framealpha=0.85)
    return save(fig, meta, path, dpi=90, rect=(0, 0.03, 1, 1))


def accuracy_chart(data: dict, path: Path) -> Path:
    import numpy as np

    meta = data["meta"]
    cur = data.get("curves", {})
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for name, c in cur.items():
        if not c or not c.get("t"):
            continue
        t = np.array(c["t"])
        ls = "-" if name == "reference" else "--"
        axes[0, 0].plot(t, np.linalg.norm(np.array(c["omega"]), axis=1), ls, label=name)
        axes[0, 1].plot(t, np.array(c["dp"]), ls, label=name)
        com = np.array(c["com"])
        axes[1, 0].plot(t, com[:, 2], ls, label=f"{name} z")
        axes[1, 0].plot(t, com[:, 0], ls, alpha=0.6, label=f"{name} x")
        axes[1, 1].semilogy(t, np.maximum(np.array(c["residual"]), 1e-9), ls, label=name)
    for a, (title, yl) in zip(axes.ravel(), [("angular speed", "|omega| rad/s"), ("excess pressure", "Pa"),
                                              ("centre of mass", "m"), ("spring residual max|C|/L0", "1")]):
        a.set_title(title, fontsize=9)
        a.set_ylabel(yl)
        a.set_xlabel("t s")
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7)
    ref = data.get("reference", {})
    fig.suptitle(f"accuracy scene: reference icosphere:{ref.get('subdiv')} substeps {ref.get('substeps')} x "
                 f"iterations {ref.get('iterations')} vs default 4 x 10", fontsize=10)
    return save(fig, meta, path, dpi=80, rect=(0, 0.03, 1, 0.97))


def frame_split_chart(data: dict, path: Path) -> Path:
    """bench.frame_split: a panel a mesh, each method's frame times and the line through them."""
    meshes = list(dict.fromkeys(s["mesh"] for s in data["summary"]))
    fig, axes = plt.subplots(1, len(meshes), figsize=(5 * len(meshes), 4.2), squeeze=False)
    for ax, mesh in zip(axes[0], meshes):
        for s in (s for s in data["summary"] if s["mesh"] == mesh):
            pts = [r for r in data["frames"] if r["mesh"] == mesh and r["method"] == s["method"]]
            n = [r["iterations"] for r in pts]
            line, = ax.plot(n, [s["fixed_ms"] + k * s["per_iteration_ms"] for k in n], "-", alpha=0.6)
            ax.plot(n, [r["ms_frame"] for r in pts], "o", color=line.get_color(),
                    label=f"{s['method']}: {s['fixed_ms']:.3g} ms + {1e3 * s['per_iteration_ms']:.3g} us/iter"
                          + ("" if s["fit_ok"] else " (not a line)"))
        ax.set_title(f"{mesh} ({pts[0]['n_vertices'] if pts else '?'} vertices)", fontsize=9)
        ax.set_xlabel("constraint iterations (1 substep)")
        ax.set_ylabel("ms / frame")
        ax.set_ylim(bottom=0)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return save(fig, data["meta"], path, dpi=80)


def make_all(folder: Path, tag: str | None = None) -> list[Path]:
    folder = Path(folder)
    made = []
    for f in sorted(folder.glob("scaling_*.json")):
        t = f.stem[len("scaling_"):]
        if tag and t != tag:
            continue
        data = json.loads(f.read_text())
        sp = folder / f"speed_{t}.json"
        speed = json.loads(sp.read_text()) if sp.is_file() else None
        made.append(scaling_chart(data, speed, folder / f"scaling_{t}.png"))
    for f in sorted(folder.glob("accuracy_*.json")):
        t = f.stem[len("accuracy_"):]
        if tag and t != tag:
            continue
        data = json.loads(f.read_text())
        made.append(speed_accuracy_chart(data, folder / f"speed_accuracy_{t}.png"))
        made.append(accuracy_chart(data, folder / f"accuracy_{t}.png"))
    for f in sorted(folder.glob("frame_split_*.json")):
        t = f.stem[len("frame_split_"):]
        if tag and not t.endswith(tag):
            continue
        made.append(frame_split_chart(json.loads(f.read_text()), folder / f"frame_split_{t}.png"))
    return made
