#!/usr/bin/env bash
# The methods of the paper's Table 1 trained side by side on one GPU, one resumable piece:
#
#   bash tools/offline-gpu/gpu_compare.sh MINUTES ITERATIONS [RUN...]
#
# A RUN is a preset (crossloco, crossloco-paper, r2h-only, task-only, deepmimic) or a variant NAME=PRESET[+KEY=VALUE...], whose
# KEY=VALUE pairs go to `crossloco train --set`, e.g. `wroot2=crossloco+env.reward.w_root=2.0` (an ablation sweep) or
# `crossloco_s2=crossloco+seed=2` (a second seed); `+motion.motions=FOLDER` gives one run its own clips (e.g. MOTIONS plus
# the synthetic spins) instead of MOTIONS, and `+motion.motions=ARCHIVE.tgz` a carried archive of them (relative to the
# checkout, CHECKOUT when the code runs from elsewhere), unpacked as MOTIONS_TGZ is. Below, "preset" means the run's NAME.
# Each run trains in its own process with the same env count, for ITERATIONS or until MINUTES after this script
# started, whichever comes first (a run started later, after the first one's compilation, gets what is left, so the
# call ends on time however many runs it starts); the policy files
# are taken at the last checkpoint iteration that every preset reached (SAVE_INTERVAL, 25), so all get the same
# budget. The GPU is shared between them. The first run starts alone until its first iteration is logged (it compiles
# the Warp kernels into the shared cache), then the others start; STAGGER=0 starts them all at once (a warm cache).
# Runs live in /tmp/runs/<preset> on the lent machine and resume there in the next call while the machine stays
# warm. Back to $OUT: results.tgz (metrics.csv, config.json,
# train.log, training.png per run) and the float16 policy files (<preset>.pt, for `crossloco eval --compare` here),
# packed three to a policies-K.tgz when there are more than six runs (a call returns at most 8 files). With EVAL=1 every
# policy is then evaluated on the GPU on all clips of MOTIONS (train and held-out), in parallel, into evals.tgz
# (<preset>/metrics.json, metrics.md, per_clip.csv; EVAL_EPISODES episodes per clip, default 1) and poses.tar.part-K (every <preset>/poses.npz, for the correct
# rate of `crossloco eval --compare` here: `cat poses.tar.part-* | tar x -C EVALS`; they hold human poses of the mocap:
# keep them in ignored folders); the policy files then stay on the machine in /tmp/policies (KEEP_POLICIES=1 returns them too, where
# the 8 files allow). ROBUST="RUN ..." then runs `crossloco robustness` on those policies (every perturbation, all clips)
# into robust.tgz (without poses). Motions: MOTIONS (a folder), else MOTIONS_TGZ (default .gpu-work/motions.tgz,
# carried) unpacked into a folder of its own (tools/offline-gpu/gpu_archives.sh). Env: NUM_ENVS (16384), DEVICE (cuda:0), RUNS (/tmp/runs), PYTHON (python3).
# On CUDA the processes share the GPU through CUDA MPS (one server, instead of time slices; MPS=0 turns it off), if the
# machine has nvidia-cuda-mps-control; the daemon is stopped at the end. MPS is the default: it was the fastest
# layout measured for 3, 6 and 15 runs, and few large runs share a card better than many small ones
# (benchmarks/RESULTS.md, 2026-12-23), hence 16,384 envs a run.
set -euo pipefail
minutes=$1; iterations=$2; shift 2
started=$(date +%s)
minutes_left() { awk -v m="$minutes" -v s="$started" -v now="$(date +%s)" 'BEGIN { l = m - (now - s) / 60; printf "%.3f", (l > 0.001 ? l : 0.001) }'; }
specs=("$@"); [ ${#specs[@]} -gt 0 ] || specs=(crossloco r2h-only task-only deepmimic)
presets=()  # the runs' names
for spec in "${specs[@]}"; do presets+=("${spec%%=*}"); done
device=${DEVICE:-cuda:0}; num_envs=${NUM_ENVS:-16384}; runs=${RUNS:-/tmp/runs}; out=${OUT:?OUT must name the output folder}
python=${PYTHON:-python3}
repo=$(pwd)
if [[ $device == cuda* ]]; then
  proj=${PROJ:-/tmp/proj}  # PROJ: where this code is installed (gpu_runs.sh: one folder per code archive)
  bash tools/offline-gpu/gpu_setup.sh "$proj"
  export PYTHONPATH=$proj:/tmp/gpu-site:$repo/.gpu-work/extra-site  # tqdm, tensorboardX (tools/offline-gpu/README.md)
fi
export PYTHONUNBUFFERED=1 OMP_NUM_THREADS=$(( $(nproc) / ${#presets[@]} > 0 ? $(nproc) / ${#presets[@]} : 1 ))
source tools/offline-gpu/gpu_archives.sh
motions=${MOTIONS:-$(motions_folder "${MOTIONS_TGZ:-.gpu-work/motions.tgz}")}
mkdir -p "$runs"
[[ $device != cuda* ]] || MPS=${MPS:-1}
source tools/offline-gpu/gpu_mps.sh  # MPS: 1 by default on CUDA (above)
cd /tmp  # the checkout's crossloco/ would shadow the installed package
pids=()
for spec in "${specs[@]}"; do
  p=${spec%%=*}; preset=$p; sets=()
  if [[ $spec == *=* ]]; then  # NAME=PRESET+KEY=VALUE+...
    IFS=+ read -r -a parts <<< "${spec#*=}"
    preset=${parts[0]}
    for kv in "${parts[@]:1}"; do
      if [[ $kv == motion.motions=*.tgz ]]; then  # a carried archive of the run's own clips, unpacked as MOTIONS_TGZ is
        a=${kv#motion.motions=}; [[ $a == /* ]] || a=${CHECKOUT:-$repo}/$a
        kv=motion.motions=$(motions_folder "$a")
      fi
      sets+=(--set "$kv")
    done
  fi
  where=(--motions "$motions")  # a run whose spec sets motion.motions trains on those clips instead
  [[ " ${sets[*]:-} " == *" motion.motions="* ]] && where=()
  run=$runs/$p; resume=()
  [ -f "$run/checkpoints/last.pt" ] && resume=(--resume)
  mkdir -p "$run"
  if [ -n "${CODE_ID:-}" ]; then  # which code archive a run started with; a resume with another one is said
    [ -f "$run/code_id" ] || echo "$CODE_ID" > "$run/code_id"
    [ "$(cat "$run/code_id")" = "$CODE_ID" ] || echo "gpu_compare: $p started with code $(cat "$run/code_id") and resumes with $CODE_ID"
  fi
  "$python" -m crossloco.cli.main train --preset "$preset" --device "$device" --num-envs "$num_envs" \
    --iterations "$iterations" --save-interval "${SAVE_INTERVAL:-25}" "${where[@]}" --out "$run" --max-minutes "$(minutes_left)" \
    "${resume[@]}" "${sets[@]}" >> "$run/train.log" 2>&1 &
  pids+=($!)
  if [ "${STAGGER:-1}" = 1 ] && [ ${#pids[@]} -eq 1 ] && [ ${#specs[@]} -gt 1 ]; then  # the first run compiles the kernels alone
    for _ in $(seq 240); do grep -q "^it " "$run/train.log" 2>/dev/null && break; kill -0 "${pids[0]}" 2>/dev/null || break; sleep 0.5; done
  fi
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
"$python" - "$runs" "$out" "${presets[@]}" <<'EOF'
# Equal budgets: every preset's policy file is taken at the same iteration, the last checkpoint all reached.
import csv, sys
from pathlib import Path
from crossloco.learn.checkpoint import load, save_policy
runs, out, presets = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:]
saved = {p: {int(f.stem[5:]) for f in (runs / p / "checkpoints").glob("ckpt_*.pt")} for p in presets}
# a time-limited stop saves off the SAVE_INTERVAL grid, so the common iteration is the last one all have saved
nonempty = [its for its in saved.values() if its]
common = max(set.intersection(*nonempty), default=None) if nonempty else None
keys = ["iteration", "env_steps", "wall_s", "steps_per_s", "acr", "rtr", "locomotion_distance", "episode_length_s", "upright_rate", "action_std"]
print(f"policies at iteration {common}\n{'preset':>10s} " + " ".join(f"{k:>12s}" for k in keys))
for p in presets:
    try:
        it = common
        rows = {int(r["iteration"]): r for r in csv.DictReader(open(runs / p / "metrics.csv"))}
        save_policy(load(runs / p / "checkpoints" / f"ckpt_{it:06d}.pt"), out / f"{p}.pt",
                    note=f"{p}, side-by-side comparison run, iteration {it}", half_weights=True)
    except Exception as exc:  # one failed preset must not hide the others
        print(f"{p:>10s} failed: {exc!r}")
        continue
    print(f"{p:>10s} " + " ".join(f"{float(rows[it].get(k) or 'nan'):12.4g}" for k in keys))
EOF
(cd "$runs" && tar czf "$out/results.tgz" --exclude=checkpoints --exclude=tensorboard "${presets[@]}")
if [ "${EVAL:-0}" = 1 ]; then  # every policy on every clip (train and held-out), in parallel on the GPU
  evals=/tmp/evals; mkdir -p "$evals"; epids=()
  # the checkout's current evaluation code (a resumed piece trains with the code the runs started with)
  rm -rf /tmp/proj-eval && (cd "$repo" && python3 -m pip install -q --no-deps --no-build-isolation --no-index --target /tmp/proj-eval . >/dev/null 2>&1)
  export PYTHONPATH=/tmp/proj-eval:/tmp/gpu-site:$repo/.gpu-work/extra-site
  for p in "${presets[@]}"; do
    [ -f "$out/$p.pt" ] || continue  # the policy at the common iteration (above)
    "$python" -m crossloco.cli.main eval "$out/$p.pt" --motions "$motions" --device "$device" --out "$evals/$p" \
      --episodes "${EVAL_EPISODES:-1}" > "$evals/$p.log" 2>&1 &
    epids+=($!)
  done
  for pid in "${epids[@]}"; do wait "$pid" || status=1; done
  # metrics without poses (small), and the poses (human poses of the mocap: keep them in ignored folders) in parts
  # under the 16 MiB a returned file may have
  (cd "$evals" && tar czf "$out/evals.tgz" --exclude=poses.npz . && tar cf /tmp/poses.tar $(find . -name poses.npz))
  split -b 15M -d -a 1 /tmp/poses.tar "$out/poses.tar.part-" && rm -f /tmp/poses.tar
  for p in "${presets[@]}"; do echo "--- eval $p"; tail -2 "$evals/$p.log"; done
fi
if [ -n "${ROBUST:-}" ]; then  # `crossloco robustness` for the runs named in ROBUST (space-separated), in parallel
  robust=/tmp/robust; mkdir -p "$robust"; rpids=()
  for p in $ROBUST; do
    [ -f "$out/$p.pt" ] || continue
    "$python" -m crossloco.cli.main robustness "$out/$p.pt" --motions "$motions" --device "$device" --out "$robust/$p" --quiet \
      > "$robust/$p.log" 2>&1 &
    rpids+=($!)
  done
  for pid in "${rpids[@]}"; do wait "$pid" || status=1; done
  (cd "$robust" && tar czf "$out/robust.tgz" --exclude=poses.npz .)
  for p in $ROBUST; do echo "--- robustness $p"; tail -14 "$robust/$p.log"; done
fi
if [ "${EVAL:-0}" = 1 ] && [ "${KEEP_POLICIES:-0}" != 1 ]; then  # at most 8 files come back: the evaluations win
  mkdir -p /tmp/policies && mv "$out"/*.pt /tmp/policies/
elif [ ${#presets[@]} -gt 6 ]; then  # at most 8 files come back from a call
  (cd "$out" && ls ./*.pt | split -l 3 - /tmp/policies- && for f in /tmp/policies-a?; do tar czf "${f#/tmp/}.tgz" $(cat "$f") && rm -f $(cat "$f") "$f"; done)
fi
for p in "${presets[@]}"; do echo "--- $p"; tail -3 "$runs/$p/train.log"; done
exit $status
