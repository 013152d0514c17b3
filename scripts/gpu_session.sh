#!/usr/bin/env bash
# GPU runs of one device session, after the wheels are installed in /tmp/site (see
# ../shared/device/README.md). Usage on the device:  scripts/gpu_session.sh STAGE...
#   tests      the solver tests on CUDA (BALLOON_TEST_DEVICE=cuda)   -> $OUT/cuda_tests.log
#   bench      python -m bench perf|all --device cuda (scaling, probes, Newton[, accuracy]) -> $OUT/bench.tgz
#   profile    python -m bench.kernel_profile (each kernel's device time per frame) and bench.frame_split
#              (fixed + per-iteration cost from graph frame times) -> $OUT/profile.tgz
#   split      bench.frame_split at 2.6k and 100k only (jacobi, gauss_seidel) -> $OUT/split.tgz: the profile's newest
#              part for a short budget (`tests split` took 78 s with the install on an H100, session 22)
#   kprof / kprof1m / split1m   the rest of the profile stage one piece a stage (the kernel profile at 2.6k + 100k,
#              at 1M, the frame split at 1M), each its own tarball, for calls kept short: a machine taken back
#              mid-call returns nothing of that call
#   drag       bench.drag_pass at 2.6k / 100k / 1M: the drag's arithmetic now against before session 23 -> $OUT/drag.tgz
#   ab         bench.ab of the tree against .carry_ab's commits alone (carry .carry_ab), 2.6k / 100k / 1M, both
#              methods -> $OUT/ab.tgz (~115 s a version on an H100)
#   floor      bench.area_floor on CUDA (the floor's 1 and 2 passes: how close each holds, the frame cost at 2.6k /
#              100k / 1M) and bench.ab of the tree against .carry_ab's commits (carry .carry_ab) -> $OUT/floor.tgz
#   peers      bench.newton_peer (Newton's XPBD on our meshes and springs, beside our default path) and the CEO's two probes
#              (.baselines/pbd_probe.py, newton_probe.py on icospheres 4, 5, 7) -> $OUT/peers.tgz (session 19: 82 s + the probes)
#   forcepass  bench.force_pass at 2.6k / 100k / 1M: the force pass's 22 moment sums a block against the force itself
#              -> $OUT/forcepass.tgz
#   volumepass bench.volume_pass at 2.6k / 100k / 1M: the volume gather's two block sums as two tile sums or one -> $OUT/volumepass.tgz
#   layout     bench.spring_layout at 2.6k / 100k / 1M: the Jacobi spring pass's CSR rows against SELL-32 slices
#              (entries slot-major, a warp's loads one line) -> $OUT/layout.tgz; also notes whether Nsight Compute is there
#   facelayout bench.face_layout at 2.6k / 100k / 1M: the face-row gathers (normal, drag's loads) over CSR rows against
#              SELL-32 slices -> $OUT/facelayout.tgz
#   ncu        Nsight Compute's counters (--set full: speed of light, memory tables, occupancy, warp stalls) for bench.spring_layout's
#              csr and sliced passes at 1M (the first launches of each, outside and inside its graphs) -> $OUT/ncu.tgz
#              (its CSV in ncu/ncu_spring_layout.csv, bench.ncu_summary's table of it in ncu/summary.txt; a
#              counter-permission error shows in the CSV)
#   stability  python -m bench.stability --device cuda --quick --jobs N -> $OUT/stability.tgz (H200: 137 s with 8 jobs)
# Limits (s) and knobs from the environment: TEST_S, BENCH_S, BENCH_PART, BENCH_MIN, STAB_S, STAB_JOBS;
# pass BENCH_COMMIT=<sha of this checkout> too: the device copy's .git can be stale.
# Results come back under $OUT (at most 8 files), copied into bench/results/gpu by the caller.
set -uo pipefail
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
# ../shared does not travel: the real meshes come in .baselines/meshes
[ -d ../shared/meshes ] || { mkdir -p ../shared && ln -sfn "$PWD/.baselines/meshes" ../shared/meshes; }
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv > "$OUT/gpu.txt" 2>&1
# the profile stage's four pieces, each also a stage of its own (split: the frame split at 2.6k and 100k, both methods)
split_small() { timeout ${PROF_S:-200} python3 -m bench.frame_split --meshes icosphere:4,sphere:100000 \
  --methods jacobi,gauss_seidel --iterations 1,5,10,20 --no-charts --out "$1"; }
kprof_small() { timeout ${PROF_S:-200} python3 -m bench.kernel_profile --meshes icosphere:4,sphere:100000 --out "$1"; }
kprof_1m() { timeout ${PROF_S:-200} python3 -m bench.kernel_profile --meshes sphere:1000000 --methods jacobi:fused,gauss_seidel \
  --out "$1"; }
drag_gpu() { timeout ${PROF_S:-200} python3 -m bench.drag_pass --device cuda --meshes icosphere:4,sphere:100000,sphere:1000000 \
  --no-charts --out "$1"; }
split_1m() { timeout ${PROF_S:-200} python3 -m bench.frame_split --meshes sphere:1000000 --iterations 1,5,10,20 --rounds 1 \
  --no-charts --out "$1"; }
ab_gpu() { [ -d .carry_ab ] && timeout ${AB_S:-300} python3 -m bench.ab run --device cuda \
  --meshes icosphere:4,sphere:100000,sphere:1000000 --methods jacobi,gauss_seidel --rounds 2 --out "$1"; }
floor_gpu() { timeout ${PROF_S:-200} python3 -m bench.area_floor --device cuda --cost-meshes icosphere:4,sphere:100000,sphere:1000000 \
  --no-charts --out "$1"; ab_gpu "$1"; }
peers_gpu() { mkdir -p "$1"; timeout ${PEER_S:-240} python3 -m bench.newton_peer --device cuda \
  --meshes icosphere:4,icosphere:5,sphere:100000,icosphere:7,sphere:1000000 --out "$1"
  for p in pbd_probe newton_probe; do timeout ${PROBE_S:-120} python3 .baselines/$p.py cuda 4 5 7 > "$1/$p.log" 2>&1; done; }
forcepass_gpu() { timeout ${PROF_S:-200} python3 -m bench.force_pass --device cuda --out "$1"; }
layout_gpu() { { command -v ncu nsys; ls -d /usr/local/cuda*/bin /opt/nvidia/nsight* 2>&1; } > "$1.tools.txt" 2>&1
  timeout ${PROF_S:-200} python3 -m bench.spring_layout --device cuda --out "$1"; mv "$1.tools.txt" "$1/"; }
facelayout_gpu() { timeout ${PROF_S:-200} python3 -m bench.face_layout --device cuda --out "$1"; }
ncu_gpu() { mkdir -p "$1"; timeout ${NCU_S:-300} ncu --target-processes all --kernel-name "regex:plain_pass|sliced_pass" \
  --launch-count ${NCU_LAUNCHES:-4} --set full --csv --page details --log-file "$1/ncu_spring_layout.csv" \
  python3 -m bench.spring_layout --device cuda --meshes sphere:1000000 --rounds 1 --out "$1/bench" > "$1/bench.log" 2>&1
  python3 -m bench.ncu_summary "$1/ncu_spring_layout.csv" > "$1/summary.txt" 2>&1; }
volumepass_gpu() { timeout ${PROF_S:-200} python3 -m bench.volume_pass --device cuda --out "$1"; }
# packed NAME FN: FN writes into $OUT/NAME, logging to $OUT/NAME.log; both then go into $OUT/NAME.tgz and are
# removed ($OUT brings back 8 files at most)
packed() { "$2" "$OUT/$1" > "$OUT/$1.log" 2>&1; tar -C "$OUT" -czf "$OUT/$1.tgz" "$1" "$1.log" && rm -rf "$OUT/$1" "$OUT/$1.log"; }
# the tree these stages time, as the caller named it (the device copy's .git can be stale, so it can't be checked
# here): written to stages.txt, and refused when missing or not hex. Type the checkout's sha out: a made-up
# placeholder mislabelled session 28's H100 results
case "${BENCH_COMMIT:-}" in
  ""|*[!0-9a-f]*) echo "BENCH_COMMIT must be the checkout's sha (hex), got '${BENCH_COMMIT:-}'" | tee -a "$OUT/stages.txt"; exit 2 ;;
esac
echo "tree $BENCH_COMMIT: $*" >> "$OUT/stages.txt"
for stage in "$@"; do
  start=$(date +%s)
  case "$stage" in
    tests)
      BALLOON_TEST_DEVICE=cuda timeout ${TEST_S:-240} python3 -m pytest -q -rfEs test/test_solver_*.py \
        test/test_meshes.py::test_fibonacci_sphere_is_a_closed_outward_sphere > "$OUT/cuda_tests.log" 2>&1 ;;
    bench)
      timeout ${BENCH_S:-560} python3 -m bench ${BENCH_PART:-perf} --device cuda --budget-min "${BENCH_MIN:-8.5}" --no-charts \
        --out "$OUT/results" > "$OUT/bench.log" 2>&1
      tar -C "$OUT" -czf "$OUT/bench.tgz" results bench.log && rm -rf "$OUT/results" ;;
    profile)
      { kprof_small "$OUT/prof"; kprof_1m "$OUT/prof1m"; split_small "$OUT/split"; split_1m "$OUT/split1m"; } \
        > "$OUT/profile.log" 2>&1
      tar -C "$OUT" -czf "$OUT/profile.tgz" prof prof1m split split1m profile.log && rm -rf "$OUT/prof" "$OUT/prof1m" "$OUT/split" "$OUT/split1m" ;;
    split) packed split split_small ;;
    kprof) packed kprof kprof_small ;;
    kprof1m) packed kprof1m kprof_1m ;;
    split1m) packed split1m split_1m ;;
    drag) packed drag drag_gpu ;;
    ab) packed ab ab_gpu ;;
    floor) packed floor floor_gpu ;;
    peers) packed peers peers_gpu ;;
    forcepass) packed forcepass forcepass_gpu ;;
    volumepass) packed volumepass volumepass_gpu ;;
    layout) packed layout layout_gpu ;;
    ncu) packed ncu ncu_gpu ;;
    facelayout) packed facelayout facelayout_gpu ;;
    stability)
      timeout ${STAB_S:-560} python3 -m bench.stability --device cuda --quick --jobs ${STAB_JOBS:-8} --no-charts --out "$OUT/stab" \
        > "$OUT/stability.log" 2>&1
      tar -C "$OUT" -czf "$OUT/stability.tgz" stab stability.log && rm -rf "$OUT/stab" ;;
    *) echo "unknown stage $stage" >&2 ;;
  esac
  echo "stage $stage: $(( $(date +%s) - start )) s" | tee -a "$OUT/stages.txt"
done
