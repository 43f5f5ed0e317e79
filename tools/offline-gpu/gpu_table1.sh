#!/usr/bin/env bash
# One GPU call of the paper's Table 1 (tools/offline-gpu/README.md, "Procedure"; "Table 1 at 150M env steps" in its log):
# tools/offline-gpu/gpu_runs.sh with the table's runs, from the checkout on the lent machine after the dependency parts
# have arrived:
#
#   bash tools/offline-gpu/gpu_table1.sh PART SEED MINUTES [METHOD...]
#
# PART: the last dependency part's folder (e.g. .gpu/s40/part4; its take.sh unpacks all parts), or "-" when they are
# unpacked already. The code that trains is .gpu-work/src.tgz (a `git archive` of a commit, so the run is that
# commit's), unpacked to /tmp/src-<its checksum>; the motions are .gpu-work/motions_table.tgz (the training clips of ../shared/data),
# or MOTIONS_TGZ.
# METHOD: crossloco, crossloco-joint, r2h-only, task-only, deepmimic (default: all five), each at seed SEED, or at its
# own seed as METHOD:SEED (e.g. `task-only r2h-only:2` mixes one seed's missing method with the next seed), 16384
# envs, 382 iterations (150.2M env steps), for at most MINUTES in this call. The runs resume in /tmp/runs while the
# machine stays warm: call again at once with the same arguments. The policy files come back as policies.tgz;
# evaluate them on the CPU here, which gives the GPU's figures (docs/results/2026-12-17-cpu-eval/) and spends no
# device time (EVAL=1 EVAL_EPISODES=4 evaluates on the GPU instead, once every run has reached its iterations).
# SETS (e.g. +ppo.rollout_cuda_graph=false) is appended to every run's spec (KEY=VALUE pairs for `crossloco train
# --set`); give the same SETS to every call of one table.
set -euo pipefail
part=$1; seed=$2; minutes=$3; shift 3
methods=("$@"); [ ${#methods[@]} -gt 0 ] || methods=(crossloco crossloco-joint r2h-only task-only deepmimic)
specs=()
for entry in "${methods[@]}"; do
  m=${entry%%:*}; s=$seed; [ "$m" = "$entry" ] || s=${entry#*:}
  specs+=("${m//-/_}_s$s=$m+seed=$s${SETS:-}")
done
MOTIONS_TGZ=${MOTIONS_TGZ:-.gpu-work/motions_table.tgz} bash tools/offline-gpu/gpu_runs.sh "$part" "$minutes" "${ITERATIONS:-382}" "${specs[@]}"
