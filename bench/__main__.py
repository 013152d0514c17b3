"""python -m bench speed|accuracy|scaling|all --device cpu|cuda [--quick] [--out bench/results]
python -m bench chart [bench/results]      (PNG charts from the JSON files, e.g. after a GPU run)
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .common import RESULTS, Budget, ensure_baselines, log, metadata


class Context:
    def __init__(self, device: str, quick: bool, out: Path, budget: Budget):
        import warp as wp

        self.device = device
        self.quick = quick
        self.out = out
        self.budget = budget
        self.is_cuda = wp.get_device(device).is_cuda
        self.meta = metadata(device, quick)
        self.results: dict = {}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("part", choices=["speed", "accuracy", "scaling", "perf", "all", "chart", "stability", "membrane"],
                    help="perf = scaling + speed (no accuracy sweep)")
    ap.add_argument("dir", nargs="?", help="chart: folder with the JSON results (default bench/results)")
    ap.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N")
    ap.add_argument("--quick", action="store_true", help="fewer sizes/frames/sweep points (CPU: minutes)")
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("--budget-min", type=float, default=None,
                    help="wall-clock budget in minutes; optional points are skipped to stay inside it "
                         "(default for 'all': 7 on cuda, 4.5 on cpu --quick, none otherwise)")
    ap.add_argument("--no-charts", action="store_true", help="write CSV/JSON only")
    args, extra = ap.parse_known_args(argv)

    if args.part in ("stability", "membrane"):  # stand-alone suites: their own options pass through
        from . import membrane_curve, stability

        rest = ["--device", args.device, "--out", args.out] + (["--quick"] if args.quick and args.part == "stability" else [])
        rest += (["--no-charts"] if args.no_charts and args.part == "stability" else []) + extra
        return (stability.main if args.part == "stability" else membrane_curve.main)(rest)
    if extra:
        ap.error(f"unrecognized arguments: {' '.join(extra)}")

    if args.part == "chart":
        from . import charts

        made = charts.make_all(Path(args.dir or args.out))
        for p in made:
            print(p)
        return 0 if made else 1

    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    import warp as wp

    wp.config.quiet = True
    wp.init()
    if args.device.startswith("cuda") and not wp.is_cuda_available():
        print("no CUDA device available", file=sys.stderr)
        return 2
    minutes = args.budget_min
    if minutes is None and args.part in ("all", "perf"):
        minutes = 7.0 if args.device.startswith("cuda") else (4.5 if args.quick else None)
    budget = Budget(minutes * 60 if minutes else None)
    out = Path(args.out)
    ctx = Context(args.device, args.quick, out, budget)
    ctx.charts = not args.no_charts
    ensure_baselines()
    log(f"bench {args.part} on {ctx.meta['device_name']} ({args.device}), warp {ctx.meta['warp']}, "
        f"commit {ctx.meta['commit']}{', quick' if args.quick else ''}"
        + (f", budget {minutes:.1f} min" if minutes else ""))

    from . import accuracy, scaling, speed

    parts = {"all": ["scaling", "speed", "accuracy"], "perf": ["scaling", "speed"]}.get(args.part, [args.part])
    # share of the budget kept for the parts still to come (scaling may use ~half of it)
    reserve = {"all": {"scaling": 0.5, "speed": 0.32, "accuracy": 0.0},
               "perf": {"scaling": 0.4, "speed": 0.0}}.get(args.part, {})
    failed = []
    for part in parts:
        if budget.seconds is not None:
            budget.reserve = reserve.get(part, 0.0) * budget.seconds
        try:
            {"scaling": scaling.run, "speed": speed.run, "accuracy": accuracy.run}[part](ctx)
        except Exception:  # one broken part must not cost the others' results
            import traceback

            traceback.print_exc()
            failed.append(part)
            log(f"part '{part}' failed (traceback above); going on")
    if ctx.charts:
        try:
            from . import charts

            for p in charts.make_all(out, tag=ctx.meta["device_tag"]):
                log(f"wrote {p}")
        except ImportError as exc:
            log(f"charts skipped ({exc}); run `python -m bench chart {out}` where matplotlib is installed")
    if budget.skipped:
        log("skipped to stay in budget: " + "; ".join(budget.skipped))
    log("done" + (f"; FAILED parts: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
