"""A/B of solver versions on one machine: the timed scene's frame (bench/scenes.py; each mesh's
default path, CUDA graph on a GPU) for the working tree's solver and for earlier commits'
solvers, interleaved round by round, each version and round in a process of its own (Warp keeps
each version's kernels apart by their hashes). What session 7 used to time its changes against
main (bench/results/gpu/h100_run7).

Here, with git:  python -m bench.ab prepare REV [REV ...]   # .carry_ab/<commit>/solver (ignored by git)
Then (e.g. on the GPU machine, carrying .carry_ab):
                 python -m bench.ab run [--device cuda] [--meshes icosphere:4,sphere:100000]
                     [--methods jacobi,gauss_seidel,jacobi+predicted_volume_max_vertices=0] [--rounds 2] [--frames 300] [--out DIR]
(METHOD+FLAG: the method with solver.FLAG = true, METHOD+FLAG=N with solver.FLAG = N (an integer);
a version without that option skips it. A plain METHOD is each version's default path: since
aebf9fe a GPU's Jacobi takes the predicted volume step up to 20k vertices, so against older
versions time `jacobi+predicted_volume_max_vertices=0` (the exact sequence) beside `jacobi`.)
Versions: `tree` (the checkout) and every folder of .carry_ab; only solver/ differs between them
(the harness, bench/, is the tree's). Prints one line a timing and a
table of each version's mean over the rounds against `tree`; writes ab_<device>.json.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STORE = REPO / ".carry_ab"


def prepare(revs: list[str]) -> None:
    """Each revision's solver/ into .carry_ab/<its short commit hash>/solver (afresh)."""
    import shutil

    for rev in revs:
        sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", rev], capture_output=True, text=True,
                             check=True).stdout.strip()
        dest = STORE / sha
        shutil.rmtree(dest, ignore_errors=True)
        dest.mkdir(parents=True)
        archive = subprocess.run(["git", "-C", str(REPO), "archive", sha, "solver"], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
        print(f"{rev} = {sha}: {dest / 'solver'}")


def frames(root: str, tag: str, meshes: list[str], methods: list[str], device: str, n: int) -> None:
    """One version's timings, in this process (its solver first on sys.path)."""
    sys.path.insert(0, root)
    import warp as wp

    wp.config.quiet = True
    import solver

    from .common import make_sim
    from .perf import time_frames
    from .scaling import steady_scene
    from .scenes import timing_cfg

    where = Path(solver.__file__).resolve()
    assert where.is_relative_to(Path(root).resolve()), where
    assert Path(root).resolve().is_relative_to(STORE.resolve()) or not where.is_relative_to(STORE.resolve()), where
    for mesh in meshes:
        for method in methods:
            name, _, option = method.partition("+")  # jacobi+cuda_graph: that solver flag on
            cfg = timing_cfg(mesh, name, "geodesic", device, graph=True)
            if option:  # FLAG (true) or FLAG=N
                flag, eq, value = option.partition("=")
                try:
                    cfg["solver"][flag] = int(value) if eq else True
                except ValueError:
                    raise SystemExit(f"{method}: METHOD+FLAG=N takes an integer N, got {value!r}") from None
            try:
                sim = make_sim(cfg)
            except solver.ConfigError as e:  # an older version without that option skips it
                if tag == "tree":  # (the tree has every option: a misspelt flag)
                    raise
                print(f"{tag}: {mesh} {method}: {e}", flush=True)
                continue
            steady_scene(sim)
            ms = time_frames(sim, device, n, warmup=20, per_frame=False)["ms_mean"]
            print(json.dumps({"tag": tag, "mesh": mesh, "method": method, "block_loop": bool(sim.block_loop),
                              "ms": round(ms, 4)}), flush=True)


def run(args) -> int:
    versions = {"tree": str(REPO)} | {d.name: str(d) for d in sorted(STORE.glob("*")) if (d / "solver").is_dir()}
    rows = []
    order = list(versions.items())
    for round_ in range(args.rounds):
        for tag, root in order if round_ % 2 == 0 else order[::-1]:  # no version always goes first
            cmd = [sys.executable, "-m", "bench.ab", "frames", "--root", root, "--tag", tag, "--meshes", args.meshes,
                   "--methods", args.methods, "--device", args.device, "--frames", str(args.frames)]
            try:
                out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=args.timeout)
                stdout, failed = out.stdout, (f"exit {out.returncode}: {out.stderr[-400:]}" if out.returncode else "")
            except subprocess.TimeoutExpired as e:  # keep what it timed before the limit
                stdout = e.stdout.decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
                failed = f"cut off after {args.timeout:g} s"
            for line in stdout.splitlines():
                if line.startswith("{"):
                    print(line, flush=True)
                    rows.append(json.loads(line) | {"round": round_})
            if failed:
                print(f"{tag} round {round_}: {failed}", flush=True)
    print("\nmesh, method: ms per frame (mean over rounds), ratio to tree (>1: slower than tree): of the means, "
          "and the median of each round's ratio (a round's two processes ran one after the other)")
    summary = summarise(rows, list(versions))
    for s in summary:
        print(f"{s['mesh']}, {s['method']}: " + ", ".join(
            f"{t} {v:.4f}" + (f" ({s['ratio_of_means'][t]:.3f}x; rounds' median {s['median_round_ratio'][t]:.3f}x)"
                              if t in s["ratio_of_means"] else "") for t, v in s["mean_ms"].items()))
    from .common import metadata, write_json

    write_json(Path(args.out), f"ab_{args.device.split(':')[0]}", metadata(args.device, False),
               {"versions": versions, "rows": rows, "summary": summary})
    return 0


def summarise(rows: list[dict], tags: list[str]) -> list[dict]:
    """Per (mesh, method): each version's mean ms over the rounds, its ratio to the tree's mean,
    and the median over rounds of its ratio to the tree in the same round. On a host whose speed
    swings within a minute the median of paired ratios keeps one slow round from moving the
    result, where a mean of means does not."""
    import statistics

    out = []
    for mesh, method in sorted({(r["mesh"], r["method"]) for r in rows}):
        mine = [r for r in rows if (r["mesh"], r["method"]) == (mesh, method)]
        mean = {t: statistics.fmean(ms) for t in tags if (ms := [r["ms"] for r in mine if r["tag"] == t])}
        by_round = {(r["tag"], r["round"]): r["ms"] for r in mine}
        base = mean.get("tree")
        ratios, medians = {}, {}
        for t in mean:
            if t == "tree" or not base:
                continue
            ratios[t] = mean[t] / base
            paired = [by_round[(t, k)] / by_round[("tree", k)] for (tag, k) in by_round
                      if tag == t and ("tree", k) in by_round]
            medians[t] = statistics.median(paired) if paired else float("nan")
        out.append({"mesh": mesh, "method": method, "mean_ms": mean, "ratio_of_means": ratios,
                    "median_round_ratio": medians})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.ab", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("prepare")
    p.add_argument("revs", nargs="+")
    for name in ("run", "frames"):
        p = sub.add_parser(name)
        p.add_argument("--device", default="cuda")
        p.add_argument("--meshes", default="icosphere:3,icosphere:4,icosphere:5,icosphere:6,sphere:100000")
        p.add_argument("--methods", default="jacobi,gauss_seidel")
        p.add_argument("--frames", type=int, default=300)
        if name == "run":
            p.add_argument("--rounds", type=int, default=2)
            p.add_argument("--timeout", type=float, default=240.0, help="s, one version's round (compiles included)")
            p.add_argument("--out", default=str(REPO / "bench" / "results"))
        else:
            p.add_argument("--root", required=True)
            p.add_argument("--tag", required=True)
    args = ap.parse_args(argv)
    if args.cmd == "prepare":
        prepare(args.revs)
        return 0
    if args.cmd == "frames":
        frames(args.root, args.tag, args.meshes.split(","), args.methods.split(","), args.device, args.frames)
        return 0
    return run(args)


if __name__ == "__main__":
    raise SystemExit(main())
