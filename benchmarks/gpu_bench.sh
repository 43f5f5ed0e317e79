#!/usr/bin/env bash
# All CUDA benchmarks of issue 7 in one device call (after the three gpu-deps calls, see gpu_train.sh):
#   [LIMIT_S=420] bash benchmarks/gpu_bench.sh   -> $OUT/bench.tgz (*.md, *.json), $OUT/bench.log, printed tables
# (one archive: a call returns at most 8 files; the tables written before LIMIT_S still come back)
# Reward and observation kernels at 1k..256k envs with the measured copy bandwidth, the env step at 1k..16k,
# one training iteration broken down at 1k..16k with peak GPU memory per env.
set -euo pipefail
bash benchmarks/gpu_setup.sh
export PYTHONPATH=/tmp/proj:/tmp/gpu-site PYTHONUNBUFFERED=1
repo=$(pwd)
cd /tmp  # the checkout's crossloco/ would shadow the installed package
cp -r "$repo/benchmarks" "$repo/data" /tmp/proj/  # the default motions live in data/synthetic beside the package
rc=0
(cd /tmp/proj && timeout "${LIMIT_S:-420}" python3 -m benchmarks all --device cuda:0 --out /tmp/bench) 2>&1 \
  | grep -v "iterations limit\|disable the print" | tee "$OUT/bench.log" | tail -60 || rc=$?
tar czf "$OUT/bench.tgz" -C /tmp bench
exit $rc
