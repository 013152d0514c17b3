"""Stability stress suite: sweep each axis until the solver breaks, per method variant.

    python -m bench stability --device cpu|cuda [--quick] [--out bench/results]
    (or: python -c "from bench.stability import main; main(['--quick'])")

Method variants (solver.method x solver.substeps x solver.guards):
  PBD-like      Gauss-Seidel with every compliance 0 (structural, bending, volume): XPBD's
                infinitely stiff limit, i.e. PBD whose effective stiffness is set by the iteration
                count and step. The solver has no separate PBD-k (stiffness per iteration) mode.
  XPBD-Jacobi   solver.method "jacobi" (over-relaxed 1.5, scaled by 1/max degree), default compliances
  XPBD-GS       solver.method "gauss_seidel" (graph-coloured on CUDA; on the CPU the same sweep runs
                serially in colour order, which gives the coloured result), default compliances
  each with substeps 1 or 4 and guards off or on. In the time step x compliance map the compliance
  axis is shell.structural_compliance only (bending stays 1e-2 m/N), so its 0 column is the PBD limit
  of the edge springs.

Axes: time step x structural compliance (the map), iterations, inflation rate (to over-inflation),
instantaneous release from high pressure (bernoulli vs isentropic), deflation from a large volume
back to slack, a forced collapse towards zero volume, sliver triangles (tangentially jittered
icosphere, dog_940), a 1e4 vertex mass ratio, the outlet on a sharp tip (star_640), a
high-resolution mesh with few iterations, a free-spinning closed balloon (momentum drift) and a long
inflate/release cycle run (drift, extrapolated to one hour in --quick).

Per run: finite or not, energy (max deformation kinetic energy over the energy the run put in),
max constraint error (the solver's spring residual and the host-measured edge strain), volume error,
inverted faces (the (centroid, face) tetrahedron changed sign against the rest mesh), momentum drift
(CoM velocity and angular momentum while nothing external acts) and guard rejections.

Status of a run:
  stable    finite, within tolerance, guards (if on) never rejected a frame
  saved     as stable, but the guards rejected and re-substepped at least one frame
  degraded  finite and bounded but out of tolerance: final edge strain > 10 %, final volume
            error > 5 % or inverted faces at the end
  failed    non-finite numbers, DivergenceError (guards gave up), non-positive volume, edge
            strain > 50 % (the guards' own rejection threshold) or > 5 % of faces inverted at any
            sample, or deformation kinetic energy above the energy put in (a blow-up); "transient"
            when the run looked right again by its end (a visibly broken frame still counts)
  Momentum drift is reported beside the status (drift_v, drift_L, drift_ok at 5 %): it is a
  conservation error, not a loss of stability.

Runs go to 2 worker processes on the CPU (Warp's CPU kernels are single-threaded), longest first.
A guards-off run whose guards-on twin never rejected a frame is the same trajectory bit for bit
(the guards only act by rejecting), so it is copied from the twin (row key derived_from) instead
of rerun. STAB_PROGRESS=<file> appends each row as a JSON line while the suite runs.
Energy: the blow-up test compares the largest deformation kinetic energy with a generous upper
bound of the energy put in (pV of the gas, pressure work, thrust and gravity power); it is a last
line of defence: in practice strain and inversion flag a failing run first.

Outputs (in --out): stability_<tag>.csv (one row per run), stability_<tag>.json (meta, rows,
summary, drift series), stability_map_<tag>.png, stability_axes_<tag>.png,
stability_drift_<tag>.png; <tag> is bench.common's device tag (cpu, cuda-<gpu>).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

from solver.config import PBD_LIMIT

from .common import REPO, RESULTS, log, meta_line, metadata, still_air, write_csv, write_json

# ---- tolerances (see the module docstring) ------------------------------------------------------
TOL_STRAIN = 0.10  # final max edge strain above this: degraded
TOL_VOLUME = 0.05  # final |V - V0| / V0 above this: degraded
TOL_DRIFT = 0.05  # relative CoM-velocity / angular-momentum drift: reported (drift_ok), not in the status
FAIL_STRAIN = 0.50  # any sampled edge strain above this: failed (twice solver.max_spring_residual)
FAIL_INVERTED = 0.05  # share of faces inverted at any sample above this: failed
FAIL_ENERGY = 1.0  # deformation KE above the energy put in: failed

SIZE = 0.28  # m, default balloon size
HELIUM_C0 = math.sqrt(5.0 / 3.0 * 8.314462618 * 293.15 / 0.0040026)  # m/s, speed of sound in the gas

STATUS_COLOURS = {"stable": "#2ca02c", "saved": "#ff7f0e", "degraded": "#f2d43d", "failed": "#d62728",
                  "skipped": "#bbbbbb"}
STATUS_RANK = {"stable": 0, "saved": 1, "degraded": 2, "failed": 3, "skipped": -1}


# ---- variants -----------------------------------------------------------------------------------
def all_variants() -> list[dict]:
    out = []
    for kind in ("pbd", "jacobi", "gauss_seidel"):
        for sub in (1, 4):
            for guards in (False, True):
                out.append(variant(kind, sub, guards))
    return out


def map_variants() -> list[dict]:
    """The map's compliance axis holds the PBD limit (0), so its panels are the two XPBD methods."""
    return [variant(k, s, g) for k in ("jacobi", "gauss_seidel") for s in (1, 4) for g in (False, True)]


def variant(kind: str, substeps: int, guards: bool) -> dict:
    label = {"pbd": "PBD-like", "jacobi": "XPBD-Jacobi", "gauss_seidel": "XPBD-GS"}[kind]
    return {"kind": kind, "method": "jacobi" if kind == "jacobi" else "gauss_seidel", "substeps": substeps,
            "guards": guards, "name": f"{label} s{substeps} g{'on' if guards else 'off'}"}


DEFAULT_VARIANT = "XPBD-GS s4 gon"  # the SimConfig defaults: gauss_seidel, substeps 4, guards on


def variant_cfg(cfg: dict, v: dict) -> dict:
    cfg = _deep(cfg)
    cfg.setdefault("solver", {}).update({"method": v["method"], "substeps": v["substeps"], "guards": v["guards"]})
    if v["kind"] == "pbd":
        cfg.setdefault("shell", {}).update(PBD_LIMIT)
    return cfg


def _deep(d: dict) -> dict:
    return {k: (_deep(v) if isinstance(v, dict) else (list(v) if isinstance(v, list) else v)) for k, v in d.items()}


def base_cfg(device: str, mesh: str = "icosphere:3", dt: float = 1 / 60, still: bool = True, **sections) -> dict:
    cfg = {"mesh": {"path": mesh, "size": SIZE}, "solver": {"device": device, "dt": dt}}
    if still:
        cfg["forces"] = still_air()
    for name, values in sections.items():
        cfg.setdefault(name, {}).update(values)
    return cfg


# ---- scenes -------------------------------------------------------------------------------------
# A scene: duration T (s), phases [(t_start, {commands})], optional initial rigid motion and noise.
STRESS_T = 0.5


def stress_scene(T: float = STRESS_T) -> dict:
    """The map's stress scene (still air): a slack balloon moving at 0.5 m/s and spinning at 4 rad/s
    with 0.3 m/s of random deformation velocity; first half inflated at 2 mol/s (volume x2, outlet
    closed: CoM velocity and angular momentum must not drift), second half released through a
    36 mm hole (1e-3 m^2, the jet along the surface normal): the excess gas leaves in ~60 ms with
    ~6 N of thrust on a ~7 g balloon and the shell snaps back to slack."""
    return {"name": "stress", "T": T, "phases": [(0.0, {"inflate": 2.0 * STRESS_T / T}),
                                                 (0.5 * T, {"inflate": 0.0, "open": 1.0})],
            "motion": [(0.5, 0.0, 0.0), (0.0, 0.0, 4.0)], "noise": 0.3, "drift_until": 0.5 * T}


STRESS_SECTIONS = {"outlet": {"area": 1.0e-3}}
# The secondary stress-scene axes (iterations, slivers, mass ratio, resolution) spread the outlet's
# reaction uniformly over the shell: with the default geodesic spread, the 36 mm jet's ~6 N kick on
# the few grams around the outlet already breaks every unguarded variant at dt 1/60 (the
# "reaction" axis shows it), which would hide what the axis itself does.
UNIFORM_SECTIONS = {"outlet": {"area": 1.0e-3}, "forces": still_air(reaction_distribution="uniform")}


# ---- one run (in a worker process) --------------------------------------------------------------
def run_case(case: dict) -> dict:
    """Build the sim, run the scene, return the metrics row (never raises)."""
    t0 = time.perf_counter()
    row = {k: case[k] for k in ("id", "axis", "x", "xval", "variant", "map_dt", "map_compliance", "mass_ratio", "judge")
           if k in case}
    row["scene"] = case["scene"]["name"]
    row.update({k: case.get(k) for k in ("method", "substeps", "guards", "iterations", "dt", "compliance",
                                         "mesh", "flow_model")})
    try:
        row.update(_run(case))
    except Exception as exc:  # a crash is a result too: report it, keep the suite going
        row.update({"finite": False, "error": f"{type(exc).__name__}: {exc}".splitlines()[0][:300],
                    "traceback": traceback.format_exc()[-1500:]})
    row["wall_s"] = time.perf_counter() - t0
    row["status"], row["reason"] = classify(row)
    if row.get("drift_v") is not None:
        row["drift_ok"] = bool(_f(row.get("drift_v")) <= TOL_DRIFT and _f(row.get("drift_L")) <= TOL_DRIFT)
    return row


def _build(case: dict):
    import warp as wp

    wp.config.quiet = True
    import solver
    from solver import SimConfig, ShellMesh
    from .common import load_mesh_cached

    cfg_d = _deep(case["cfg"])
    mod = case.get("mesh_mod") or {}
    base = load_mesh_cached(cfg_d["mesh"]["path"], cfg_d["mesh"].get("size", SIZE))
    mesh = base
    info = {}
    if mod.get("jitter"):
        v, info = jitter_sphere(base.vertices, base.faces, mod["jitter"], mod.get("seed", 1))
        mesh = ShellMesh(v, base.faces.copy(), f"{base.source}+jitter{mod['jitter']}")
    if mod.get("outlet") == "tip":
        cfg_d.setdefault("outlet", {})["vertex"] = int(np.argmax(np.linalg.norm(
            mesh.vertices - mesh.vertices.mean(0), axis=1)))
    info.update(mesh_quality(mesh.vertices, mesh.faces))
    cfg = SimConfig.from_dict(cfg_d)
    factory = getattr(solver, "make_simulator", None) or solver.BalloonSim
    sim = factory(cfg, mesh)
    ratio = case.get("mass_ratio")
    if ratio and ratio != 1.0:
        # Heavy and light vertices mixed at random (worst for the projections: neighbours differ
        # by the full ratio), total kept at shell.mass. d_mass / d_inv_mass are plain per-vertex
        # Warp arrays read by the force and projection kernels; mass_rest is the host copy that
        # reset() (CoM, inertia) and inertia_now() use, so all three are set and the sim reset.
        rng = np.random.default_rng(7)
        heavy = rng.random(sim.n_vertices) < 0.5
        m = sim.mass_rest * np.where(heavy, ratio, 1.0)
        m *= cfg.shell.mass / m.sum()
        sim.mass_rest = m
        sim.d_mass.assign(m.astype(np.float32))
        sim.d_inv_mass.assign((1.0 / m).astype(np.float32))
        sim.reset()
        info["mass_ratio_actual"] = float(m.max() / m.min())
    return sim, info


def _run(case: dict) -> dict:
    from solver import DivergenceError

    sim, info = _build(case)
    scene = case["scene"]
    dt = sim.cfg.solver.dt
    frames = max(1, int(round(scene["T"] / dt)))
    probe = Probe(sim)
    out = dict(info)
    out.update({"n_vertices": sim.n_vertices, "frames_planned": frames})
    if scene.get("motion"):
        lin, ang = scene["motion"]
        sim.set_motion(lin, ang)
        if scene.get("noise"):
            add_noise(sim, scene["noise"], seed=3)
    phases = sorted(scene.get("phases", []), key=lambda p: p[0])
    phase_frame = [int(round(t / dt)) for t, _ in phases]
    drift_frame = int(round(scene["drift_until"] / dt)) if scene.get("drift_until") else None
    sample_every = max(1, frames // int(case.get("samples", 200)))
    probe.sample(sim, 0.0)
    v0, L0, Ls0 = probe.last["v_com"], probe.last["L"], probe.last["L_state"]
    if scene.get("name") == "release":
        out.update(jet_start(sim.cfg))
    wall_limit = case.get("wall_limit", 120.0)
    t_start = time.perf_counter()
    max_sub = sim.substeps_used
    cycles = scene.get("cycles")
    if cycles:
        out["cycles"] = []
        cycle_frames = int(round((cycles["inflate"] + cycles["hold"] + cycles["release"] + cycles["settle"]) / dt))
    error = ""
    done = 0
    for f in range(frames):
        for k, pf in enumerate(phase_frame):
            if pf == f:
                apply_commands(sim, phases[k][1])
        if cycles:
            cycle_commands(sim, f * dt, cycles)
        if scene.get("collapse"):
            share = min(f * dt / scene["ramp"], 1.0)
            force_rest_volume(sim, (1.0 - (1.0 - scene["collapse"]) * share) * sim.rest_volume0)
        if drift_frame is not None and f == drift_frame:
            probe.sample(sim, f * dt)
            if probe.last.get("finite"):
                out["drift_v"] = rel(probe.last["v_com"] - v0, v0)
                out["drift_L"] = rel(probe.last["L"] - L0, L0)
                out["drift_L_state"] = rel(probe.last["L_state"] - Ls0, Ls0)
        try:
            sim.step()
        except DivergenceError as exc:
            error = f"DivergenceError: {str(exc)[:240]}"
            break
        done = f + 1
        max_sub = max(max_sub, sim.substeps_used)
        cycle_end = bool(cycles) and done % cycle_frames == 0
        if done % sample_every == 0 or done == frames or cycle_end:
            probe.sample(sim, done * dt)
            if not probe.last.get("finite") or probe.destroyed():
                break
            if cycle_end:
                out["cycles"].append(probe.cycle_point(sim, done * dt, done // cycle_frames))
        if time.perf_counter() - t_start > wall_limit:
            error = f"wall limit {wall_limit:.0f} s reached"
            break
    if drift_frame is not None and drift_frame >= frames and done == frames and probe.last.get("finite"):
        out["drift_v"] = rel(probe.last["v_com"] - v0, v0)  # (the last sample is at the end)
        out["drift_L"] = rel(probe.last["L"] - L0, L0)
        out["drift_L_state"] = rel(probe.last["L_state"] - Ls0, Ls0)
    out.update(probe.summary())
    out.update({"frames_done": done, "t_sim": done * dt, "error": error, "rejections": sim.rejections,
                "max_substeps_used": max_sub, "last_rejection": sim.last_rejection[:200]})
    if scene.get("series"):
        out["series"] = probe.series
    return out


def jet_start(cfg) -> dict:
    """Jet speed and Mach number at the start of a release (the first frame's peak, which the
    frame-end samples miss). Bernoulli: sqrt(2 dP / rho), Mach against the gas's speed of sound
    (the model assumes incompressible flow); isentropic: exit speed and exit Mach (1 when choked)."""
    from solver.config import GASES, R_GAS

    g = GASES[cfg.gas.species]
    p_amb = cfg.gas.ambient_pressure
    p0 = p_amb + cfg.gas.initial_excess_pressure
    t0 = cfg.gas.temperature
    rho = p0 * g.molar_mass / (R_GAS * t0)
    c0 = math.sqrt(g.gamma * R_GAS * t0 / g.molar_mass)
    if cfg.outlet.flow_model == "bernoulli":
        v = math.sqrt(2.0 * (p0 - p_amb) / rho)
        return {"jet_speed_start": v, "jet_mach_start": v / c0, "jet_choked": False}
    gm = g.gamma
    crit = (2.0 / (gm + 1.0)) ** (gm / (gm - 1.0))
    ratio = max(p_amb / p0, crit)
    v = math.sqrt(2.0 * gm / (gm - 1.0) * p0 / rho * (1.0 - ratio ** ((gm - 1.0) / gm)))
    c_e = c0 * math.sqrt(ratio ** ((gm - 1.0) / gm))
    return {"jet_speed_start": v, "jet_mach_start": v / c_e, "jet_choked": bool(p_amb / p0 < crit)}


def rel(d, ref) -> float:
    n = float(np.linalg.norm(ref))
    return float(np.linalg.norm(d)) / n if n > 0 else float(np.linalg.norm(d))


def apply_commands(sim, cmd: dict) -> None:
    if "inflate" in cmd:
        sim.inflate(cmd["inflate"])
    if "open" in cmd:
        sim.open_outlet(cmd["open"])


def cycle_commands(sim, t: float, cyc: dict) -> None:
    """Long run: inflate, hold, release, settle, repeated; commands only at phase boundaries."""
    period = cyc["inflate"] + cyc["hold"] + cyc["release"] + cyc["settle"]
    tc = t % period
    if tc < cyc["inflate"]:
        want = (cyc["rate"], 0.0)
    elif tc < cyc["inflate"] + cyc["hold"]:
        want = (0.0, 0.0)
    elif tc < cyc["inflate"] + cyc["hold"] + cyc["release"]:
        want = (0.0, 1.0)
    else:
        want = (0.0, 0.0)
    if getattr(sim, "_stab_cmd", None) != want:
        sim.inflate(want[0])
        sim.open_outlet(want[1])
        sim._stab_cmd = want


def force_rest_volume(sim, volume: float) -> None:
    """Synthetic collapse: the gas model never lets V0 fall below the slack shell's volume, so the
    target is written into the Body directly (needs gas.rest_volume_follows_gas off)."""
    import warp as wp
    from solver.sim import _body_from_numpy
    from solver.types import Body

    b = _body_from_numpy(sim.body.numpy()[0])
    b.rest_volume = float(volume)
    wp.copy(sim.body, wp.array([b], dtype=Body, device="cpu"))


def add_noise(sim, amplitude: float, seed: int) -> None:
    """Random deformation velocity (rms `amplitude` m/s) with no net linear or angular momentum."""
    rng = np.random.default_rng(seed)
    x = sim.vertices()
    m = sim.mass_rest
    n = rng.normal(size=x.shape)
    n -= (m[:, None] * n).sum(0) / m.sum()
    c = (m[:, None] * x).sum(0) / m.sum()
    r = x - c
    L = (m[:, None] * np.cross(r, n)).sum(0)
    inertia = np.einsum("i,ij->", m, r * r) * np.eye(3) - np.einsum("i,ij,ik->jk", m, r, r)
    n -= np.cross(np.linalg.solve(inertia, L), r)
    n *= amplitude / math.sqrt((n * n).sum(1).mean())
    sim.v.assign((sim.v.numpy().astype(np.float64) + n).astype(np.float32))


# ---- meshes -------------------------------------------------------------------------------------
def jitter_sphere(v: np.ndarray, f: np.ndarray, amount: float, seed: int):
    """Move every vertex of a sphere mesh tangentially by up to `amount` x the mean edge length
    (uniform), back onto the sphere: uneven triangles and slivers, same topology."""
    rng = np.random.default_rng(seed)
    c = v.mean(0)
    r = v - c
    radius = np.linalg.norm(r, axis=1, keepdims=True)
    nrm = r / radius
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    mean_edge = float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())
    d = rng.normal(size=v.shape)
    d -= (d * nrm).sum(1, keepdims=True) * nrm
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d *= amount * mean_edge * rng.random((len(v), 1))
    p = r + d
    p = c + p / np.linalg.norm(p, axis=1, keepdims=True) * radius
    flipped = int((tet_volumes(p, f, c) <= 0).sum())
    return p, {"jitter_flipped_faces": flipped}


def mesh_quality(v: np.ndarray, f: np.ndarray) -> dict:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    la, lb, lc = np.linalg.norm(b - c, axis=1), np.linalg.norm(c - a, axis=1), np.linalg.norm(a - b, axis=1)
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    def ang(opp, s1, s2):
        return np.degrees(np.arccos(np.clip((s1 ** 2 + s2 ** 2 - opp ** 2) / (2 * s1 * s2), -1, 1)))

    angles = np.stack([ang(la, lb, lc), ang(lb, lc, la), ang(lc, la, lb)], 1)
    longest = np.maximum(np.maximum(la, lb), lc)
    aspect = longest ** 2 / (2.0 * area + 1e-300)  # longest edge / its altitude
    return {"min_angle_deg": float(angles.min()), "max_aspect": float(aspect.max()),
            "edge_ratio": float(np.concatenate([la, lb, lc]).max() / np.concatenate([la, lb, lc]).min())}


def tet_volumes(x: np.ndarray, f: np.ndarray, c: np.ndarray) -> np.ndarray:
    a, b, d = x[f[:, 0]] - c, x[f[:, 1]] - c, x[f[:, 2]] - c
    return np.einsum("ij,ij->i", a, np.cross(b, d)) / 6.0


# ---- measurements -------------------------------------------------------------------------------
class Probe:
    def __init__(self, sim):
        self.faces = np.asarray(sim.mesh.faces)
        x0 = np.asarray(sim.mesh.vertices, dtype=np.float64)
        self.rest_sign = np.sign(tet_volumes(x0, self.faces, x0.mean(0)))
        ns = sim.topology.n_structural
        self.edges = sim.topology.springs[:ns].astype(np.int64)
        self.rest = sim.d_rest_length.numpy()[:ns].astype(np.float64)
        self.n_faces = len(self.faces)
        self.x_rest = x0 - x0.mean(0)
        self.last: dict = {}
        self.series: list[dict] = []
        self.worst = {"strain": 0.0, "residual": 0.0, "volume_err": 0.0, "inverted": 0, "ke_def": 0.0,
                      "jet_speed": 0.0, "excess_pressure": 0.0, "volume": 0.0, "volume_min": math.inf,
                      "thrust": 0.0}
        self.ke_def0 = None
        self.energy_in = 0.0
        self.prev = None
        self.first_bad = ""
        self.nonfinite = False

    def sample(self, sim, t: float) -> None:
        b = sim.body.numpy()[0]
        x = sim.x.numpy()
        vraw = sim.v.numpy()
        scalars = [float(b["volume"]), float(b["pressure"]), float(b["moles"])]
        if not (np.isfinite(x).all() and np.isfinite(vraw).all() and all(map(math.isfinite, scalars))):
            self.nonfinite = True
            self.first_bad = self.first_bad or f"non-finite at t={t:.4g} s"
            self.last = {"finite": False}
            return
        st = sim.state()  # (as a user would call it: refreshes the geodesics when the size changes)
        x = x.astype(np.float64)
        mscale = float(b["mass_scale"])
        m = sim.mass_rest * mscale
        M = m.sum()
        v = vraw.astype(np.float64)
        vc = (m[:, None] * v).sum(0) / M
        ke_def = 0.5 * float((m * ((v - vc) ** 2).sum(1)).sum())
        L_state = np.asarray(st.angular_momentum, dtype=np.float64)
        omega = np.asarray(st.angular_velocity, dtype=np.float64)
        com_local = np.asarray(b["com"], dtype=np.float64)
        r = x.astype(np.float64) - com_local
        # angular momentum of the motion itself (vertex velocities plus the rigid spin), not the
        # solver's stored L: a drift here is spin the simulated shell really gained or lost
        L = (m[:, None] * np.cross(r, v - vc + np.cross(omega, r))).sum(0)
        ke_rigid = 0.5 * M * float(vc @ vc) + 0.5 * float(omega @ L_state)
        lengths = np.linalg.norm(x[self.edges[:, 0]] - x[self.edges[:, 1]], axis=1)
        strain = np.abs(lengths / (self.rest * float(b["rest_scale"])) - 1.0)
        c = (m[:, None] * x).sum(0) / M
        inverted = int((np.sign(tet_volumes(x, self.faces, c)) != self.rest_sign).sum())
        dp = st.pressure - sim.cfg.gas.ambient_pressure
        g = np.asarray(sim.cfg.forces.gravity, dtype=np.float64)
        cur = {"finite": True, "t": t, "v_com": np.asarray(st.linear_velocity, dtype=np.float64), "L": L,
               "L_state": L_state,
               "ke_def": ke_def, "ke_rigid": ke_rigid, "strain_max": float(strain.max()),
               "strain_mean": float(strain.mean()), "residual": float(st.spring_residual),
               "volume_err": float(st.volume_residual), "volume": st.volume, "rest_volume": st.rest_volume,
               "inverted": inverted, "excess_pressure": dp, "jet_speed": st.jet_speed, "moles": st.moles,
               "thrust": float(np.linalg.norm(st.thrust)), "mass": M, "com": np.asarray(st.com),
               "speed": float(np.linalg.norm(st.linear_velocity)), "omega": float(np.linalg.norm(st.angular_velocity))}
        if self.ke_def0 is None:
            self.ke_def0 = ke_def + ke_rigid
        if self.prev is not None:
            # Energy put in between samples (upper bounds): gas pressure work on the shell,
            # thrust and gravity/buoyancy power on the CoM, and the pV energy the gas holds.
            h = t - self.prev["t"]
            dv = abs(cur["volume"] - self.prev["volume"])
            self.energy_in += max(0.5 * (dp + self.prev["excess_pressure"]), 0.0) * dv
            f_grav = float(np.linalg.norm(g)) * M
            self.energy_in += h * (max(cur["thrust"], self.prev["thrust"]) + f_grav) * max(cur["speed"], self.prev["speed"])
        self.prev = cur
        w = self.worst
        w["strain"] = max(w["strain"], cur["strain_max"])
        w["residual"] = max(w["residual"], cur["residual"])
        w["volume_err"] = max(w["volume_err"], cur["volume_err"])
        w["inverted"] = max(w["inverted"], inverted)
        w["ke_def"] = max(w["ke_def"], ke_def)
        w["jet_speed"] = max(w["jet_speed"], cur["jet_speed"])
        w["excess_pressure"] = max(w["excess_pressure"], dp)
        w["volume"] = max(w["volume"], cur["volume"])
        w["volume_min"] = min(w["volume_min"], cur["volume"])
        w["thrust"] = max(w["thrust"], cur["thrust"])
        if cur["volume"] <= 0 and not self.first_bad:
            self.first_bad = f"volume {cur['volume']:.3g} at t={t:.4g} s"
        if cur["strain_max"] > FAIL_STRAIN and not self.first_bad:
            self.first_bad = f"edge strain {cur['strain_max']:.3g} at t={t:.4g} s"
        if inverted > FAIL_INVERTED * self.n_faces and not self.first_bad:
            self.first_bad = f"{inverted} faces inverted at t={t:.4g} s"
        self.last = cur
        self.series.append({k: cur[k] for k in ("t", "ke_def", "strain_max", "volume_err", "inverted", "volume",
                                                  "excess_pressure", "speed", "omega")}
                           | {"L": float(np.linalg.norm(L)), "v": cur["v_com"].tolist()})

    def destroyed(self) -> bool:
        """Stop a run early once it is beyond saving (saves time; the verdict is already failed)."""
        c = self.last
        return (not c.get("finite")) or c["strain_max"] > 20.0 or c["volume"] <= 0 or \
            c["inverted"] > 0.5 * self.n_faces

    def energy_ratio(self) -> float:
        ref = (self.ke_def0 or 0.0) + self.energy_in + max(self.worst["excess_pressure"], 0.0) * self.worst["volume"]
        return self.worst["ke_def"] / max(ref, 1e-4)

    def cycle_point(self, sim, t: float, k: int) -> dict:
        """At the end of each long-run cycle (balloon slack again): the drift metrics."""
        c = self.last
        x = sim.x.numpy().astype(np.float64)
        x -= x.mean(0)
        # shape error after the best rotation (Kabsch) onto the rest mesh, relative to its radius
        u, _, vt = np.linalg.svd(x.T @ self.x_rest)
        rot = u @ vt
        if np.linalg.det(rot) < 0:
            u[:, -1] *= -1
            rot = u @ vt
        shape = float(np.sqrt(((x @ rot - self.x_rest) ** 2).sum(1).mean()) /
                      np.sqrt((self.x_rest ** 2).sum(1).mean()))
        return {"cycle": k, "t": t, "volume_ratio": c["volume"] / sim.rest_volume0,
                "moles_ratio": c["moles"] / self.moles0(sim), "shape_rms": shape, "strain_max": c["strain_max"],
                "strain_mean": c["strain_mean"], "volume_err": c["volume_err"], "inverted": c["inverted"],
                "ke_def": c["ke_def"], "speed": c["speed"], "omega": c["omega"]}

    @staticmethod
    def moles0(sim) -> float:
        g = sim.cfg.gas
        return (g.ambient_pressure + g.initial_excess_pressure) * sim.rest_volume0 / (8.314462618 * g.temperature)

    def summary(self) -> dict:
        w = self.worst
        c = self.last if self.last.get("finite") else {}
        return {
            "finite": not self.nonfinite, "first_bad": self.first_bad,
            "energy_ratio": self.energy_ratio(), "ke_def_max": w["ke_def"], "energy_in": self.energy_in,
            "strain_max_run": w["strain"], "residual_max_run": w["residual"], "volume_err_max_run": w["volume_err"],
            "inverted_max_run": w["inverted"], "n_faces": self.n_faces,
            "strain_final": c.get("strain_max", math.nan), "strain_mean_final": c.get("strain_mean", math.nan),
            "residual_final": c.get("residual", math.nan), "volume_err_final": c.get("volume_err", math.nan),
            "inverted_final": c.get("inverted", -1), "volume_final": c.get("volume", math.nan),
            "volume_max": w["volume"], "volume_min": w["volume_min"], "excess_pressure_max": w["excess_pressure"],
            "jet_speed_max": w["jet_speed"], "jet_mach_c0": w["jet_speed"] / HELIUM_C0, "thrust_max": w["thrust"],
            "speed_final": c.get("speed", math.nan), "omega_final": c.get("omega", math.nan),
        }


def classify(row: dict) -> tuple[str, str]:
    if row.get("skipped"):
        return "skipped", row.get("skipped")
    err = row.get("error") or ""
    if err.startswith("DivergenceError"):
        return "failed", "guards gave up (DivergenceError)"
    if err and not err.startswith("wall limit"):
        return "failed", err[:120]
    if not row.get("finite", False):
        return "failed", row.get("first_bad") or "non-finite"
    if row.get("first_bad") and row.get("judge") == "finite":
        # (forced collapse: folding is what a crushed shell without self-collision must do)
        return "degraded", row["first_bad"].split(" at t=")[0] + " (folds; judged on finiteness)"
    if row.get("first_bad"):
        # a frame was broken; say whether the run looked right again by its end
        ok_end = (_f(row.get("strain_final")) <= TOL_STRAIN and _f(row.get("volume_err_final")) <= TOL_VOLUME
                  and (row.get("inverted_final") or 0) == 0 and row.get("frames_done") == row.get("frames_planned"))
        row["recovered"] = bool(ok_end)
        return "failed", row["first_bad"] + ("; transient, recovered by the end" if ok_end else "")
    if _f(row.get("energy_ratio")) > FAIL_ENERGY:
        return "failed", f"energy blow-up (deformation KE {row['energy_ratio']:.3g} x energy put in)"
    if err.startswith("wall limit"):
        return "skipped", err
    why = []
    if _f(row.get("strain_final")) > TOL_STRAIN:
        why.append(f"edge strain {row['strain_final']:.2g}")
    if _f(row.get("volume_err_final")) > TOL_VOLUME:
        why.append(f"volume error {row['volume_err_final']:.2g}")
    if (row.get("inverted_final") or 0) > 0:
        why.append(f"{row['inverted_final']} inverted faces")
    if why:
        return "degraded", ", ".join(why)
    if (row.get("rejections") or 0) > 0:
        return "saved", f"{row['rejections']} frames re-substepped (up to {row.get('max_substeps_used')})"
    return "stable", ""


def _f(v) -> float:
    try:
        f = float(v)
        return f if math.isfinite(f) else -math.inf
    except (TypeError, ValueError):
        return -math.inf


# ---- the suite ----------------------------------------------------------------------------------
def fmt_dt(dt: float) -> str:
    return f"1/{round(1 / dt)}"


def build_cases(device: str, quick: bool) -> list[dict]:
    cases: list[dict] = []

    def add(axis, x, xval, v, cfg, scene, **extra):
        c = variant_cfg(cfg, v) if v else _deep(cfg)
        s = c["solver"]
        case = {"id": len(cases), "axis": axis, "x": x, "xval": xval, "variant": v["name"] if v else "default",
                "cfg": c, "scene": scene, "method": s.get("method", "gauss_seidel"),
                "substeps": s.get("substeps", 4), "guards": s.get("guards", True),
                "iterations": s.get("iterations", 10), "dt": s.get("dt", 1 / 60),
                "compliance": c.get("shell", {}).get("structural_compliance", 1e-4),
                "mesh": c["mesh"]["path"], "flow_model": c.get("outlet", {}).get("flow_model", "isentropic"),
                "wall_limit": 90.0 if quick else 900.0}
        case.update(extra)
        cases.append(case)

    variants = all_variants()
    stress = stress_scene()

    # 1. time step x structural compliance, per method variant
    dts = [1 / 2000, 1 / 480, 1 / 120, 1 / 60, 1 / 30, 1 / 15] if quick else \
        [1 / 2000, 1 / 1000, 1 / 480, 1 / 240, 1 / 120, 1 / 60, 1 / 30, 1 / 20, 1 / 15]
    comps = [0.0, 1e-4, 1e-2, 1e-1] if quick else [0.0, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 3e-2, 1e-1, 1.0, 10.0]
    for v in map_variants():
        for dt in dts:
            for a in comps:
                cfg = base_cfg(device, dt=dt, shell={"structural_compliance": a}, **STRESS_SECTIONS)
                add("map", f"{fmt_dt(dt)}|{a:g}", dt, v, cfg, stress, map_dt=dt, map_compliance=a)

    # 2. iterations
    its = [1, 2, 3, 5, 10, 20, 50] if quick else [1, 2, 3, 4, 5, 7, 10, 15, 20, 30, 50]
    its_big = [1, 2, 5, 10, 50] if quick else its
    for v in variants:
        for it in its:
            cfg = base_cfg(device, solver={"iterations": it}, **UNIFORM_SECTIONS)
            add("iterations", f"{it} @1/60", it, v, cfg, stress)
        for it in its_big:  # the same at the largest step
            cfg = base_cfg(device, dt=1 / 15, solver={"iterations": it}, **UNIFORM_SECTIONS)
            add("iterations", f"{it} @1/15", 1000 + it, v, cfg, stress)

    # 2b. the outlet reaction's spread (geodesic = default, uniform) in the stress scene
    for v in variants:
        for dt in (1 / 60, 1 / 15):
            for mode in ("geodesic", "uniform"):
                cfg = base_cfg(device, dt=dt, outlet={"area": 1.0e-3}, forces=still_air(reaction_distribution=mode))
                add("reaction", f"{mode[:3]} {fmt_dt(dt)}", (0 if mode == "geodesic" else 1) + 10 * round(1 / dt) / 60,
                    v, cfg, stress)

    # 3. inflation rate (1 s of inflow with no stop: up to over-inflation; nothing bursts in the model)
    rates = [0.3, 1, 3, 10, 30, 100] if quick else [0.1, 0.3, 1, 3, 10, 20, 30, 50, 100]
    for v in variants:
        for r in rates:
            add("inflation", f"{r:g}", r, v, base_cfg(device),
                {"name": "inflate", "T": 1.0, "phases": [(0.0, {"inflate": float(r)})]})

    # 4. instantaneous full release from high pressure through 16 mm (2e-4 m^2), both flow models
    pressures = [1e4, 3e4, 1e5, 2e5] if quick else [1e4, 2e4, 5e4, 1e5, 1.5e5, 2e5]
    for flow in ("bernoulli", "isentropic"):
        for v in variants:
            for dp in pressures:
                cfg = base_cfg(device, gas={"initial_excess_pressure": dp, "excess_pressure": dp},
                               outlet={"area": 2e-4, "flow_model": flow})
                add(f"release_{flow}", f"{dp / 1e3:g}k", dp, v, cfg,
                    {"name": "release", "T": 0.5, "phases": [(0.0, {"open": 1.0})]})

    # 5. deflation: inflate to k x the slack volume in 0.5 s, full release through 2e-4 k m^2
    ks = [2, 8, 27] if quick else [2, 4, 8, 16, 27]
    rt = 8.314462618 * 293.15
    v_mesh = 4 / 3 * math.pi * (SIZE / 2) ** 3 * 0.99  # icosphere:3 volume, near enough for the rate
    n0 = 101325.0 * v_mesh / rt
    for v in variants:
        for k in ks:
            rate = ((101325.0 + 3000.0) * k * v_mesh / rt - n0) / 0.5
            add("deflate", f"x{k}", k, v, base_cfg(device, outlet={"area": 2e-4 * k}),
                {"name": "deflate", "T": 1.5, "phases": [(0.0, {"inflate": rate}), (0.5, {"inflate": 0.0, "open": 1.0})]})

    # 6. forced collapse towards zero volume (synthetic: V0 written into the body)
    fracs = [0.5, 0.1, 0.01]
    for v in variants:
        for fr in fracs:
            cfg = base_cfg(device, gas={"rest_volume_follows_gas": False}, shell={"rest_shape_follows_gas": False})
            add("collapse", f"{fr:g}V", fr, v, cfg, {"name": "collapse", "T": 1.0, "collapse": fr, "ramp": 0.8},
                judge="finite")

    # 7. sliver / uneven triangles
    jit = [0.0, 0.25, 0.4, 0.49] if quick else [0.0, 0.15, 0.25, 0.35, 0.4, 0.45, 0.49]
    for v in variants:
        for j in jit:
            add("sliver", f"jit{j:g}", j, v, base_cfg(device, **UNIFORM_SECTIONS), stress,
                mesh_mod={"jitter": j, "seed": 11} if j else None)
        add("sliver", "dog_940", 1.0, v, base_cfg(device, mesh=str(REPO / "meshes" / "dog_940.obj"), **UNIFORM_SECTIONS),
            stress)

    # 8. vertex mass ratio
    ratios = [1.0, 1e2, 1e3, 1e4] if quick else [1.0, 10.0, 1e2, 1e3, 1e4, 1e5]
    for v in variants:
        for r in ratios:
            add("mass_ratio", f"{r:g}", r, v, base_cfg(device, **UNIFORM_SECTIONS), stress, mass_ratio=r)

    # 9. outlet on a sharp tip (star_640: the vertex farthest from the centre) vs the default vertex;
    #    the default geodesic reaction (it is what concentrates the kick on the tip) and 5 mm outlet
    star = str(REPO / "meshes" / "star_640.obj")
    for v in variants:
        for where in ("low", "tip"):
            add("sharp_tip", f"stress@{where}", 0, v, base_cfg(device, mesh=star), stress,
                mesh_mod={"outlet": "tip"} if where == "tip" else None)
            cfg = base_cfg(device, mesh=star, gas={"initial_excess_pressure": 3e4, "excess_pressure": 3e4})
            add("sharp_tip", f"30k@{where}", 1, v, cfg, {"name": "release", "T": 0.5, "phases": [(0.0, {"open": 1.0})]},
                mesh_mod={"outlet": "tip"} if where == "tip" else None)

    # 10. high resolution with few iterations (substeps 4)
    #     (the default geodesic reaction and 5 mm outlet: the outlet's local kick has to travel over
    #     more edges on a finer mesh, which is what few iterations cannot do; icosphere:3 for reference)
    hi = [("icosphere:3", [1, 3, 10]), ("icosphere:5", [1, 10])] if quick else \
        [("icosphere:3", [1, 2, 3, 5, 10]), ("icosphere:5", [1, 2, 3, 5, 10, 20]), ("icosphere:6", [1, 2, 5, 10, 20])]
    for path, its_hi in hi:
        for v in [x for x in variants if x["substeps"] == 4]:
            for it in its_hi:
                cfg = base_cfg(device, mesh=path, solver={"iterations": it})
                add("hires", f"{path.split(':')[1]}:{it}", it + 100 * int(path.split(':')[1]), v, cfg,
                    stress_scene(0.25) if quick else stress, samples=30)
    # 11. free spin: closed balloon, nothing external, spinning and translating (momentum drift)
    T_free = 5.0 if quick else 300.0
    for v in [x for x in variants if not x["guards"]]:
        add("free_spin", f"{T_free:g}s", T_free, v, base_cfg(device),
            {"name": "free", "T": T_free, "motion": [(0.5, 0.0, 0.0), (0.0, 0.0, 4.0)], "noise": 0.3,
             "drift_until": T_free, "series": True}, samples=60)

    # 12. long run: inflate / hold / release / settle cycles, the default setting, default forces
    if quick:
        long_cfg = base_cfg(device, mesh="icosphere:2", dt=1 / 30, still=False)
        T_long = 300.0
    else:
        long_cfg = base_cfg(device, mesh="icosphere:3", dt=1 / 60, still=False)
        T_long = 3600.0
    cyc = {"inflate": 2.0, "hold": 1.0, "release": 5.0, "settle": 2.0, "rate": 0.3}
    add("long", f"{T_long:g}s", T_long, None, long_cfg,
        {"name": "long", "T": T_long, "cycles": cyc, "series": True}, samples=600,
        wall_limit=300.0 if quick else 3600.0 * 2)
    return cases


def estimate_cost(case: dict) -> float:
    """Rough seconds on a 2-core CPU (for ordering: longest first)."""
    s = case["cfg"]["solver"]
    dt = s.get("dt", 1 / 60)
    frames = case["scene"]["T"] / dt
    sub = s.get("substeps", 4) * (2.0 if s.get("guards", True) else 1.0)
    it = s.get("iterations", 10)
    path = case["cfg"]["mesh"]["path"]
    n = {"icosphere:2": 162, "icosphere:5": 10242, "icosphere:6": 40962}.get(path, 700)
    per_sub = 0.4e-3 + (0.1e-3 + 0.12e-3 * it) * max(n / 642, 0.3)
    return frames * sub * per_sub + 0.3


# ---- execution ----------------------------------------------------------------------------------
def _worker_init(status_dir: str):
    os.environ["STAB_STATUS_DIR"] = status_dir
    import warp as wp

    wp.config.quiet = True
    wp.init()


def _worker_run(case: dict) -> dict:
    d = os.environ.get("STAB_STATUS_DIR")
    if d:
        Path(d, f"{os.getpid()}").write_text(str(case["id"]))
    return run_case(case)


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return float(v) if math.isfinite(float(v)) else None
    if isinstance(v, (np.integer, np.bool_)):
        return v.item()
    return v


def link_twins(cases: list[dict]) -> None:
    """Guards only act when they reject a frame: with no rejection the guarded run is the unguarded
    trajectory bit for bit (the kernels are deterministic). So a guards-off run is only started
    when its guards-on twin rejected something; otherwise it is copied (derived_from)."""
    on = {(c["axis"], c["x"], c["variant"]): c["id"] for c in cases if c["guards"] and c["variant"].endswith(" gon")}
    for c in cases:
        if not c["guards"] and c["variant"].endswith(" goff"):
            twin = on.get((c["axis"], c["x"], c["variant"][:-5] + " gon"))
            if twin is not None:
                c["twin_of"] = twin


ROW_KEYS = ("id", "axis", "x", "xval", "variant", "map_dt", "map_compliance", "method", "substeps", "guards",
            "iterations", "dt", "compliance", "mesh")


def run_all(cases: list[dict], jobs: int, progress: str | None = None) -> list[dict]:
    """Cases in `jobs` worker processes (Warp's CPU kernels run on one thread each), longest first;
    a worker that dies takes only its own case with it (marked failed: crashed)."""
    import concurrent.futures as cf
    import multiprocessing as mp

    twins = {c["twin_of"]: c for c in cases if c.get("twin_of") is not None}
    queue = sorted((c for c in cases if c.get("twin_of") is None), key=estimate_cost, reverse=True)
    results: dict[int, dict] = {}
    t0 = time.perf_counter()
    runs = 0

    def record(c: dict, r: dict) -> None:
        nonlocal runs
        results[c["id"]] = r
        if progress:
            with open(progress, "a") as fh:
                fh.write(json.dumps(_jsonable({k: v for k, v in r.items() if k not in ("series", "cycles")})) + "\n")
        n = len(results)
        if n % 50 == 0 or c["axis"] in ("long",) or n == len(cases):
            log(f"stability: {n}/{len(cases)} done ({runs} run, the rest copied from guarded twins; "
                f"{time.perf_counter() - t0:.0f} s), last {c['axis']} {c['variant']} {c['x']}: {r['status']}")
        off = twins.pop(c["id"], None)
        if off is None:
            return
        if r.get("rejections") == 0 and not r.get("error") and r.get("frames_done") is not None:
            d = dict(r)
            d.update({k: off.get(k) for k in ROW_KEYS if k in off})
            d["derived_from"] = c["id"]
            record(off, d)
        else:
            queue.insert(0, off)  # (its twin was one of the costly ones: start it next)

    while queue:
        status_dir = tempfile.mkdtemp(prefix="stab_")
        inflight: dict = {}
        broken = False
        with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                                    initializer=_worker_init, initargs=(status_dir,)) as pool:
            while (queue or inflight) and not broken:
                while queue and len(inflight) < 2 * jobs:
                    c = queue.pop(0)
                    inflight[pool.submit(_worker_run, c)] = c
                done, _ = cf.wait(inflight, return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    c = inflight.pop(fut)
                    try:
                        r = fut.result()
                    except cf.process.BrokenProcessPool:
                        broken = True
                        queue.insert(0, c)
                        continue
                    except Exception as exc:  # pickling etc.
                        r = {**{k: c.get(k) for k in ROW_KEYS}, "finite": False,
                             "error": f"{type(exc).__name__}: {exc}"[:300]}
                        r["status"], r["reason"] = classify(r)
                    runs += 1
                    record(c, r)
            if broken:
                queue[:0] = list(inflight.values())
        if broken:
            running = set()
            for f in Path(status_dir).iterdir():
                try:
                    running.add(int(f.read_text()))
                except ValueError:
                    pass
            # the cases the workers were on when one died; the other worker's case is a suspect
            # too, so a case is declared crashed only the second time it is among them
            for c in list(queue):
                if c["id"] in running and c["id"] not in results:
                    c["suspect"] = c.get("suspect", 0) + 1
                    if c["suspect"] < 2:
                        continue
                    r = {**{k: c.get(k) for k in ROW_KEYS}, "finite": False, "error": "worker process crashed"}
                    r["status"], r["reason"] = classify(r)
                    queue.remove(c)
                    log(f"stability: worker crashed on {c['axis']} {c['variant']} {c['x']}")
                    record(c, r)
    log(f"stability: {runs} runs made, {len(cases) - runs} copied from their guarded twin")
    return [results[c["id"]] for c in cases]


# ---- summary ------------------------------------------------------------------------------------
AXIS_TITLES = {
    "map": "time step x structural compliance (stress scene)",
    "reaction": "outlet reaction spread (geodesic = default / uniform) x dt, stress scene",
    "iterations": "iterations @ dt (stress scene, uniform reaction)",
    "inflation": "inflation rate, mol/s for 1 s (over-inflation)",
    "release_bernoulli": "release from excess pressure through 16 mm, Pa (bernoulli)",
    "release_isentropic": "release from excess pressure through 16 mm, Pa (isentropic)",
    "deflate": "deflation from k x slack volume (release through 2e-4 k m^2)",
    "collapse": "forced collapse to a fraction of the slack volume (synthetic)",
    "sliver": "jittered icosphere (jitter / mean edge) and dog_940, stress scene, uniform reaction",
    "mass_ratio": "vertex mass ratio (random half heavy), stress scene, uniform reaction",
    "sharp_tip": "star_640, 5 mm outlet at the lowest vertex vs the sharpest tip (geodesic reaction)",
    "hires": "icosphere:subdiv:iterations, substeps 4, stress scene with the 5 mm outlet (geodesic reaction)",
    "free_spin": "free spin, closed, no external forces",
    "long": "long inflate/release cycles, default setting",
}


def summarise(rows: list[dict], quick: bool) -> dict:
    by_var: dict[str, dict[str, list[dict]]] = {}
    for r in rows:
        by_var.setdefault(r["variant"], {}).setdefault(r["axis"], []).append(r)
    per_variant = {}
    for var, axes in by_var.items():
        info = {}
        for axis, rs in axes.items():
            failed = [r["x"] for r in rs if r["status"] == "failed"]
            degraded = [r["x"] for r in rs if r["status"] == "degraded"]
            saved = [r["x"] for r in rs if r["status"] == "saved"]
            info[axis] = {"failed": failed, "degraded": degraded, "saved": saved, "n": len(rs),
                          "reasons": sorted({r["reason"].split(" at t=")[0] for r in rs if r["status"] == "failed"})[:4]}
        per_variant[var] = info
    never_failed = sorted(v for v, ax in per_variant.items() if v != "default" and
                          not any(a["failed"] for a in ax.values()))
    in_tolerance = sorted(v for v, ax in per_variant.items() if v != "default" and
                          not any(a["failed"] or a["degraded"] for a in ax.values()))
    return {"per_variant": per_variant, "never_failed": never_failed, "always_in_tolerance": in_tolerance}


def _dt_set(dts: list[float], all_dts: list[float]) -> str:
    """'dt >= 1/60' when the set is every step from one size up, else the list."""
    dts = sorted(dts)
    if not dts:
        return ""
    larger = [d for d in all_dts if d >= dts[0]]
    if sorted(larger) == dts and len(dts) > 1:
        return f"dt >= {fmt_dt(dts[0])}"
    return "dt " + ",".join(fmt_dt(d) for d in dts)


def map_text(rows: list[dict]) -> list[str]:
    lines = []
    m = [r for r in rows if r["axis"] == "map"]
    all_dts = sorted({r["map_dt"] for r in m})
    for var in dict.fromkeys(r["variant"] for r in m):
        rs = [r for r in m if r["variant"] == var]
        pattern: dict[tuple, list[float]] = {}
        for a in sorted({r["map_compliance"] for r in rs}):
            f = tuple(sorted(r["map_dt"] for r in rs if r["map_compliance"] == a and r["status"] == "failed"))
            g = tuple(sorted(r["map_dt"] for r in rs if r["map_compliance"] == a and r["status"] == "degraded"))
            pattern.setdefault((f, g), []).append(a)
        parts = []
        for (f, g), comps in pattern.items():
            if not f and not g:
                continue
            s = "a=" + ",".join(f"{a:g}" for a in comps) + ":"
            if f:
                s += " fails " + _dt_set(list(f), all_dts)
            if g:
                s += " degraded " + _dt_set(list(g), all_dts)
            parts.append(s)
        ok = sum(r["status"] in ("stable", "saved") for r in rs)
        lines.append(f"  {var:22s} {ok:2d}/{len(rs)} cells stable/saved" + ("; " + "; ".join(parts) if parts else ""))
    return lines


def print_summary(rows: list[dict], summary: dict, meta: dict, runtime: float) -> str:
    n_run = sum(1 for r in rows if r.get("derived_from") is None)
    out = [f"STABILITY SUMMARY ({meta_line(meta)}; {len(rows)} results, {n_run} runs, {runtime:.0f} s)",
           "status: stable | saved (guards re-substepped) | degraded (finite, out of tolerance at the end: "
           "strain>10%, volume err>5%, inverted faces) | failed (NaN, DivergenceError, any sample with strain>50% "
           "or >5% faces inverted, or energy blow-up; '*' = transient, looked right again by the end)",
           "PBD-like = Gauss-Seidel with all compliances 0 (the solver has no PBD-k mode); in the map the "
           "compliance axis is the structural one, its 0 column is the PBD limit of the edge springs."]
    out.append("\nTime step x structural compliance a (m/N), stress scene (icosphere:3, 10 iterations: inflate x2 in "
               "0.25 s while spinning, then a 36 mm full release):")
    out += map_text(rows)
    out.append("\nOther axes, per variant (F = failed, D = degraded at these values):")
    for var, axes in summary["per_variant"].items():
        if var == "default":
            continue
        parts = []
        for axis, a in axes.items():
            if axis == "map" or not (a["failed"] or a["degraded"]):
                continue
            s = axis + ":"
            if a["failed"]:
                s += " F " + ",".join(a["failed"])
            if a["degraded"]:
                s += " D " + ",".join(a["degraded"])
            parts.append(s)
        out.append(f"  {var:22s} " + ("; ".join(parts) if parts else "no failures, all in tolerance"))
    out.append("  axes: " + "; ".join(f"{k} = {v}" for k, v in AXIS_TITLES.items() if k not in ("map", "long", "free_spin")))
    out.append("\nRanking (results per status over the axes all 12 variants share, i.e. not the map: "
               "stable/saved/degraded/failed):")
    counts = []
    for var in summary["per_variant"]:
        if var == "default":
            continue
        rs = [r for r in rows if r["variant"] == var and r["axis"] != "map"]
        c = {k: sum(r["status"] == k for r in rs) for k in ("stable", "saved", "degraded", "failed")}
        counts.append((c["failed"], c["degraded"], var, c, len(rs)))
    for _, _, var, c, n in sorted(counts):
        out.append(f"  {var:22s} {c['stable']:3d}/{c['saved']:3d}/{c['degraded']:3d}/{c['failed']:3d} of {n}")
    out.append(f"Never failed anywhere tested: {', '.join(summary['never_failed']) or 'none'}")
    out.append(f"Within tolerance everywhere tested: {', '.join(summary['always_in_tolerance']) or 'none'}")
    d = summary["per_variant"].get(DEFAULT_VARIANT, {})
    out.append(f"\nDefault setting ({DEFAULT_VARIANT}: gauss_seidel, substeps 4, iterations 10, guards on, isentropic "
               "outlet, structural compliance 1e-4):")
    mrow = [r for r in rows if r["axis"] == "map" and r["variant"] == DEFAULT_VARIANT]
    bad = [f"dt {fmt_dt(r['map_dt'])} a={r['map_compliance']:g}: {r['status']} ({r['reason'].split(' at t=')[0]})"
           for r in mrow if r["status"] in ("failed", "degraded")]
    at_default = [r for r in mrow if r["map_compliance"] == 1e-4]
    out.append("  map at a=1e-4: " + ", ".join(f"{fmt_dt(r['map_dt'])} {r['status']}" for r in sorted(at_default, key=lambda r: r["map_dt"])))
    out.append("  map elsewhere: " + ("; ".join(bad) if bad else "stable or saved in every cell"))
    for axis, a in d.items():
        if axis in ("map", "release_bernoulli"):
            continue  # (the default flow model is isentropic; bernoulli is in the per-variant lines)
        s = f"  {axis}: " + ("ok" if not (a["failed"] or a["degraded"]) else "")
        if a["failed"]:
            s += f"FAILS at {','.join(a['failed'])} ({'; '.join(a['reasons'])})"
        if a["degraded"]:
            s += f" degraded at {','.join(a['degraded'])}"
        if a["saved"]:
            s += f" (guards saved {','.join(a['saved'])})"
        out.append(s)
    for axis in ("long", "free_spin"):
        for r in rows:
            if r["axis"] == axis:
                out.append("  " + drift_line(r))
    rel_rows = [r for r in rows if r["axis"].startswith("release") and r["variant"] == DEFAULT_VARIANT]
    if rel_rows:
        out.append("  release jets at the start: " + "; ".join(
            f"{r['axis'][8:]} {r['x']}: {r.get('jet_speed_start', math.nan):.0f} m/s Mach {r.get('jet_mach_start', math.nan):.2f}"
            f"{' choked' if r.get('jet_choked') else ''} ({r['status']})" for r in rel_rows))
    drift = [r for r in rows if r["axis"] == "map" and r.get("drift_L") is not None]
    if drift:
        worst = max(drift, key=lambda r: _f(r.get("drift_L")))
        out.append(f"  angular momentum of the motion over the map's inflation phase (no torque): max |dL|/L0 "
                   f"{worst['drift_L']:.2g} ({worst['variant']} {worst['x']}); CoM velocity max |dv|/v0 "
                   f"{max(_f(r.get('drift_v')) for r in drift):.2g}")
    text = "\n".join(out)
    print(text, flush=True)
    return text


def drift_line(r: dict) -> str:
    if r["axis"] == "free_spin":
        return (f"free spin {r['variant']}: {r['t_sim']:.0f} s, drift |dv|/v0 {r.get('drift_v', math.nan):.2e}, "
                f"|dL|/L0 {r.get('drift_L', math.nan):.2e}, final strain {r.get('strain_final', math.nan):.2g}: {r['status']}")
    ex = r.get("extrapolated_1h", {})
    last = r.get("last_cycle") or {}
    names = {"volume_ratio": "slack volume/mesh", "moles_ratio": "moles/start", "shape_rms": "shape RMS/radius",
             "strain_max": "max strain", "strain_mean": "mean strain", "volume_err": "volume error"}
    trend = ", ".join(f"{names[k[:-len('_slope_per_h')]]} {v:+.2g}" for k, v in ex.items())
    now = ", ".join(f"{names[k]} {last[k]:.3g}" for k in names if k in last)
    return (f"long run ({r['mesh']}, dt {fmt_dt(r['dt'])}, default setting and forces, {r['t_sim']:.0f} s simulated, "
            f"{len(r.get('cycles', []))} inflate/release cycles): {r['status']} {r['reason']}; last cycle end: {now}; "
            f"linear trend per hour of cycle ends: {trend}")


def extrapolate_long(r: dict) -> None:
    cyc = r.get("cycles") or []
    if len(cyc) < 3:
        return
    t = np.array([c["t"] for c in cyc])
    ex = {}
    for k in ("volume_ratio", "moles_ratio", "shape_rms", "strain_max", "strain_mean", "volume_err"):
        y = np.array([c[k] for c in cyc], dtype=np.float64)
        slope, icpt = np.polyfit(t, y, 1)
        ex[f"{k}_slope_per_h"] = float(slope * 3600.0)
        ex[f"{k}_at_1h"] = float(icpt + slope * 3600.0)
    r["extrapolated_1h"] = {k: v for k, v in ex.items() if k.endswith("_per_h")}
    r["extrapolated_1h_values"] = {k: v for k, v in ex.items() if k.endswith("_at_1h")}
    r["first_cycle"] = cyc[0]
    r["last_cycle"] = cyc[-1]


# ---- charts -------------------------------------------------------------------------------------
def charts(rows: list[dict], meta: dict, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgb
    from matplotlib.patches import Patch

    tag = meta["device_tag"]
    made = []
    legend = [Patch(color=STATUS_COLOURS[s], label=s) for s in ("stable", "saved", "degraded", "failed", "skipped")]

    def footer(fig):
        fig.text(0.01, 0.005, meta_line(meta), fontsize=7, color="0.35", ha="left", va="bottom")

    def short(r):
        if r["status"] == "failed":
            why = r.get("reason", "")
            code = ("div" if "Divergence" in why else "nan" if "non-finite" in why else "E" if "energy" in why
                    else "inv" if "inverted" in why else "str" if "strain" in why else "x")
            return code + ("*" if r.get("recovered") else "")
        if r["status"] == "saved":
            return f"g{r.get('rejections', 0)}"
        if r["status"] == "degraded":
            return "~" + ("g" if (r.get("rejections") or 0) else "")
        return ""

    # map
    m = [r for r in rows if r["axis"] == "map"]
    if m:
        vars_ = list(dict.fromkeys(r["variant"] for r in m))
        dts = sorted({r["map_dt"] for r in m})
        comps = sorted({r["map_compliance"] for r in m})
        ncol = 4
        nrow = math.ceil(len(vars_) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.6 * nrow + 0.8), squeeze=False)
        for ax, var in zip(axes.flat, vars_):
            img = np.ones((len(dts), len(comps), 3))
            for r in m:
                if r["variant"] != var:
                    continue
                i, j = dts.index(r["map_dt"]), comps.index(r["map_compliance"])
                img[i, j] = to_rgb(STATUS_COLOURS[r["status"]])
                ax.text(j, i, short(r), ha="center", va="center", fontsize=7)
            ax.imshow(img, origin="lower", aspect="auto")
            ax.set_xticks(range(len(comps)), [("0\nPBD" if a == 0 else f"{a:g}") for a in comps], fontsize=7)
            ax.set_yticks(range(len(dts)), [fmt_dt(d) for d in dts], fontsize=7)
            ax.set_title(var, fontsize=9)
            ax.set_xlabel("structural compliance, m/N", fontsize=8)
            ax.set_ylabel("time step dt, s", fontsize=8)
        for ax in list(axes.flat)[len(vars_):]:
            ax.axis("off")
        fig.legend(handles=legend, loc="upper center", ncol=5, fontsize=8)
        fig.suptitle("Stability map: stress scene (inflate x2, 36 mm release, spin + noise), icosphere:3, "
                     "iterations 10; cell text: g<n> frames re-substepped, ~ degraded, div/nan/E/inv/str failure (* transient)",
                     fontsize=9, y=0.955)
        fig.tight_layout(rect=(0, 0.02, 1, 0.93))
        footer(fig)
        p = out / f"stability_map_{tag}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)

    # other axes: variant x value status strips
    axes_list = [a for a in AXIS_TITLES if a not in ("map", "long", "free_spin") and any(r["axis"] == a for r in rows)]
    if axes_list:
        ncol = 3
        nrow = math.ceil(len(axes_list) / ncol)
        fig, axs = plt.subplots(nrow, ncol, figsize=(5.6 * ncol, 3.9 * nrow + 0.6), squeeze=False)
        for ax, axis in zip(axs.flat, axes_list):
            rs = [r for r in rows if r["axis"] == axis]
            xs = list(dict.fromkeys(r["x"] for r in sorted(rs, key=lambda r: (r["xval"], r["id"]))))
            vs = list(dict.fromkeys(r["variant"] for r in rs))
            img = np.ones((len(vs), len(xs), 3))
            for r in rs:
                i, j = vs.index(r["variant"]), xs.index(r["x"])
                img[i, j] = to_rgb(STATUS_COLOURS[r["status"]])
                ax.text(j, i, short(r), ha="center", va="center", fontsize=6)
            ax.imshow(img, origin="upper", aspect="auto")
            ax.set_xticks(range(len(xs)), xs, fontsize=6, rotation=30)
            ax.set_yticks(range(len(vs)), vs, fontsize=6)
            ax.set_title(AXIS_TITLES[axis], fontsize=8)
        for ax in list(axs.flat)[len(axes_list):]:
            ax.axis("off")
        fig.legend(handles=legend, loc="upper center", ncol=5, fontsize=8)
        fig.tight_layout(rect=(0, 0.02, 1, 0.95))
        footer(fig)
        p = out / f"stability_axes_{tag}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)

    # drift: long run cycle ends and free-spin momentum
    long_rows = [r for r in rows if r["axis"] == "long" and r.get("cycles")]
    free = [r for r in rows if r["axis"] == "free_spin" and r.get("series")]
    if long_rows or free:
        fig, axs = plt.subplots(1, 4, figsize=(21, 4.6))
        for r in long_rows:
            cyc = r["cycles"]
            t = np.array([c["t"] for c in cyc]) / 60.0
            for k, lab in (("volume_ratio", "slack volume / mesh volume - 1"), ("shape_rms", "shape RMS / radius"),
                           ("strain_max", "max edge strain"), ("moles_ratio", "moles / start - 1")):
                y = np.array([c[k] for c in cyc]) - (1.0 if k in ("volume_ratio", "moles_ratio") else 0.0)
                axs[0].plot(t, y, "-o", ms=2, label=lab)
                if len(t) >= 3:
                    s, i0 = np.polyfit(t * 60.0, y, 1)
                    tt = np.array([t[0], 60.0])
                    axs[0].plot(tt, i0 + s * tt * 60.0, ":", color=axs[0].lines[-1].get_color(), lw=1)
            axs[0].set_xlabel("simulated time, min (dotted: linear fit to 60 min)")
            axs[0].set_title(f"long run at the end of each cycle ({r['mesh']}, dt {fmt_dt(r['dt'])})", fontsize=9)
            axs[0].legend(fontsize=7)
            ser = r.get("series") or []
            if ser:
                ts = np.array([s["t"] for s in ser]) / 60.0
                axs[1].semilogy(ts, [max(s["ke_def"], 1e-12) for s in ser], lw=0.7, label="deformation KE, J")
                axs[1].semilogy(ts, [max(s["strain_max"], 1e-12) for s in ser], lw=0.7, label="max edge strain")
                axs[1].semilogy(ts, [max(s["volume_err"], 1e-12) for s in ser], lw=0.7, label="volume error")
                axs[1].set_xlabel("simulated time, min")
                axs[1].set_title("long run, sampled", fontsize=9)
                axs[1].legend(fontsize=7)
        for r in free:
            ser = r["series"]
            ts = np.array([s["t"] for s in ser])
            L0 = ser[0]["L"] or 1.0
            v0 = np.array(ser[0]["v"])
            axs[2].semilogy(ts, [abs(s["L"] - L0) / L0 + 1e-12 for s in ser], lw=0.8, label=f"{r['variant']} |dL|/L0")
            axs[2].semilogy(ts, [np.linalg.norm(np.array(s["v"]) - v0) / np.linalg.norm(v0) + 1e-12 for s in ser],
                            ":", lw=0.8, color=axs[2].lines[-1].get_color(), label=f"{r['variant']} |dv|/v0")
        mrows = [r for r in rows if r["axis"] == "map" and r.get("map_compliance") == 1e-4 and r.get("drift_L") is not None]
        for var in dict.fromkeys(r["variant"] for r in mrows):
            rs = sorted((r for r in mrows if r["variant"] == var), key=lambda r: r["map_dt"])
            axs[3].loglog([1 / r["map_dt"] for r in rs], [max(r["drift_L"], 1e-9) for r in rs], "-o", ms=3, label=var)
        axs[3].axhline(TOL_DRIFT, color="0.5", ls=":", lw=1)
        axs[3].set_xlabel("frames per second (1/dt)")
        axs[3].set_ylabel("|dL| / L0")
        axs[3].set_title("stress scene, inflation phase (no external torque): angular momentum drift", fontsize=9)
        axs[3].legend(fontsize=6)
        axs[2].set_xlabel("simulated time, s")
        axs[2].set_title("free spin (closed, no external force): momentum drift", fontsize=9)
        axs[2].legend(fontsize=6)
        fig.tight_layout(rect=(0, 0.03, 1, 1))
        footer(fig)
        p = out / f"stability_drift_{tag}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)
    for p in made:
        log(f"wrote {p.relative_to(REPO) if p.is_relative_to(REPO) else p}")
    return made


# ---- entry --------------------------------------------------------------------------------------
CSV_SKIP = {"series", "cycles", "traceback", "extrapolated_1h", "extrapolated_1h_values", "first_cycle", "last_cycle"}


def parse_overrides(items: list[str]) -> list[tuple[str, str, object]]:
    """--set SECTION.KEY=VALUE -> (section, key, value), the value read as YAML reads it (2 -> int,
    0.5 -> float, true -> bool); a key SimConfig does not know fails here, before any run."""
    import yaml

    from solver.config import SimConfig

    out = []
    for item in items:
        name, eq, text = item.partition("=")
        sec, dot, key = name.partition(".")
        if not eq or not dot:
            raise SystemExit(f"--set wants SECTION.KEY=VALUE, got {item!r}")
        value = yaml.safe_load(text)
        SimConfig.from_dict({sec: {key: value}}).validate()  # (unknown keys and bad values raise)
        out.append((sec, key, value))
    return out


def apply_overrides(cases: list[dict], meta: dict, overrides: list[tuple[str, str, object]]) -> None:
    """Every case's config takes the overrides (over what its variant set), and the results'
    tag names them, so they land beside the default suite's files instead of over them."""
    if not overrides:
        return
    meta["overrides"] = {f"{sec}.{key}": val for sec, key, val in overrides}
    meta["device_tag"] += "".join(f"_{key}{val}" for _, key, val in overrides)
    for c in cases:
        for sec, key, val in overrides:
            c["cfg"].setdefault(sec, {})[key] = val
            if sec == "solver" and key in c:  # (the row's own copy of a solver setting)
                c[key] = val


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench stability", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N")
    ap.add_argument("--quick", action="store_true", help="coarser sweeps, 5 min long run (CPU: ~6 min)")
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("--jobs", type=int, default=None, help="worker processes (default: 2 on cpu, 1 on cuda)")
    ap.add_argument("--axes", default=None, help="comma list to run only some axes (e.g. map,iterations)")
    ap.add_argument("--no-charts", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a config override for every run (repeatable), e.g. solver.volume_every=2; the "
                         "results are tagged with it (stability_<device>_<key><value>) beside the default's")
    args = ap.parse_args(argv)
    overrides = parse_overrides(args.set)

    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(k, "1")
    import warp as wp

    wp.config.quiet = True
    wp.init()
    if args.device.startswith("cuda") and not wp.is_cuda_available():
        print("no CUDA device available", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    meta = dict(metadata(args.device, args.quick))
    meta["command"] = "python -m bench stability " + " ".join(argv if argv is not None else sys.argv[1:])
    meta["tolerances"] = {"strain": TOL_STRAIN, "volume": TOL_VOLUME, "drift": TOL_DRIFT,
                          "fail_strain": FAIL_STRAIN, "fail_inverted_share": FAIL_INVERTED, "fail_energy": FAIL_ENERGY}
    cases = build_cases(args.device, args.quick)
    apply_overrides(cases, meta, overrides)
    if args.axes:
        keep = set(args.axes.split(","))
        cases = [c for c in cases if c["axis"] in keep or c["axis"].split("_")[0] in keep]
        for i, c in enumerate(cases):
            c["id"] = i
    link_twins(cases)
    jobs = args.jobs or (1 if args.device.startswith("cuda") else max(1, min(2, os.cpu_count() or 1)))
    log(f"stability on {meta['device_name']} ({args.device}), warp {meta['warp']}: {len(cases)} runs, "
        f"{jobs} worker(s), est. {sum(map(estimate_cost, cases)) / jobs:.0f} s")
    rows = run_all(cases, jobs, os.environ.get("STAB_PROGRESS"))
    for r in rows:
        if r["axis"] == "long":
            extrapolate_long(r)
    runtime = time.perf_counter() - t0
    meta["runtime_s"] = runtime
    summary = summarise(rows, args.quick)
    out = Path(args.out)
    text = print_summary(rows, summary, meta, runtime)
    scenes = {"stress": stress_scene(), "stress_sections": STRESS_SECTIONS}
    write_json(out, "stability", meta, {"rows": rows, "summary": summary, "summary_text": text, "scenes": scenes,
                                        "axes": AXIS_TITLES})
    write_csv(out, "stability", meta, [{k: v for k, v in r.items() if k not in CSV_SKIP} for r in rows])
    if not args.no_charts:
        try:
            charts(rows, meta, out)
        except ImportError as exc:
            log(f"charts skipped ({exc})")
    log(f"stability done in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
