#!/usr/bin/env bash
# Several training runs on one GPU at once: their env-steps/s summed, for the layouts of a sweep (after the gpu-deps
# calls, tools/offline-gpu/README.md):
#
#   [LAYOUTS="3x16384 6x8192 15x4096"] [ITERS=20] [MPS=0|1] bash tools/offline-gpu/gpu_sweep.sh
#
# A layout NxE starts N `crossloco train` processes of E envs each (seeds 1..N, the default preset, the shipped
# synthetic clips) at once and waits for them; the layout's figure is the env steps of all runs over the window in
# which every run is past its third iteration and none has finished (benchmarks/sweep_rate.py: start-up, graph
# capture and a run alone on the card at either end are left out). The first run of
# the call compiles the kernels alone. MPS=1 runs every layout under CUDA MPS (tools/offline-gpu/gpu_mps.sh). Installs
# the checkout into /tmp/proj-sweep; needs .gpu-work/extra-site carried. Prints one line per layout.
set -uo pipefail
repo=$(pwd)
proj=/tmp/proj-sweep
export PYTHONUNBUFFERED=1
bash tools/offline-gpu/gpu_setup.sh $proj || exit 1
export PYTHONPATH=$proj:/tmp/gpu-site:$repo/.gpu-work/extra-site
source tools/offline-gpu/gpu_mps.sh  # MPS=1
ITERS=${ITERS:-20}  # enough that the window all runs share is long against their start-ups
train() {  # seed envs folder
  (cd /tmp && python3 -m crossloco.cli.main train --num-envs "$2" --device "${DEVICE:-cuda:0}" --iterations "$ITERS" --seed "$1" \
    --motions $proj/data/synthetic --out "$3" --quiet --overwrite) > "$3.log" 2>&1
}
[ -f /tmp/sweep-warm/metrics.csv ] || train 0 1024 /tmp/sweep-warm  # kernels into the cache, alone
for layout in ${LAYOUTS:-3x16384 6x8192 15x4096}; do
  n=${layout%x*}; envs=${layout#*x}; base=/tmp/sweep/$layout${MPS:+_mps$MPS}
  rm -rf "$base" && mkdir -p "$base"
  export OMP_NUM_THREADS=$(( $(nproc) / n > 0 ? $(nproc) / n : 1 ))
  t0=$(date +%s)
  for k in $(seq "$n"); do train "$k" "$envs" "$base/run$k" & done
  wait
  python3 -m benchmarks.sweep_rate "$layout" "$base"/run*/ && echo "  wall $(( $(date +%s) - t0 )) s"
done
