#!/usr/bin/env bash
# Residual SAC fine-tuning of a DAgger policy (PARENT, default pretrained/dagger_vision, with its
# SAC preset PRESET, default vision) on this machine's CPU, judged by paired
# evaluations against its parent on the same episodes (eval.py --compare): each seed trains
# `python train.py --phase sac --preset vision` into runs/residual/s<seed> and is evaluated on
# the validation split at the default offsets and at twice them; the parent's evaluations are
# made once. Logs: runs/residual/*.log; the paired tables: runs/residual/paired_*.txt.
#   bash benchmarks/runbooks/cpu_residual.sh [SEED ...]          (default: 0 1 2)
#   TEST=1 bash benchmarks/runbooks/cpu_residual.sh 0             (also the test split, once)
#   EXTRA="--set episodes=5000" bash benchmarks/runbooks/cpu_residual.sh 0   (train.py flags)
#   PARENT=pretrained/dagger_cpu PRESET=cpu ROOT=runs/residual_cpu bash benchmarks/runbooks/cpu_residual.sh
set -u
ROOT=${ROOT:-runs/residual}
PARENT=${PARENT:-pretrained/dagger_vision}
PRESET=${PRESET:-vision}
mkdir -p "$ROOT"
export PYTHONUNBUFFERED=1
SEEDS=${*:-0 1 2}

evaluate() {  # checkpoint, name, eval.py flags
  local ckpt=$1 name=$2; shift 2
  [ -f "$ROOT/eval/$name/report.json" ] ||
    python eval.py --checkpoint "$ckpt" --unseen 200 --snapshots 0 "$@" \
      --out "$ROOT/eval/$name/report.json" > "$ROOT/eval_$name.log" 2>&1
}
pair() {  # parent's name, child's name
  python eval.py --compare "$ROOT/eval/$1/report.json" "$ROOT/eval/$2/report.json" \
    > "$ROOT/paired_$2.txt" 2>&1
  tail -6 "$ROOT/paired_$2.txt"
}

evaluate "$PARENT" parent_val --split val
evaluate "$PARENT" parent_val_x2 --split val --offset-scale 2
[ "${TEST:-0}" = 1 ] && evaluate "$PARENT" parent_test
for seed in $SEEDS; do
  start=$SECONDS
  run="$ROOT/s$seed"
  python train.py --phase sac --preset "$PRESET" --from "$PARENT" --run-dir "$run" \
    --seed "$seed" --overwrite ${EXTRA:-} > "$ROOT/s$seed.log" 2>&1 || { tail -3 "$ROOT/s$seed.log"; continue; }
  echo "seed $seed trained in $((SECONDS - start)) s"
  evaluate "$run" "s${seed}_val" --split val && pair parent_val "s${seed}_val"
  evaluate "$run" "s${seed}_val_x2" --split val --offset-scale 2 && pair parent_val_x2 "s${seed}_val_x2"
  [ "${TEST:-0}" = 1 ] && evaluate "$run" "s${seed}_test" && pair parent_test "s${seed}_test"
done
