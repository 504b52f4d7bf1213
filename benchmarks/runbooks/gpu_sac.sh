#!/usr/bin/env bash
# SAC in one GPU call, from the DAgger run in runs/DAGGER (carried to the machine): fine-tuning
# (gpu preset: strict end rule, precision reward) and SAC from scratch at the same budget side
# by side on one GPU, then eval.py --unseen 200 for both, and whole walls
# (eval.py --unseen 50 --full-wall --video 2) for the DAgger and the fine-tuned policy.
#   bash benchmarks/runbooks/gpu_sac.sh DAGGER [SECONDS]    # e.g. gpu 560
# Logs and one tar per run (no checkpoints) land in $OUT.
set -u
OUT=${OUT:-runs/gpu_out}
DAGGER=${1:-gpu}
LIMIT=${2:-560}
mkdir -p "$OUT" runs
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_MEM_FRACTION=0.3
export JAX_COMPILATION_CACHE_DIR=/tmp/bricklax_jax_cache

pack() { tar czf "$OUT/$1.tgz" -C runs --exclude checkpoints "$1" 2>/dev/null; }

finetune() {
  { python train.py --phase sac --preset gpu --from "runs/$DAGGER" --run-dir runs/sac &&
    pack sac && python eval.py --checkpoint runs/sac --unseen 200 && pack sac &&
    python eval.py --checkpoint runs/sac --unseen 50 --full-wall --video 2 && pack sac
  } > "$OUT/sac.log" 2>&1
  echo "[sac] exit $? at $SECONDS s" >> "$OUT/summary.txt"
}
baseline() {
  { python train.py --phase sac --preset gpu --baseline --run-dir runs/baseline &&
    python eval.py --checkpoint runs/baseline --unseen 200 --snapshots 0 && pack baseline
  } > "$OUT/baseline.log" 2>&1
  echo "[baseline] exit $? at $SECONDS s" >> "$OUT/summary.txt"
}
walls() {
  { python eval.py --checkpoint "runs/$DAGGER" --unseen 50 --full-wall --video 2 &&
    pack "$DAGGER"
  } > "$OUT/walls_dagger.log" 2>&1
  echo "[walls $DAGGER] exit $? at $SECONDS s" >> "$OUT/summary.txt"
}

nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$OUT/summary.txt"
finetune & baseline & walls &
while [ "$(jobs -r | wc -l)" -gt 0 ] && [ "$SECONDS" -lt "$LIMIT" ]; do sleep 5; done
echo "stopped waiting at $SECONDS s; running: $(jobs -r | wc -l)" >> "$OUT/summary.txt"
pack sac; pack baseline; pack "$DAGGER"
grep -h "success (0.15\|strict (10\|settled strict\|position error median\|walls completed\|done" \
  "$OUT"/*.log | tail -40 >> "$OUT/summary.txt"
cat "$OUT/summary.txt"
