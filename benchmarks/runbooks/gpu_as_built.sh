#!/usr/bin/env bash
# The wall as built on one GPU machine in one call, as much as fits in SECONDS:
#   1. DAgger with --preset as_built (the vision recipe: native physics on the host's cores, the
#      network and the expert on the GPU) with seeds 0, 1, 2 side by side (each wall-clock is
#      then a shared machine's, not a run's own);
#   2. meanwhile, the shipped pretrained/dagger_vision judged in the as-built cell (what a
#      policy that lays to the drawing does there) and the wall-shift check of the expert and of
#      that policy;
#   3. then each seed's eval.py --unseen 200 on the test and the validation split (MJX on the
#      GPU), seed 0 with each camera shuffled and both, and seed 0's wall-shift check.
# Logs, the summary and one tar of the run directories (policies, configs, reports; no
# checkpoints) land in $OUT.
#   bash benchmarks/runbooks/gpu_as_built.sh [SECONDS]    (default 550)
#   LEVERS=1 bash benchmarks/runbooks/gpu_as_built.sh [SECONDS]: instead, the levers, seed 0,
#      side by side: the privileged auxiliary head (aux: --set aux_weight=1), and that with
#      64 px images (aux64); each one's eval.py --unseen 200 on the validation and the test
#      split and its wall-shift check
set -u
OUT=${OUT:-runs/gpu_out}
LIMIT=${1:-550}
mkdir -p "$OUT" runs/ab
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export BRICKLAX_JAX_CACHE=${BRICKLAX_JAX_CACHE:-$PWD/runs/jax_cache}
L=${LOGS:-/tmp/ab_logs}  # the logs, packed into one tar (a call returns at most eight files)
mkdir -p "$L"
S="$OUT/summary.txt"
say() { echo "[$1] $2 at $SECONDS s" >> "$S"; }

train() {  # SEED
  python train.py --phase dagger --preset as_built --seed "$1" --engine native \
    --set env.native_threads=4 --run-dir "runs/ab/s$1" > "$L/train_s$1.log" 2>&1
  say "s$1" "trained, exit $?"
}
evaluate() {  # NAME ARGS...
  local name=$1; shift
  python eval.py --worlds 1024 "$@" > "$L/eval_$name.log" 2>&1
  say "$name" "evaluated, exit $?"
}
shift_check() {  # NAME ARGS...
  local name=$1; shift
  python benchmarks/diagnose/wall_shift.py --worlds 1024 --out "runs/ab/shift_$name" "$@" \
    > "$L/shift_$name.log" 2>&1
  say "shift_$name" "exit $?"
}
pack() { tar czf "$OUT/runs_ab.tgz" -C runs --exclude checkpoints ab 2>/dev/null; }

lever() {  # NAME FLAGS...
  local name=$1; shift
  python train.py --phase dagger --preset as_built --engine native --set env.native_threads=7 \
    --run-dir "runs/ab/$name" "$@" > "$L/train_$name.log" 2>&1
  say "$name" "trained, exit $?"
  evaluate "${name}_val" --checkpoint "runs/ab/$name" --unseen 200 --split val &
  evaluate "${name}_test" --checkpoint "runs/ab/$name" --unseen 200 &
  shift_check "$name" --checkpoint "runs/ab/$name" --unseen 20 &
  wait
}
if [ "${LEVERS:-0}" = 1 ]; then
  lever aux --set aux_weight=1.0 &
  lever aux64 --set aux_weight=1.0 --set env.image_height=64 --set env.image_width=64 &
  while [ "$(jobs -rp | wc -l)" -gt 0 ] && [ "$SECONDS" -lt "$LIMIT" ]; do sleep 5; done
  say all "stopped waiting, $(jobs -rp | wc -l) still running"
  pack
  for f in "$L"/eval_*.log "$L"/shift_*.log; do
    echo "== $f"; grep -A22 "^ *all " "$f" | head -22; grep "^| [xy] " "$f"
  done > "$OUT/tables.txt" 2>/dev/null
  tar czf "$OUT/logs.tgz" -C "$L" . 2>/dev/null
  cat "$S" "$OUT/tables.txt"
  exit 0
fi

pids=()
for s in 0 1 2; do train "$s" & pids+=($!); done
{ evaluate vision_as_built --checkpoint pretrained/dagger_vision --uncertainty as_built \
    --unseen 200 --out runs/ab/vision_as_built/report.json
  shift_check expert --unseen 20
  shift_check vision --checkpoint pretrained/dagger_vision --unseen 20; } &
pids+=($!)
for p in "${pids[@]:0:3}"; do wait "$p"; done
say all "trained"
for s in 0 1 2; do
  evaluate "s${s}_test" --checkpoint "runs/ab/s$s" --unseen 200 &
  evaluate "s${s}_val" --checkpoint "runs/ab/s$s" --unseen 200 --split val &
done
evaluate s0_wrist_shuffled --checkpoint runs/ab/s0 --unseen 200 --image wrist=shuffled &
evaluate s0_static_shuffled --checkpoint runs/ab/s0 --unseen 200 --image static=shuffled &
evaluate s0_both_shuffled --checkpoint runs/ab/s0 --unseen 200 --image shuffled &
shift_check s0 --checkpoint runs/ab/s0 --unseen 20 &
while [ "$(jobs -rp | wc -l)" -gt 0 ] && [ "$SECONDS" -lt "$LIMIT" ]; do sleep 5; done
say all "stopped waiting, $(jobs -rp | wc -l) still running"
pack
grep -h "strict (10 mm\|settled strict\|position error median\|slope\|^| [xy] " \
  "$L"/eval_*.log "$L"/shift_*.log >> "$S" 2>/dev/null
for f in "$L"/eval_*.log "$L"/shift_*.log; do
  echo "== $f"; grep -A22 "^ *all " "$f" | head -22; grep "^| [xy] " "$f"
done > "$OUT/tables.txt" 2>/dev/null
tar czf "$OUT/logs.tgz" -C "$L" . 2>/dev/null
cat "$S"
