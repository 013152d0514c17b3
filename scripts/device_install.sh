#!/usr/bin/env bash
# On the GPU machine, in the last carry call: join the parts in /tmp/carry (the earlier calls left
# them there; this call's own part is copied in first), check the sha256 that
# scripts/device_carry.sh wrote beside the last part, and unpack the wheels into /tmp/site.
#   Usage (device, repository root):  scripts/device_install.sh .carryN
# Why not the plain cat > tar; tar -x; pip install --target of ../shared/device/README.md: that
# holds the parts, the joined tar, the wheels and pip's staging copy in /tmp at once (~0.9 GB; this script ~0.57 GB).
# Here the tar streams from the parts and each wheel is unzipped straight into /tmp/site (a
# wheel is a zip of the installed tree; --no-deps --no-compile installs add only dist-info).
# Twice (sessions 15 and 16) the machine was taken back within seconds of this step, cause
# unknown, so it also prints the machine's /tmp and memory before and after.
set -euo pipefail
last=${1:?usage: scripts/device_install.sh .carryN}
mem() { echo "[$1] /tmp: $(df -h /tmp | awk 'NR==2 {print $3 " used of " $2}'); memory: $(free -m | awk 'NR==2 {print $3 " MB used of " $2}'); cgroup limit: $(cat /sys/fs/cgroup/memory.max 2>/dev/null || echo none)"; }
mem before
mkdir -p /tmp/carry && cp "$last"/part.* /tmp/carry/
want=$(cut -d' ' -f1 "$last/wheels.sha256")
got=$(cat /tmp/carry/part.* | sha256sum | cut -d' ' -f1)
[ "$got" = "$want" ] || { echo "wheel parts: sha256 $got, expected $want (a part missing: start again from call 1)" >&2; exit 1; }
cat /tmp/carry/part.* | tar -C /tmp -x  # (set -e stops on a failed pipeline's last command: tar)
rm -rf /tmp/carry
shopt -s nullglob
wheels=(/tmp/wheels/*.whl)
[ ${#wheels[@]} -gt 0 ] || { echo "no wheels in the parts" >&2; exit 1; }
mkdir -p /tmp/site
for w in "${wheels[@]}"; do
  "${PYTHON:-python3}" -m zipfile -e "$w" /tmp/site
  rm "$w"
done
# every wheel unpacked: one dist-info each, and the packages the runs import load
infos=(/tmp/site/*.dist-info)
[ ${#infos[@]} -eq ${#wheels[@]} ] || { echo "${#wheels[@]} wheels but ${#infos[@]} dist-info in /tmp/site" >&2; exit 1; }
"${PYTHON:-python3}" -c "
import importlib, importlib.metadata, importlib.util, sys
sys.path.insert(0, '/tmp/site')
# the solver and its CUDA tests need the first four (session 17: a carry without the geodesic
# libraries failed 85 tests on import); newton only for its probe
need = ['warp', 'trimesh', 'pygeodesic.geodesic', 'potpourri3d']
missing = [n for n in need if importlib.util.find_spec(n.split('.')[0]) is None]
if missing:
    sys.exit('not carried: ' + ', '.join(missing) + ' (scripts/device_carry.sh)')
names = need + [n for n in ('newton',) if importlib.util.find_spec(n)]
for n in names:
    importlib.import_module(n)
dists = {'warp': 'warp-lang', 'pygeodesic.geodesic': 'pygeodesic'}
print('installed:', ', '.join(f'{n} {importlib.metadata.version(dists.get(n, n))}' for n in names))"
mem after
