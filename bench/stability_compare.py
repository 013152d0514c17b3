"""Two stability suites' verdicts side by side, run by run (the same cases: e.g. the default suite
against one run with `--set solver.volume_every=2`): how many kept their status, and each run that
got worse or better, with the reason the suite gave. A status is ranked stable < saved <
degraded < failed; a "better" run may only have crossed a tolerance (a final edge strain of
0.103 against 0.087 with the 10% line between them), so the lines print the numbers.

    python -m bench.stability_compare bench/results/stability_cpu.json.gz \
        bench/results/stability_cpu_volume_every2.json.gz [--variant "XPBD-GS s4 gon"]
"""
from __future__ import annotations

import argparse
import gzip
import json
import sys

RANK = {"stable": 0, "saved": 1, "degraded": 2, "failed": 3}


def load(path: str) -> tuple[dict, dict]:
    """(rows by (variant, axis, x), meta) of a stability_<tag>.json or .json.gz; SystemExit with
    the reason for a file that is missing, not JSON (or gzip) or not a stability suite's."""
    try:
        with (gzip.open(path, "rt") if path.endswith(".gz") else open(path)) as fh:
            d = json.load(fh)
        return {(r["variant"], r["axis"], str(r["x"])): r for r in d["rows"]}, d["meta"]
    except OSError as e:  # (a missing file, or a .gz that is not gzip)
        raise SystemExit(f"stability_compare: cannot read {path}: {e}") from None
    except (ValueError, EOFError) as e:
        raise SystemExit(f"stability_compare: {path} is not JSON: {e}") from None
    except (KeyError, TypeError) as e:
        raise SystemExit(f"stability_compare: {path} is not a stability suite's results (no {e})") from None


def compare(a: dict, b: dict) -> dict:
    """{"same": n, "worse": [...], "better": [...], "missing": [...]} over a's runs; each entry
    (key, status in a, status in b, row a, row b)."""
    out = {"same": 0, "worse": [], "better": [], "missing": []}
    for key, ra in a.items():
        rb = b.get(key)
        if rb is None:
            out["missing"].append(key)
            continue
        sa, sb = RANK.get(ra["status"], 9), RANK.get(rb["status"], 9)
        if sa == sb:
            out["same"] += 1
        else:
            out["worse" if sb > sa else "better"].append((key, ra["status"], rb["status"], ra, rb))
    return out


def _line(entry) -> str:
    (variant, axis, x), sa, sb, ra, rb = entry
    nums = lambda r: f"strain {r.get('strain_final', float('nan')):.3g}, volume err {r.get('volume_err_final', float('nan')):.2g}"  # noqa: E731
    why = rb.get("reason") or ra.get("reason") or ""
    return f"  {variant:22s} {axis:18s} {x:14s} {sa:>8s} -> {sb:<8s} ({nums(ra)} -> {nums(rb)}) {why[:70]}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.stability_compare", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--variant", default=None, help="only this method variant's runs (e.g. the default's)")
    args = ap.parse_args(argv)
    (a, ma), (b, mb) = load(args.a), load(args.b)
    if args.variant:
        a = {k: r for k, r in a.items() if k[0] == args.variant}
    c = compare(a, b)
    print(f"a: {args.a} (commit {ma.get('commit')}, {ma.get('overrides') or 'defaults'})")
    print(f"b: {args.b} (commit {mb.get('commit')}, {mb.get('overrides') or 'defaults'})")
    print(f"same status: {c['same']} of {len(a)} runs; worse in b: {len(c['worse'])}; better in b: "
          f"{len(c['better'])}; not in b: {len(c['missing'])}")
    for name in ("worse", "better"):
        if c[name]:
            print(f"{name} in b:")
            for e in c[name]:
                print(_line(e))
    return 0


if __name__ == "__main__":
    sys.exit(main())
