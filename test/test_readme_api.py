"""The README's Python API example runs as printed: its code block, run on the CPU in a fresh
process, prints the lines the README shows after it (the last of them), within what two CPUs'
summation orders may move them (z, V to 0.02, dP to 2 Pa, spin to 2%): a change to the physics
that moves the balloon, or an API change that breaks the snippet, fails here until the README
is updated."""
import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LINE = re.compile(r"t=\s*([\d.]+)s\s+z=\s*(-?[\d.]+) m\s+V=\s*([\d.]+) L\s+dP=\s*(-?[\d.]+) Pa\s+spin=\s*([\d.]+) rad/s")


def _readme_example() -> tuple[str, list[tuple[float, ...]]]:
    text = (REPO / "README.md").read_text()
    section = text[text.index("## Python API"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    printed = re.search(r"It prints.*?```\n(.*?)```", section, re.S).group(1)
    return code, [tuple(map(float, m.groups())) for m in LINE.finditer(printed)]


def test_the_readme_python_example_prints_what_the_readme_shows():
    code, shown = _readme_example()
    assert len(shown) >= 3, "the README shows the example's output"
    env = dict(os.environ, CUDA_VISIBLE_DEVICES="", PYTHONPATH=str(REPO))  # (device auto -> cpu, as printed)
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    got = {row[0]: row for row in (tuple(map(float, m.groups())) for m in LINE.finditer(out.stdout))}
    for t, z, v, dp, spin in shown:
        assert t in got, f"t = {t} s not printed; printed {sorted(got)}"
        _, z2, v2, dp2, spin2 = got[t]
        assert abs(z2 - z) <= 0.02 and abs(v2 - v) <= 0.02 and abs(dp2 - dp) <= 2.0, (t, got[t])
        assert abs(spin2 - spin) <= 0.02 * spin + 0.05, (t, got[t])
