#!/usr/bin/env bash
# The default preset's DAgger recipe (the vision cell, three layers on 24 px), trained on a GPU
# machine: its network and expert on the GPU,
# its physics in native MuJoCo on the host's cores (--engine native), several runs side by side:
#   seed0 seed1 seed2   the default preset (README's `python train.py --phase dagger`), seeds
#                       0, 1, 2: the spread between training seeds
#   no_tool             the default preset without the tool features (dagger.tool_features=false)
# Each run packs its run directory without checkpoints into $OUT/<name>.tgz; the evaluations
# (eval.py --split val / --unseen 200) run afterwards wherever the policies land. A run that a
# previous call left unfinished on the same warm machine is resumed; a finished one is skipped.
#   bash benchmarks/runbooks/gpu_seeds.sh [SECONDS [RUN ...]]    (default 550, all four)
set -u
OUT=${OUT:-runs/gpu_out}
LIMIT=${1:-550}
shift || true
RUNS=${*:-seed0 seed1 seed2 no_tool}
mkdir -p "$OUT" runs/seeds
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export BRICKLAX_JAX_CACHE=${BRICKLAX_JAX_CACHE:-$PWD/runs/jax_cache}
S="$OUT/seeds_summary.txt"

train() {  # NAME TRAIN_FLAGS...
  local name=$1; shift
  local cmd=(python train.py --phase dagger --engine native --set env.native_threads=3
             --run-dir "runs/seeds/$name" "$@")
  if [ -d "runs/seeds/$name/policy_dagger" ]; then cmd=(true)
  elif [ -d "runs/seeds/$name/checkpoints/dagger" ]; then cmd+=(--resume); fi
  local start=$SECONDS
  "${cmd[@]}" >> "$OUT/seeds_$name.log" 2>&1
  local rc=$?
  tar czf "$OUT/seeds_$name.tgz" -C runs/seeds --exclude checkpoints "$name" 2>/dev/null
  echo "[$name] exit $rc after $((SECONDS - start)) s" >> "$S"
}
pids=()
for r in $RUNS; do
  case $r in
    seed[0-9]*) train "$r" --seed "${r#seed}" & ;;
    no_tool) train no_tool --set tool_features=false & ;;
    *) echo "unknown run $r" >&2; continue ;;
  esac
  pids+=($!)
done
alive() { local n=0 p; for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && n=$((n + 1)); done
  echo $n; }
while [ "$(alive)" -gt 0 ] && [ "$SECONDS" -lt "$LIMIT" ]; do sleep 5; done
for r in $RUNS; do
  tar czf "$OUT/seeds_$r.tgz" -C runs/seeds --exclude checkpoints "$r" 2>/dev/null
  grep -h "done:\|it .*episodes" "$OUT/seeds_$r.log" 2>/dev/null | tail -1 | sed "s/^/[$r] /" >> "$S"
done
cat "$S"
