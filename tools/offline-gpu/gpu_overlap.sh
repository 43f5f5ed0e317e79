#!/usr/bin/env bash
# The training iteration before and after a change, on one GPU (after the three gpu-deps calls, tools/offline-gpu/README.md):
#   [ENVS=16384] [ITERS=30] [WHAT="bench train" | "ops train" | ...] bash tools/offline-gpu/gpu_overlap.sh NAME=TGZ[,SET=VALUE] ...
# e.g. old=.gpu-work/old.tgz new=.gpu-work/new.tgz new:seq=.gpu-work/new.tgz,mapper.overlap_rollout=False
# TGZ is a `git archive` of the code to run (crossloco kernels cli assets benchmarks data pyproject.toml README.md
# tests). Per version: the iteration benchmark at ENVS envs, with WHAT=ops the graphed rollout's device time
# (benchmarks/rollout_ops.py --device), then a training run of ITERS iterations at ENVS envs
# on the shipped synthetic clips, seed 1 (its metrics.csv is the learning curve to compare). A variant BASE:TAG
# reuses BASE's install, skips the benchmark and passes `--set SET=VALUE` to its training run.
# -> $OUT/overlap.tgz (bench_*/ and run_*/metrics.csv, logs) and a table of steps/s per version.
set -uo pipefail
export PYTHONUNBUFFERED=1
repo=$(pwd)
ENVS=${ENVS:-16384}
ITERS=${ITERS:-30}
mkdir -p /tmp/overlap
for spec in "$@"; do
  name=${spec%%=*}; rest=${spec#*=}
  tgz=${rest%%,*}; set_arg=""
  [ "$tgz" != "$rest" ] && set_arg="--set ${rest#*,}"
  base=${name%%:*}
  src=/tmp/src_$base proj=/tmp/proj_$base
  if [ ! -d "$proj/crossloco" ]; then
    rm -rf "$src" && mkdir -p "$src" && tar -xzf "$repo/$tgz" -C "$src" || { echo "gpu_overlap: cannot unpack $tgz"; exit 1; }
    (cd "$src" && PYTHONPATH=/tmp/gpu-site python3 -m pip install -q --no-deps --no-build-isolation --no-index --target "$proj" . \
      >/dev/null 2>&1) || { echo "gpu_overlap: install of $name failed"; exit 1; }
    cp -r "$src/benchmarks" "$src/data" "$proj/"
    [ -d "$src/tests" ] && cp -r "$src/tests" "$proj/"
  fi
  export PYTHONPATH=$proj:/tmp/gpu-site:$repo/.gpu-work/extra-site
  for what in ${WHAT:-bench train}; do
    if [ "$what" = bench ] && [ "$name" = "$base" ]; then
      (cd "$proj" && python3 -m benchmarks iteration --device "${DEVICE:-cuda:0}" --step-sizes "$ENVS" --out "/tmp/overlap/bench_$name" --quiet) 2>&1 \
        | grep -v "iterations limit\|disable the print" | tail -15 | tee "/tmp/overlap/bench_$name.log"
    elif [ "$what" = ops ] && [ "$name" = "$base" ]; then  # the graphed rollout against its env steps, kernel by kernel
      (cd "$proj" && python3 -m benchmarks.rollout_ops --device "${DEVICE:-cuda:0}" --num-envs "$ENVS" --top 8) 2>&1 \
        | grep -v "UserWarning\|_warn_once" | tail -14 | tee "/tmp/overlap/ops_$name.log"
    elif [ "$what" = train ]; then
      tag=${name//:/_}
      (cd /tmp && python3 -m crossloco.cli.main train --num-envs "$ENVS" --device "${DEVICE:-cuda:0}" --iterations "$ITERS" --seed 1 \
        --out "/tmp/overlap/run_$tag" --quiet $set_arg) > "/tmp/overlap/train_$tag.log" 2>&1
      echo "train $name: rc=$? $(tail -1 /tmp/overlap/run_$tag/metrics.csv 2>/dev/null | cut -c1-80)"
    fi
  done
done
tar czf "$OUT/overlap.tgz" -C /tmp --exclude=checkpoints overlap  # the checkpoints are over the return limit
echo "version | mean steps/s over iterations 6..$ITERS | t_rollout_s | t_ppo_s | t_mapper_s"
for f in /tmp/overlap/run_*/metrics.csv; do
  python3 - "$f" <<'EOF'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))[5:]
m = lambda k: sum(float(r[k]) for r in rows) / max(len(rows), 1)
print(f"{sys.argv[1].split('/')[-2]} | {m('steps_per_s'):,.0f} | {m('t_rollout_s'):.3f} | {m('t_ppo_s'):.3f} | {m('t_mapper_s'):.3f}")
EOF
done
