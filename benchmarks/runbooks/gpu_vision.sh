#!/usr/bin/env bash
# The vision presets' policies, trained on a GPU machine in one call: each network and expert on
# the GPU, its physics in native MuJoCo on the host's cores (--engine native), several runs side
# by side; then each policy through eval.py under the grasp offset it learnt with, and the
# offset sweep and the image ablation:
#   state     the vision preset with no image (env.render=false): a state-only policy
#   static    the vision preset with the static camera only
#   wrist     the vision preset as it is (the wrist camera)
#   both      the vision preset with both cameras stacked
#   wrist48   wrist at 48 x 48 pixels
# Evaluations per finished run (native MuJoCo, EVAL_THREADS threads each, side by side):
#   val       eval.py --split val                 (the choice is made here)
#   test      eval.py --unseen 200                (the test split, at the default offsets)
#   test_x0   --offset-scale 0, test_x2 --offset-scale 2 (the sweep)
#   blank     --image blank                       (does the policy read the image?)
# Everything lands in $OUT: one tar of runs/vision without checkpoints, the logs, summary.txt.
#   bash benchmarks/runbooks/gpu_vision.sh [SECONDS [RUN ...]]    (default 560, all five)
set -u
OUT=${OUT:-runs/gpu_out}
LIMIT=${1:-560}
shift || true
RUNS=${*:-state static wrist both wrist48}
EVALS=${EVALS:-val test test_x0 test_x2 blank}
TRAIN_THREADS=${TRAIN_THREADS:-3}
EVAL_THREADS=${EVAL_THREADS:-3}
mkdir -p "$OUT/logs" runs/vision
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export BRICKLAX_JAX_CACHE=${BRICKLAX_JAX_CACHE:-$PWD/runs/jax_cache}
S="$OUT/summary.txt"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader >> "$S" 2>&1
git log -1 --format='commit %h %s' >> "$S" 2>/dev/null

flags_of() {  # RUN -> its training flags
  case $1 in
    state) echo "--set env.render=false --set env.cameras=static" ;;
    static) echo "--set env.cameras=static" ;;
    wrist) echo "" ;;
    both) echo "--set env.cameras=both" ;;
    wrist48) echo "--image-size 48" ;;
    *) return 1 ;;
  esac
}
eval_flags() {  # EVAL -> its eval.py flags
  case $1 in
    val) echo "--split val" ;;
    test) echo "" ;;
    test_x0) echo "--offset-scale 0" ;;
    test_x2) echo "--offset-scale 2" ;;
    blank) echo "--image blank" ;;
    *) return 1 ;;
  esac
}

run() {  # NAME: train, then every evaluation of it side by side
  local name=$1 dir="runs/vision/$1" start=$SECONDS
  # shellcheck disable=SC2046
  python train.py --phase dagger --preset vision --engine native \
    --set env.native_threads="$TRAIN_THREADS" --run-dir "$dir" $(flags_of "$name") \
    > "$OUT/logs/train_$name.log" 2>&1
  echo "[$name] train exit $? after $((SECONDS - start)) s" >> "$S"
  local e pids=()
  for e in $EVALS; do
    # shellcheck disable=SC2046
    python eval.py --checkpoint "$dir" --unseen 200 --engine native --snapshots 0 \
      --set env.native_threads="$EVAL_THREADS" $(eval_flags "$e") \
      > "$OUT/logs/eval_${name}_$e.log" 2>&1 &
    pids+=($!)
  done
  wait "${pids[@]}"
  echo "[$name] evals done after $((SECONDS - start)) s" >> "$S"
}

for r in $RUNS; do
  flags_of "$r" > /dev/null || { echo "unknown run $r" >> "$S"; continue; }
  run "$r" &
done
while [ "$(jobs -r | wc -l)" -gt 0 ] && [ "$SECONDS" -lt "$LIMIT" ]; do sleep 5; done
echo "stopped waiting at $SECONDS s; running: $(jobs -r | wc -l)" >> "$S"
for f in "$OUT"/logs/eval_*.log; do
  [ -f "$f" ] || continue
  echo "== $(basename "$f" .log)" >> "$S"
  grep -h "^policy\|^strict (10\|^success (0.15\|^settled strict\|position error median" "$f" \
    >> "$S"
done
tar czf "$OUT/vision_runs.tgz" --exclude checkpoints -C runs vision 2>/dev/null
tar czf "$OUT/logs.tgz" -C "$OUT" logs 2>/dev/null
cat "$S"
