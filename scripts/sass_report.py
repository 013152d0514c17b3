"""What the GPU will run, read without a GPU: compiles Warp modules for an NVIDIA architecture
(warp-lang's bundled NVRTC), assembles them with ptxas and disassembles them with cuobjdump
(NVIDIA's PyPI wheels, pinned below, downloaded once into ~/.cache/balloon_sim_ros/cuda-tools),
and prints for each forward kernel: registers, spill bytes, SASS instructions, calls, and the
order of its global loads (L), stores (S), special-function ops (M: sqrt, rcp, ...) and calls (C)
up to its end (the slow-path subroutines after it are not listed). Every module the named ones
create on import is compiled, unique-module variants included; --only filters the kernels. A
launch's leading `C M` is Warp's 64-bit division of the thread index, once a thread.

A call in a loop body is a slow path (IEEE division and square root have one each): the
scheduler cannot move loads across it, so each spring's loads wait for the spring before
(session 7: plain pass `LLL M C LLL M C L M C` a spring, with approximate division and sqrt
`LLLLLLLLL MM S` and no call in the loop). Latency still has to be timed on a GPU (bench.load_chain).

    python scripts/sass_report.py [--arch 90] [--only NAME] MODULE [MODULE ...]
    python scripts/sass_report.py --only pass bench.load_chain
"""
from __future__ import annotations

import argparse
import importlib
import re
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TOOLS = Path.home() / ".cache" / "balloon_sim_ros" / "cuda-tools"
WHEELS = ["nvidia-cuda-nvcc==13.5.37", "nvidia-cuda-cuobjdump==13.4.92", "nvidia-cuda-nvdisasm==13.5.37"]
MARKS = (("LDG", "L"), ("STG", "S"), ("MUFU", "M"), ("CALL", "C"))


def tools() -> Path:
    """The folder holding ptxas, cuobjdump and nvdisasm (downloaded and unpacked the first time)."""
    bin_dir = TOOLS / "nvidia" / "cu13" / "bin"
    if not (bin_dir / "ptxas").exists():
        import zipfile

        TOOLS.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "-d", str(TOOLS / "wheels"),
                        *WHEELS], check=True)
        for whl in (TOOLS / "wheels").glob("*.whl"):
            zipfile.ZipFile(whl).extractall(TOOLS)
        for exe in bin_dir.iterdir():
            exe.chmod(0o755)
    return bin_dir


def kernels(sass: str, only: str) -> list[dict]:
    rows = []
    for block in re.split(r"\n\s+Function : ", sass)[1:]:
        name = block.split("\n", 1)[0].strip()
        if "forward" not in name or only not in name:
            continue
        ops = []
        for line in block.split("\n"):
            m = re.match(r"\s+/\*[0-9a-f]{4}\*/\s+(.*?) ;", line)
            if m:
                words = m.group(1).split()
                if words[0] == "EXIT":  # (unpredicated: the end of the kernel; slow-path subroutines follow)
                    break
                ops.append(words[1] if words[0].startswith("@") else words[0])
        order = "".join(mark for op in ops for prefix, mark in MARKS if op.startswith(prefix))
        rows.append({"kernel": name, "instructions": len(ops), "calls": order.count("C"), "order": order})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("modules", nargs="+", help="Python modules whose Warp kernels to compile (e.g. solver.constraints)")
    ap.add_argument("--arch", type=int, default=90, help="SM architecture (90: H100 / H200)")
    ap.add_argument("--only", default="", help="only kernels whose name contains this")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO))
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from warp._src.context import user_modules

    bin_dir = tools()
    before = set(user_modules)
    for name in args.modules:
        importlib.import_module(name)
    # every Warp module the import created: the named ones, what they import, and their
    # module="unique" kernels (e.g. a variant compiled with other options)
    created = [m for m in user_modules if m not in before and user_modules[m].kernels]
    for name in created:
        with tempfile.TemporaryDirectory() as tmp:
            wp.compile_aot_module(name, arch=args.arch, module_dir=tmp, use_ptx=True)
            for ptx in list(Path(tmp).glob("*.ptx")):
                clean = ptx.with_suffix(".clean.ptx")  # (NVRTC's PTX ends in a NUL byte ptxas rejects)
                clean.write_bytes(ptx.read_bytes().rstrip(b"\0"))
                cubin = ptx.with_suffix(".cubin")
                info = subprocess.run([str(bin_dir / "ptxas"), f"-arch=sm_{args.arch}", "-O3", "-v", str(clean),
                                       "-o", str(cubin)], capture_output=True, text=True, check=True).stderr
                regs = dict(re.findall(r"Compiling entry function '(\w+)'.*?Used (\d+) registers", info, re.S))
                spills = dict(re.findall(r"Function properties for (\w+)\n\s+\d+ bytes stack frame, (\d+) bytes spill stores",
                                         info))
                sass = subprocess.run([str(bin_dir / "cuobjdump"), "-sass", str(cubin)], capture_output=True, text=True,
                                      check=True, env={"PATH": str(bin_dir)}).stdout
                for r in kernels(sass, args.only):
                    k = r["kernel"]
                    print(f"{name}: {k}: {regs.get(k, '?')} registers, {spills.get(k, '?')} B spilled, "
                          f"{r['instructions']} instructions, {r['calls']} calls\n    {r['order']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
