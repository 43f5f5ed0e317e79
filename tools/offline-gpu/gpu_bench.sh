#!/usr/bin/env bash
# The CUDA benchmarks in one device call (after the three gpu-deps calls, see tools/offline-gpu/README.md):
#   [LIMIT_S=420] [WHAT="rewards iteration step observations"] [BENCH_ARGS=--no-compile] bash tools/offline-gpu/gpu_bench.sh
#   -> $OUT/bench.tgz (*.md, *.json), $OUT/bench.log and the printed tables
# WHAT runs in order (the targets' measurements first), each under what is left of LIMIT_S seconds; one archive
# comes back because a call returns at most 8 files, and the tables finished before the limit come back in it.
# Reward and observation kernels at 1k..256k envs with the measured copy bandwidth, the env step at 1k..16k,
# one training iteration broken down at 1k..16k with peak GPU memory per env.
set -uo pipefail
bash tools/offline-gpu/gpu_setup.sh || exit 1
export PYTHONPATH=/tmp/proj:/tmp/gpu-site PYTHONUNBUFFERED=1
repo=$(pwd)
cd /tmp  # the checkout's crossloco/ would shadow the installed package
# the default motions live in data/synthetic beside the package; tests/ holds the reward benchmark's references
cp -r "$repo/benchmarks" "$repo/data" "$repo/tests" /tmp/proj/
mkdir -p /tmp/bench
deadline=$(( $(date +%s) + ${LIMIT_S:-420} ))
rc=0
for what in ${WHAT:-rewards iteration step observations}; do
  left=$(( deadline - $(date +%s) ))
  [ "$left" -gt 5 ] || { echo "gpu_bench: no time left for $what" | tee -a "$OUT/bench.log"; rc=124; break; }
  (cd /tmp/proj && timeout "$left" python3 -m benchmarks "$what" --device cuda:0 --out /tmp/bench ${BENCH_ARGS:-}) 2>&1 \
    | grep -v "iterations limit\|disable the print" | tee -a "$OUT/bench.log" | tail -40 || rc=$?
done
tar czf "$OUT/bench.tgz" -C /tmp bench
exit $rc
