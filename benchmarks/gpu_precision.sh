#!/usr/bin/env bash
# The precision runs in one GPU call: DAgger on the gpu preset (strict end rule) and on the same
# preset with the paper's end rule, side by side on one GPU (each with 45% of its memory), then
# eval.py --unseen 200 and benchmarks/precision_diagnosis.py for both. Logs and one tar per run
# (policy, metrics, configs, curves, reports; no checkpoints) land in $OUT.
#   bash benchmarks/gpu_precision.sh [SECONDS]    # stop waiting after SECONDS (default 560)
# The two runs share the GPU, so their wall-clocks are not a single run's.
set -u
OUT=${OUT:-runs/gpu_out}
LIMIT=${1:-560}
mkdir -p "$OUT" runs
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_MEM_FRACTION=0.45
export JAX_COMPILATION_CACHE_DIR=/tmp/bricklax_jax_cache

pack() {  # the run's small outputs, into $OUT/NAME.tgz
  tar czf "$OUT/$1.tgz" -C runs --exclude checkpoints "$1" 2>/dev/null
}

pipeline() {  # NAME, then train.py flags
  local name=$1; shift
  { python train.py --phase dagger --run-dir "runs/$name" "$@" && pack "$name" &&
    python eval.py --checkpoint "runs/$name" --unseen 200 && pack "$name" &&
    python benchmarks/precision_diagnosis.py --checkpoint "runs/$name" --unseen 50 \
      --episodes-per-design 6 --out "runs/$name/diagnosis" && pack "$name"
  } > "$OUT/$name.log" 2>&1
  echo "[$name] exit $? at $SECONDS s" >> "$OUT/summary.txt"
}

nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$OUT/summary.txt"
python -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices())" >> "$OUT/summary.txt" 2>&1
git rev-parse HEAD >> "$OUT/summary.txt" 2>/dev/null
pipeline gpu --preset gpu &
pipeline gpu_paper_rule --preset gpu --success paper &
while [ "$(jobs -r | wc -l)" -gt 0 ] && [ "$SECONDS" -lt "$LIMIT" ]; do sleep 5; done
echo "stopped waiting at $SECONDS s; running: $(jobs -r | wc -l)" >> "$OUT/summary.txt"
pack gpu; pack gpu_paper_rule
grep -h "^\[dagger\] it\|success (0.15\|strict (10\|position error median\|done" \
  "$OUT"/gpu*.log | tail -40 >> "$OUT/summary.txt"
cat "$OUT/summary.txt"
