#!/usr/bin/env bash
# The vision presets' policies, trained on a GPU machine in one call: each network and expert on
# the GPU, its physics in native MuJoCo on the host's cores (--engine native), several runs side
# by side; then each policy through eval.py under the grasp offset it learnt with, and the
# offset sweep and the image ablation:
# (the vision preset's budget is 2,000 + 4,000 episodes; the runs of the offset table used the
# cpu preset's 1,000 + 1,500: SHORT="--set bc_episodes=1000 --set dagger_episodes=1500")
#   state     the vision preset with no image (env.render=false): a state-only policy
#   static    the vision preset with the static camera only
#   wrist     the vision preset with the wrist camera only
#   both      the vision preset as it is (both cameras stacked)
#   wrist48   wrist at 48 x 48 pixels
#   both48, both64          both cameras at 48 or 64 pixels
#   both_long               both cameras, 2,000 + 4,000 episodes (2.4 times the budget)
#   gpu_both                --preset vision_gpu with both cameras (MJX, 2,048 worlds, 64 px)
#   expert    no training: the privileged expert (MJX on the GPU), offsets x0, x1, x2
#   sac_NAME  SAC fine-tuning (--preset vision) of runs/vision/NAME's DAgger policy (carried or
#             trained before), then its evaluations
#   walls_NAME                whole walls of runs/vision/NAME on 50 unseen designs
# Evaluations per finished run (native MuJoCo, EVAL_THREADS threads each), in two waves:
#   first     val (eval.py --split val: the choice is made here), test (eval.py --unseen 200,
#             the test split at the default offsets)
#   then      blank (--image blank: does the policy read the image?), x0 (--offset-scale 0),
#             x2 (--offset-scale 2): the sweep
# Everything lands in $OUT as two files: summary.txt (every evaluation's main lines) and
# vision.tgz (runs/vision without checkpoints, and every log).
#   bash benchmarks/runbooks/gpu_vision.sh [SECONDS [RUN ...]]
#       (default 560: expert state static wrist both)
set -u
OUT=${OUT:-runs/gpu_out}
LIMIT=${1:-560}
shift || true
RUNS=${*:-expert state static wrist both}
FIRST=${FIRST:-val test}
THEN=${THEN:-blank x0 x2}
TRAIN_THREADS=${TRAIN_THREADS:-3}
EVAL_THREADS=${EVAL_THREADS:-2}
LOGS=runs/vision/logs
mkdir -p "$OUT" "$LOGS"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export BRICKLAX_JAX_CACHE=${BRICKLAX_JAX_CACHE:-$PWD/runs/jax_cache}
S="$OUT/summary.txt"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader >> "$S" 2>&1
python -c "import jax, mujoco, flax; print('jax', jax.__version__, 'mujoco', mujoco.__version__,
'flax', flax.__version__)" >> "$S" 2>&1

flags_of() {  # RUN -> its training flags
  case $1 in
    state) echo "--set env.render=false --set env.cameras=static" ;;
    static) echo "--set env.cameras=static" ;;
    wrist) echo "--set env.cameras=wrist" ;;
    both) echo "" ;;
    wrist48) echo "--set env.cameras=wrist --image-size 48" ;;
    both48) echo "--image-size 48" ;;
    both64) echo "--image-size 64" ;;
    both_long) echo "--set bc_episodes=2000 --set dagger_episodes=4000" ;;  # the preset now
    gpu_both) echo "--preset vision_gpu --engine mjx" ;;
    *) return 1 ;;
  esac
}
eval_flags() {  # EVAL -> its eval.py flags
  case $1 in
    val) echo "--split val" ;;
    test) echo "" ;;
    x0) echo "--offset-scale 0" ;;
    x2) echo "--offset-scale 2" ;;
    blank) echo "--image blank" ;;
    *) return 1 ;;
  esac
}

evals() {  # NAME EVAL...: side by side
  local name=$1 e pids=()
  shift
  for e in "$@"; do
    # shellcheck disable=SC2046
    python eval.py --checkpoint "runs/vision/$name" --unseen 200 --engine native --snapshots 0 \
      --set env.native_threads="$EVAL_THREADS" $(eval_flags "$e") \
      --out "runs/vision/$name/eval/$e.json" > "$LOGS/eval_${name}_$e.log" 2>&1 &
    pids+=($!)
  done
  wait "${pids[@]}"
}

run() {  # NAME: train, then its evaluations
  local name=$1 start=$SECONDS
  # shellcheck disable=SC2046
  python train.py --phase dagger --preset vision --engine native \
    --set env.native_threads="$TRAIN_THREADS" --run-dir "runs/vision/$name" ${SHORT:-} \
    $(flags_of "$name") \
    > "$LOGS/train_$name.log" 2>&1
  echo "[$name] train exit $? after $((SECONDS - start)) s" >> "$S"
  # shellcheck disable=SC2086
  evals "$name" $FIRST
  echo "[$name] $FIRST done after $((SECONDS - start)) s" >> "$S"
  # shellcheck disable=SC2086
  evals "$name" $THEN
  echo "[$name] $THEN done after $((SECONDS - start)) s" >> "$S"
}

expert() {  # the privileged expert on MJX (GPU) at offsets x0, x1, x2, one after another
  local x
  for x in 1 0 2; do
    python eval.py --policy expert --uncertainty default --offset-scale "$x" --unseen 200 \
      --engine mjx --snapshots 0 --out "runs/vision/expert/x$x.json" \
      > "$LOGS/eval_expert_x$x.log" 2>&1
    echo "[expert x$x] exit $? at $SECONDS s" >> "$S"
  done
}

sac() {  # NAME: fine-tune runs/vision/NAME with SAC, then evaluate
  local name=$1 start=$SECONDS
  python train.py --phase sac --preset vision --engine native --set env.native_threads="$TRAIN_THREADS" \
    --from "runs/vision/$name" --run-dir "runs/vision/sac_$name" > "$LOGS/train_sac_$name.log" 2>&1
  echo "[sac_$name] train exit $? after $((SECONDS - start)) s" >> "$S"
  # shellcheck disable=SC2086
  evals "sac_$name" $FIRST
  echo "[sac_$name] $FIRST done after $((SECONDS - start)) s" >> "$S"
}

walls() {  # NAME: whole walls on 50 unseen designs
  python eval.py --checkpoint "runs/vision/$1" --unseen 50 --full-wall --engine native \
    --snapshots 0 --set env.native_threads="$EVAL_THREADS" \
    --out "runs/vision/$1/eval/walls.json" > "$LOGS/eval_$1_walls.log" 2>&1
  echo "[walls_$1] exit $? at $SECONDS s" >> "$S"
}

for r in $RUNS; do
  if [ "$r" = expert ]; then expert & continue; fi
  case $r in
    sac_*) sac "${r#sac_}" & continue ;;
    walls_*) walls "${r#walls_}" & continue ;;
  esac
  flags_of "$r" > /dev/null || { echo "unknown run $r" >> "$S"; continue; }
  run "$r" &
done
while [ "$(jobs -r | wc -l)" -gt 0 ] && [ "$SECONDS" -lt "$LIMIT" ]; do sleep 5; done
echo "stopped waiting at $SECONDS s; running: $(jobs -r | wc -l)" >> "$S"
for f in "$LOGS"/eval_*.log; do
  [ -f "$f" ] || continue
  echo "== $(basename "$f" .log)" >> "$S"
  grep -h "^policy\|^success (0.15\|^strict (10\|^settled strict\|^collision\|^timeout\|position error median\|^walls" \
    "$f" >> "$S"
done
for f in "$LOGS"/train_*.log; do
  echo "== $(basename "$f" .log): $(grep -h "done:" "$f" | tail -1)" >> "$S"
done
tar czf "$OUT/vision.tgz" --exclude checkpoints -C runs vision 2>/dev/null
cat "$S"
