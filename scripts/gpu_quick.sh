#!/usr/bin/env bash
# One short device call (when little device time is left): the CUDA solver tests (TESTS=0: not),
# Newton's XPBD and the plain-PBD probe (PROBES=0: not) on the same icospheres (ratios from one
# run), with NEWTON_PEER=MESHES Newton's XPBD on our meshes beside our default path (bench.newton_peer), with AB_MESHES the A/B of bench.ab (the tree against .carry_ab's solvers; the tree alone without it), our default
# path (SIZES=0: not) at each size, with TEMPORAL=MESHES the temporal-blocking probe and its grid-barrier launches (TEMPORAL_SMALL=MESHES: with a whole mesh in one block), then the spring-pass variants (VARIANTS=0: not), the spring pass's load chain and arithmetic (LOAD_CHAIN=0: not), the block loop by width (BLOCK_WIDTH=0: not) (and with CROSSOVER=1 the block-loop crossover). After the wheels are installed in /tmp/site
# (../shared/device/README.md); results under $OUT, most important first.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT/r"
[ -d ../shared/meshes ] || { mkdir -p ../shared && ln -sfn "$PWD/.baselines/meshes" ../shared/meshes; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
if [ "${TESTS:-1}" != 0 ]; then
  BALLOON_TEST_DEVICE=cuda timeout ${TEST_S:-120} python3 -m pytest -q -rfEs test/test_solver_*.py > "$OUT/cuda_tests.log" 2>&1
  tail -4 "$OUT/cuda_tests.log"
fi
[ "${PROBES:-1}" = 0 ] || (cd .baselines && timeout ${NEWTON_S:-150} python3 newton_probe.py cuda ${PROBE_SUBS:-4 5 6 7}; timeout 40 python3 pbd_probe.py cuda 4 5 6 7 8) \
  > "$OUT/probes.log" 2>&1
grep -s "ms/frame" "$OUT/probes.log"
if [ -n "${NEWTON_PEER:-}" ]; then  # Newton's XPBD on our meshes (NEWTON_PEER=MESHES), beside our default path
  timeout ${NEWTON_PEER_S:-200} python3 -m bench.newton_peer --device cuda --meshes "$NEWTON_PEER" --out "$OUT/r" \
    > "$OUT/newton_peer.log" 2>&1
  grep "ms/frame\|Traceback\|Error" "$OUT/newton_peer.log"
fi
if [ -n "${AB_MESHES:-}" ]; then  # the tree's solver against .carry_ab's (python -m bench.ab prepare REV), interleaved
  timeout ${AB_S:-300} python3 -m bench.ab run --device cuda --meshes "$AB_MESHES" --methods ${AB_METHODS:-jacobi,gauss_seidel} --rounds ${AB_ROUNDS:-2} \
    --timeout ${AB_ROUND_S:-120} --out "$OUT/r" > "$OUT/ab.log" 2>&1
  tail -${AB_TAIL:-30} "$OUT/ab.log"
fi
[ "${SIZES:-}" = 0 ] || timeout ${SIZES_S:-150} python3 -m bench.block_crossover --default-path --block-max ${BLOCK_MAX:-1024} --frames 200 --out "$OUT/r" \
  --meshes ${SIZES:-icosphere:4,icosphere:5,icosphere:6,sphere:100000,icosphere:7,icosphere:8,sphere:1000000} > "$OUT/sizes.log" 2>&1
grep -s "ms/frame" "$OUT/sizes.log"
if [ -n "${TEMPORAL:-}" ]; then  # bench.temporal_blocking: k spring iterations a launch on patches in shared memory
  timeout ${TEMPORAL_S:-150} python3 -m bench.temporal_blocking --device cuda --meshes ${TEMPORAL} \
    --k ${TEMPORAL_K:-1,2,5} --patch ${TEMPORAL_PATCH:-128,256} --grid --out "$OUT/r" > "$OUT/temporal.log" 2>&1
  grep "launches\|blocks of\|Traceback\|Error" "$OUT/temporal.log"
fi
if [ -n "${TEMPORAL_SMALL:-}" ]; then  # the same probe with a whole small mesh in one block (patch 0) beside patches of 256
  timeout ${TEMPORAL_SMALL_S:-90} python3 -m bench.temporal_blocking --device cuda --meshes ${TEMPORAL_SMALL} \
    --k 1,2,5 --patch 0,256 --grid --out "$OUT/r/small" > "$OUT/temporal_small.log" 2>&1
  grep "launches\|not run\|blocks of\|Traceback\|Error" "$OUT/temporal_small.log"
fi
if [ "${VARIANTS:-1}" != 0 ]; then
  timeout 90 python3 -m bench.spring_variants --meshes icosphere:4,sphere:100000,sphere:1000000 --out "$OUT/r" \
    > "$OUT/variants.log" 2>&1
  grep "us/launch" "$OUT/variants.log"
fi
if [ "${LOAD_CHAIN:-1}" != 0 ]; then
  timeout 120 python3 -m bench.load_chain --meshes ${LC_MESHES:-icosphere:4,sphere:100000,sphere:1000000} --out "$OUT/r" \
    > "$OUT/load_chain.log" 2>&1
  grep "us/launch" "$OUT/load_chain.log"
fi
if [ "${BLOCK_WIDTH:-1}" != 0 ]; then
  timeout 70 python3 -m bench.block_width --frames 200 --out "$OUT/r" > "$OUT/block_width.log" 2>&1
  grep "ms/frame" "$OUT/block_width.log"
fi
if [ -n "${CROSSOVER:-}" ]; then
  timeout 60 python3 -m bench.block_crossover --frames 200 --out "$OUT/r" \
    --meshes icosphere:3,icosphere:4,sphere:5000 > "$OUT/crossover.log" 2>&1
  grep "multi-launch" "$OUT/crossover.log"
fi
tar -C "$OUT" -czf "$OUT/results.tgz" r && rm -rf "$OUT/r"
