#!/usr/bin/env bash
# Why 2,048 MJX worlds place worse than 64 native ones in the vision cell, in one call: DAgger
# runs of --preset vision_gpu with one setting changed each, trained one after another (each
# wall-clock its own: nothing else runs on the GPU meanwhile), then every trained run's
# eval.py --unseen 200 on the validation split (the choice), then the test split, runs side by side:
#   vg64      --preset vision_gpu as it is (64 px, 2,048 worlds, 1,500 updates a chunk)
#   vg32      32 px images (the vision preset's size)
#   vg32w512  32 px, 512 worlds and 375 updates a chunk (the same updates per env step, four
#             times as many policy versions in the DAgger rollouts)
#   vg32cap   32 px, the dataset ring cut to 65,536 rows (the vision preset's: fresher data)
#   vg32s1    32 px, seed 1
#   ab32      --preset as_built_gpu at 32 px (the wall as built)
#   vgs1, vgs2  --preset vision_gpu as it is, seed 1 / 2
# EARLY=1 starts each run's evaluations as soon as it has trained, beside the next training
# (whose wall-clock is then a shared GPU's). PARALLEL=1 trains all runs side by side (for their
# accuracy, not their wall-clocks), each stopped at LIMIT - RESERVE, then evaluates them.
# A run is started only while at least RESERVE seconds (default 150) are left for the
# evaluations; a run cut by the limit is not evaluated. Logs, the summary and one tar of the run
# directories (policies, configs, metrics, reports; no checkpoints) land in $OUT.
#   bash benchmarks/runbooks/gpu_vision_gap.sh [SECONDS [RUN ...]]   (default 560: vg32 vg64)
set -u
OUT=${OUT:-runs/gpu_out}
LIMIT=${1:-560}
shift || true
RUNS=${*:-vg32 vg64}
RESERVE=${RESERVE:-150}
mkdir -p "$OUT" runs/vg
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export BRICKLAX_JAX_CACHE=${BRICKLAX_JAX_CACHE:-$PWD/runs/jax_cache}
L=/tmp/vg_logs
mkdir -p "$L"
S="$OUT/summary.txt"
say() { echo "[$1] $2 at $SECONDS s" >> "$S"; }
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader >> "$S" 2>&1
python -c "import jax, mujoco; from mujoco import mjx; print('jax', jax.__version__, 'mujoco',
mujoco.__version__, 'mjx', mjx.__version__ if hasattr(mjx, '__version__') else '?')" >> "$S" 2>&1
git rev-parse --short HEAD >> "$S" 2>/dev/null

flags_of() {  # RUN -> its train.py flags
  case $1 in
    vg64) echo "--preset vision_gpu" ;;
    vg32) echo "--preset vision_gpu --image-size 32" ;;
    vg32w512) echo "--preset vision_gpu --image-size 32 --worlds 512 --set updates_per_chunk=375" ;;
    vg32cap) echo "--preset vision_gpu --image-size 32 --set dataset_capacity=65536" ;;
    vg32s1) echo "--preset vision_gpu --image-size 32 --seed 1" ;;
    ab32) echo "--preset as_built_gpu --image-size 32" ;;
    vgs1) echo "--preset vision_gpu --seed 1" ;;
    vgs2) echo "--preset vision_gpu --seed 2" ;;
    *) return 1 ;;
  esac
}

evaluate() {  # RUN: its validation, then its test evaluation, in the background (one at a time
  # a run: six MJX evaluations side by side did not finish in 184 s, three took about 77 s each)
  { python eval.py --checkpoint "runs/vg/$1" --unseen 200 --split val --snapshots 0 \
      --out "runs/vg/$1/eval/val.json" > "$L/eval_${1}_val.log" 2>&1
    python eval.py --checkpoint "runs/vg/$1" --unseen 200 --snapshots 0 \
      --out "runs/vg/$1/eval/test.json" > "$L/eval_${1}_test.log" 2>&1; } &
}
train_one() {  # RUN SECONDS: train it within SECONDS; exit 0 when trained
  local start=$SECONDS rc
  # shellcheck disable=SC2046
  timeout -k 10 "$2" python train.py --phase dagger $(flags_of "$1") --engine mjx \
    --run-dir "runs/vg/$1" > "$L/train_$1.log" 2>&1
  rc=$?
  say "$1" "train exit $rc after $((SECONDS - start)) s"
  return $rc
}
trained=()
if [ "${PARALLEL:-0}" = 1 ]; then
  for r in $RUNS; do
    flags_of "$r" > /dev/null || { say "$r" "unknown run"; continue; }
    { train_one "$r" $((LIMIT - SECONDS - RESERVE)) && evaluate "$r"; wait; } &
  done
  RUNS=""
fi
for r in $RUNS; do
  flags_of "$r" > /dev/null || { say "$r" "unknown run"; continue; }
  left=$((LIMIT - SECONDS - RESERVE))
  [ "$left" -gt 60 ] || { say "$r" "not started: ${left} s left before the evaluations"; continue; }
  train_one "$r" "$left" || continue
  if [ "${EARLY:-0}" = 1 ]; then evaluate "$r"; else trained+=("$r"); fi
done
for r in "${trained[@]}"; do evaluate "$r"; done
while [ "$(jobs -rp | wc -l)" -gt 0 ] && [ "$SECONDS" -lt "$LIMIT" ]; do sleep 3; done
say all "stopped waiting, $(jobs -rp | wc -l) still running"
for f in "$L"/train_*.log; do echo "== $(basename "$f" .log): $(grep -h "done:" "$f" | tail -1)" >> "$S"; done
for f in "$L"/eval_*.log; do
  echo "== $(basename "$f" .log)" >> "$S"
  grep -h "^success (0.15\|^strict (10\|^settled strict\|position error median\|^eval" "$f" >> "$S"
done
tar czf "$OUT/vg.tgz" --exclude checkpoints --exclude '*.npz' -C runs vg -C /tmp vg_logs 2>/dev/null
cat "$S"
