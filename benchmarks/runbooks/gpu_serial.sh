#!/usr/bin/env bash
# DAgger runs of the gpu preset one after another, so that each run's wall-clock is its own
# (gpu_precision.sh runs them side by side), then their evaluations side by side:
# eval.py --unseen 200 (test split), --split val, and whole walls on 50 unseen designs.
#   bash benchmarks/runbooks/gpu_serial.sh [SECONDS [RUN ...]]
# RUNs, trained in the order given (default: fast seed1):
#   fast    the fast physics: --wall-contacts rigid --integrator implicitfast --substeps 4
#           (the brick a rigid part of the gripper, 4 x 10 ms implicitfast); judged by the
#           evaluation env's physics wall contacts like every other run
#   seed1   the gpu preset as it is, --seed 1 (the preset's spread between training seeds)
#   seed2   the same, --seed 2
#   preset  the gpu preset as it is (seed 0)
# Stops waiting after SECONDS (default 570): what has finished is packed into one tar per run
# (policy, metrics, config, curves, reports; no checkpoints) under $OUT, with summary.txt.
set -u
OUT=${OUT:-runs/gpu_out}
LIMIT=${1:-570}
shift || true
RUNS=${*:-fast seed1}
mkdir -p "$OUT" runs
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export BRICKLAX_JAX_CACHE=${BRICKLAX_JAX_CACHE:-$PWD/runs/jax_cache}
S="$OUT/summary.txt"

flags() {
  case $1 in
    fast) echo "--wall-contacts rigid --integrator implicitfast --substeps 4" ;;
    seed1) echo "--seed 1" ;;
    seed2) echo "--seed 2" ;;
    preset) echo "" ;;
    *) echo "unknown run $1" >&2; return 2 ;;
  esac
}
pack() { tar czf "$OUT/$1.tgz" -C runs --exclude checkpoints "$1" 2>/dev/null; }
evaluate() {  # the three evaluations of one trained run, one after another
  local name=$1 start=$SECONDS
  { python eval.py --checkpoint "runs/$name" --unseen 200 --snapshots 0 && pack "$name" &&
    echo "[$name] test evaluated at $SECONDS s ($((SECONDS - start)) s)" >> "$S" &&
    python eval.py --checkpoint "runs/$name" --unseen 200 --split val --snapshots 0 &&
    pack "$name" && echo "[$name] val evaluated at $SECONDS s" >> "$S" &&
    python eval.py --checkpoint "runs/$name" --unseen 50 --full-wall --snapshots 0 &&
    pack "$name"
  } >> "$OUT/$name.log" 2>&1
  echo "[$name] evaluations exit $? at $SECONDS s" >> "$S"
}

{
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
  python -c "import jax, mujoco, flax, optax; print('jax', jax.__version__, 'mujoco',
mujoco.__version__, 'flax', flax.__version__, 'optax', optax.__version__)"
} > "$S" 2>&1
for r in $RUNS; do flags "$r" > /dev/null || exit 2; done
for r in $RUNS; do
  start=$SECONDS
  # shellcheck disable=SC2046 - the flags are words
  timeout -k 10 $((LIMIT - SECONDS)) python train.py --phase dagger --preset gpu \
    --run-dir "runs/$r" $(flags "$r") > "$OUT/$r.log" 2>&1
  echo "[$r] train exit $? after $((SECONDS - start)) s (at $SECONDS s)" >> "$S"
  pack "$r"
done
for r in $RUNS; do
  [ -d "runs/$r/policy_dagger" ] && { evaluate "$r" & }
done
while [ -n "$(jobs -r)" ] && [ "$SECONDS" -lt "$LIMIT" ]; do sleep 3; done
echo "[all] stopped waiting at $SECONDS s, $(jobs -r | wc -l) still running" >> "$S"
for r in $RUNS; do pack "$r"; done
grep -H "done:\|^success (0.15\|^strict (10\|^settled strict\|^position error median\|walls completed\|split" \
  "$OUT"/*.log >> "$S"
cat "$S"
