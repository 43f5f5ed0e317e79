#!/usr/bin/env bash
# One GPU call of the robust runs (tools/offline-gpu/README.md, "Procedure" and "Next visits"): tools/offline-gpu/gpu_runs.sh with the
# variants below, each measured against `dr` (its absence) at an equal budget, on the clips a shipped policy may
# train on (.gpu-work/motions_ship.tgz: CMU, Bandai Namco, synthetic; MOTIONS_TGZ names another path, e.g. a copy an
# earlier call left in /tmp when the tree leaves no room to carry it beside the code), from the checkout after the
# dependency parts:
#
#   bash tools/offline-gpu/gpu_robust.sh PART SEED MINUTES [VARIANT...]
#   bash tools/offline-gpu/gpu_robust.sh --list [VARIANT...]      # the runs' specs, nothing run
#
# VARIANT: a name of the table below (default: dr privileged history), at seed SEED, or at its own seed as
# VARIANT:SEED (e.g. `dr:2 privileged:2`), on the robot ROBOT (aliengo by default) or its own as ROBOT/VARIANT
# (e.g. `go2/all:2`, so one call trains both robots side by side); a run of another robot than the Aliengo is named
# ROBOT_VARIANT_sSEED. 16384 envs, 763 iterations (300.0M env steps) each unless ITERATIONS says otherwise, for at most MINUTES
# in this call; the runs resume in /tmp/runs while the machine stays warm, so call again at once with the same
# arguments. The policy files come back as policies.tgz: evaluate them here with `crossloco robustness POLICY
# --motions HELDOUT --episodes 4` and compare with `crossloco robustness --compare`.
set -euo pipefail
declare -A VARIANTS=(
  [plain]="crossloco"                                                  # the shipped policies' recipe
  [dr]="crossloco-dr"                                                  # domain randomisation, the base of the rest
  [privileged]="crossloco-dr+network.privileged_critic=true"           # an asymmetric critic
  [history]="crossloco-dr+env.s_r_history=3"                           # the last 3 steps' s_r in the actor's input
  [curriculum]="crossloco-dr+env.randomization.curriculum_iterations=200"
  [augment]="crossloco-dr+motion.mirror=true+motion.speed_scales=[0.8,1.25]"
  [fast]="crossloco-dr+motion.mirror=true+motion.speed_scales=[1.25,1.5]"  # the running speeds of the unseen falls
  [boost]="crossloco-dr+motion.fast_turn_boost=3"                      # starts before fast turns, 4 times as often
  [pushes]="crossloco-dr+env.randomization.push_interval_s=[2,5]"      # as often as the robustness table's
)
VARIANTS[all]=crossloco-dr  # every variant's settings together, `augment`'s speeds rather than `fast`'s
for v in privileged history curriculum augment boost pushes; do VARIANTS[all]+=${VARIANTS[$v]#crossloco-dr}; done
VARIANTS[all_push15]=${VARIANTS[all]}+env.randomization.push_velocity=[0.0,1.5]  # pushes past the table's 1 m/s
# one addition with only the additions about pushes: the push schedule, the curriculum, pushes to 1.5 m/s;
# the s_r history (alone the best root tracking), the clip augmentations (alone the best held-out and unseen-motion rows)
push_side=${VARIANTS[pushes]#crossloco-dr}${VARIANTS[curriculum]#crossloco-dr}+env.randomization.push_velocity=[0.0,1.5]
VARIANTS[history_push15]=${VARIANTS[history]}$push_side
VARIANTS[augment_push15]=${VARIANTS[augment]}$push_side
list=0
if [ "${1:-}" = --list ]; then list=1; shift; part=-; seed=1; minutes=0; else part=$1; seed=$2; minutes=$3; shift 3; fi
chosen=("$@"); [ ${#chosen[@]} -gt 0 ] || chosen=(dr privileged history)
specs=()
for entry in "${chosen[@]}"; do
  robot=${ROBOT:-aliengo}; [[ $entry != */* ]] || { robot=${entry%%/*}; entry=${entry#*/}; }
  prefix=; robot_set=
  [ "$robot" = aliengo ] || { prefix=${robot}_; robot_set=+env.robot=$robot; }
  v=${entry%%:*}; s=$seed; [ "$v" = "$entry" ] || s=${entry#*:}
  [ -n "${VARIANTS[$v]:-}" ] || { echo "gpu_robust: no variant '$v' (one of: ${!VARIANTS[*]})"; exit 2; }
  specs+=("$prefix${v}_s$s=${VARIANTS[$v]}$robot_set+seed=$s")
done
if [ $list = 1 ]; then printf '%s\n' "${specs[@]}"; exit 0; fi
MOTIONS_TGZ=${MOTIONS_TGZ:-.gpu-work/motions_ship.tgz} bash tools/offline-gpu/gpu_runs.sh "$part" "$minutes" "${ITERATIONS:-763}" "${specs[@]}"
