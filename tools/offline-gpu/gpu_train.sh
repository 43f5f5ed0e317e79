#!/usr/bin/env bash
# One piece of a GPU training run on the lent machine (see benchmarks/RESULTS.md, "Training on the H100").
#
#   [MOTIONS=DIR] bash tools/offline-gpu/gpu_train.sh MINUTES [extra crossloco-train options]
#
# Needs /tmp/gpu-site (../shared/tools/gpu-deps) and .gpu-work/motions.tgz (the local mocap, packed here
# from ../shared/data; never committed). Resumes from a checkpoint split in 3 pieces (as this script
# returns it), carried as .gpu-work/ck1..ck3 in one call after the dependency parts (tools/offline-gpu/README.md). Writes the run's logs, metrics and the split
# checkpoint to $OUT.
set -euo pipefail
minutes=$1; shift
repo=$(pwd)
bash tools/offline-gpu/gpu_setup.sh
# TensorBoard events need tensorboardX, which the image lacks: .gpu-work/tb-site (tools/offline-gpu/README.md), carried or left in /tmp
tb=""
for d in /tmp/tb-site "$repo/.gpu-work/tb-site"; do if [ -d "$d/tensorboardX" ]; then tb=":$d"; break; fi; done
export PYTHONPATH=/tmp/proj:/tmp/gpu-site$tb PYTHONUNBUFFERED=1
source tools/offline-gpu/gpu_archives.sh  # MOTIONS=$PWD/data/synthetic trains on the shipped clips
motions=${MOTIONS:-$(motions_folder .gpu-work/motions.tgz)}
run=/tmp/run
resume=()
# checkpoint pieces may come over several calls (each call's carry limit): earlier calls leave theirs in /tmp/ckpt
mkdir -p /tmp/ckpt && cp .gpu-work/ck*/ckpt.part-* /tmp/ckpt/ 2>/dev/null || true
if ls /tmp/ckpt/ckpt.part-* >/dev/null 2>&1; then
  mkdir -p $run/checkpoints
  cat /tmp/ckpt/ckpt.part-* > $run/checkpoints/last.pt
  rm -f /tmp/ckpt/ckpt.part-*  # used once: a later piece on this warm machine resumes from its own checkpoint
  cp .gpu-work/metrics.csv $run/ 2>/dev/null || true
  resume=(--resume)
elif [ -f $run/checkpoints/last.pt ]; then
  resume=(--resume)  # the previous piece ran on this (still warm) machine
fi
cd /tmp  # the checkout's crossloco/ would shadow the installed package (kernels/ and cli/ map into it)
python3 -m crossloco.cli.main train --device cuda:0 --motions "$motions" --out $run --max-minutes "$minutes" \
  "${resume[@]}" "$@" 2>&1 | tee "$OUT/train.log"
cp $run/metrics.csv $run/config.json "$OUT/"
cp $run/training.png "$OUT/" 2>/dev/null || true
if [ -d $run/tensorboard ]; then tar -C $run -czf "$OUT/tensorboard.tgz" tensorboard; fi
split -n 3 -d -a 1 $run/checkpoints/last.pt "$OUT/ckpt.part-"  # 3 pieces: one rides with each deps part
python3 - <<EOF
import csv
rows = list(csv.DictReader(open("$run/metrics.csv")))
keys = ["iteration", "env_steps", "steps_per_s", "acr", "rtr", "locomotion_distance", "episode_length_s", "upright_rate", "loss_r2h",
        "t_rollout_s", "t_ppo_s", "t_mapper_s"]
print(" ".join(f"{k:>12s}" for k in keys))
for r in rows[:: max(1, len(rows) // 12)] + rows[-1:]:
    print(" ".join(f"{float(r.get(k) or 'nan'):12.4g}" for k in keys))
EOF
