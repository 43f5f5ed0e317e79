#!/usr/bin/env bash
# The rollout replayed as one CUDA graph against the eager rollout, on one GPU, after the gpu-deps calls (tools/offline-gpu/README.md):
#
#   [ENVS=16384] [ITERS=15] bash tools/offline-gpu/gpu_rollout_graph.sh
#
# Installs the checkout into /tmp/proj-graph (its own folder: /tmp/proj may hold another commit's code), then
#  1. the CUDA tests of the graphs (tests/test_cuda_graph.py; the graphed rollout against an eager runner of one seed);
#  2. two training runs at ENVS envs, ITERS iterations, seed 1, on the shipped synthetic clips, the rollout eager and
#     then graphed (ppo.rollout_cuda_graph), on the same card one after the other; per run the mean steps/s and
#     rollout / PPO seconds per iteration over the iterations after the third, and reward and ACR at the last one;
#  3. with BREAKDOWN=1, the PPO update at ENVS envs by part (benchmarks/bench_update.py --breakdown).
# Needs .gpu-work/extra-site (tqdm, tensorboardX) carried. Returns $OUT/rollout_graph.tgz (metrics.csv and logs).
set -uo pipefail
repo=$(pwd)
proj=/tmp/proj-graph
ENVS=${ENVS:-16384}
ITERS=${ITERS:-15}
export PYTHONUNBUFFERED=1
bash tools/offline-gpu/gpu_setup.sh $proj || exit 1
cp -r benchmarks $proj/
export PYTHONPATH=$proj:/tmp/gpu-site:$repo/.gpu-work/extra-site
rm -rf /tmp/graph-tests && mkdir -p /tmp/graph-tests && cp -r tests /tmp/graph-tests/
(cd /tmp/graph-tests && timeout 300 python3 -m pytest -q -p no:cacheprovider -rs -x tests/test_cuda_graph.py 2>&1 | tail -25)
mkdir -p /tmp/graph-runs
for mode in false true; do
  run=/tmp/graph-runs/graph_$mode
  rm -rf "$run"
  (cd /tmp && timeout 240 python3 -m crossloco.cli.main train --num-envs "$ENVS" --device cuda:0 --iterations "$ITERS" --seed 1 \
    --motions $proj/data/synthetic --out "$run" --quiet --set ppo.rollout_cuda_graph=$mode) > "$run.log" 2>&1
  echo "rollout_cuda_graph=$mode: rc=$? $(tail -2 "$run.log" | head -1 | cut -c1-160)"
done
python3 - <<'PY'
import csv, statistics as st
for mode in ("false", "true"):
    try:
        rows = list(csv.DictReader(open(f"/tmp/graph-runs/graph_{mode}/metrics.csv")))
    except OSError as e:
        print(mode, "no metrics:", e); continue
    late = rows[3:] or rows
    f = lambda k: st.mean(float(r[k]) for r in late)
    print(f"rollout_cuda_graph={mode}: {len(rows)} it, steps/s {f('steps_per_s'):,.0f}, rollout {f('t_rollout_s')*1e3:.1f} ms, "
          f"ppo {f('t_ppo_s')*1e3:.1f} ms, mapper {f('t_mapper_s')*1e3:.1f} ms; last reward {float(rows[-1]['reward']):+.4f} "
          f"ACR {float(rows[-1]['acr']):.4f}")
PY
if [ "${BREAKDOWN:-0}" = 1 ]; then
  (cd $proj && timeout 200 python3 -m benchmarks.bench_update --device cuda:0 --num-envs "$ENVS" --repeats 2 --breakdown \
    --quiet --out /tmp/bench_update 2>&1 | grep -v "^WARN" | tail -22)
fi
(cd /tmp/graph-runs && tar czf "$OUT/rollout_graph.tgz" --exclude=checkpoints --exclude=tensorboard .)
