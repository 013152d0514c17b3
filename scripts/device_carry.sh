#!/usr/bin/env bash
# What a device call carries, made from a fresh checkout (both ignored by git): the wheels in
# .carry1/ .. .carryN/ (../shared/device/carry-wheels.sh, with newton for the Newton probe; it
# prints the calls to make, back to back) and .baselines/ (the CEO's probes and the shared
# meshes: ../shared does not travel). The last wheel call carries [".carryN", ".baselines"].
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
rm -rf .baselines && mkdir -p .baselines/meshes
cp ../shared/baselines/*.py ../shared/baselines/README.md .baselines/
cp ../shared/meshes/*.obj .baselines/meshes/  # (the geodesic tests read teapot, spot and the rest)
# newton for the Newton probe; the geodesic libraries the solver's tests import (session 17: without
# them 85 CUDA tests failed on import), at the versions constraints.txt pins
pin() { grep -i "^$1==" constraints.txt; }
../shared/device/carry-wheels.sh newton==1.8.0 "$(pin pygeodesic)" "$(pin potpourri3d)"
# The joined parts' sha256 beside the last part, for scripts/device_install.sh to check.
parts=$(ls -d .carry[0-9]* | sort -V)  # .carry1 .. .carry10 ..., in order
last=$(echo "$parts" | tail -1)
cat $(echo "$parts" | sed 's|$|/part.*|') | sha256sum > "$last/wheels.sha256"
echo "Install in the last call: scripts/device_install.sh $last  (sha256 in $last/wheels.sha256)"
