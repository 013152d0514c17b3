"""A table of the Nsight Compute counters that say what bounds a kernel, from `ncu --csv --page
details` output (scripts/gpu_session.sh's ncu stage): one row a profiled launch, its kernel's
short name (Warp's `<name>_<hash>_cuda_kernel_forward` cut to `<name>`), and the metrics in
METRICS where the report has them. Lines that are not the CSV (the profiled program's or ncu's
own messages) are skipped, so a report with a permission error prints what ncu said instead.

    python -m bench.ncu_summary REPORT.csv [--json OUT.json]
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import re
import sys

# (ncu "Metric Name", column title): time, how close to each limit, where loads were served, occupancy
METRICS = [
    ("Duration", "duration"),
    ("DRAM Throughput", "DRAM %"),
    ("Memory Throughput", "memory %"),
    ("Compute (SM) Throughput", "SM %"),
    ("L1/TEX Hit Rate", "L1 hit %"),
    ("L2 Hit Rate", "L2 hit %"),
    ("Mem Busy", "mem busy %"),
    ("Achieved Occupancy", "occupancy %"),
    ("Theoretical Occupancy", "theoretical %"),
    ("Registers Per Thread", "registers"),
    ("Warp Cycles Per Issued Instruction", "cycles/issue"),
]


def kernel_short_name(name: str) -> str:
    """Warp's mangled CUDA function name cut to the Python kernel's name."""
    m = re.match(r"(.+?)_[0-9a-f]{6,}_cuda_kernel_forward", name)
    return m.group(1) if m else name.split("(")[0]


def read_report(text: str) -> tuple[list[dict], list[str]]:
    """(rows, other lines): rows = {"id", "kernel", metric: "value unit"} a launch, in ID order."""
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith('"ID"')), None)
    if start is None:
        return [], [line for line in lines if line.strip()]
    other = [line for line in lines[:start] if line.strip()]
    body = [line for line in lines[start:] if line.startswith('"')]
    launches: dict[str, dict] = {}
    wanted = dict(METRICS)
    for rec in csv.DictReader(io.StringIO("\n".join(body))):
        launch = launches.setdefault(rec["ID"], {"id": rec["ID"], "kernel": kernel_short_name(rec["Kernel Name"])})
        name = rec.get("Metric Name", "")
        if name in wanted and wanted[name] not in launch:
            unit = rec.get("Metric Unit", "")
            launch[wanted[name]] = f"{rec.get('Metric Value', '')} {unit}".strip()
    return sorted(launches.values(), key=lambda r: int(r["id"]) if r["id"].isdigit() else 0), other


def format_table(rows: list[dict]) -> str:
    cols = ["id", "kernel"] + [title for _, title in METRICS if any(title in r for r in rows)]
    width = {c: max(len(c), *(len(str(r.get(c, "-"))) for r in rows)) for c in cols}
    out = ["  ".join(c.ljust(width[c]) for c in cols)]
    out += ["  ".join(str(r.get(c, "-")).ljust(width[c]) for c in cols) for r in rows]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("report")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    with open(a.report, encoding="utf-8", errors="replace") as f:
        rows, other = read_report(f.read())
    if not rows:
        print("no profiled launches in the report; what it says:", *other[-20:], sep="\n")
        return 1
    print(format_table(rows))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
