#!/usr/bin/env bash
# The precision issue's GPU half in one call, as much as fits in SECONDS:
#   gpu:             DAgger on the gpu preset (strict end rule), then eval.py --unseen 200, the
#                    precision diagnosis, and whole walls (eval.py --unseen 50 --full-wall --video 2)
#   gpu_paper_rule:  the same preset with the paper's end rule (the ablation), eval and diagnosis
#   sac:             SAC fine-tuning of gpu's policy (gpu preset: strict rule, precision reward),
#                    eval.py --unseen 200 and whole walls
#   baseline:        SAC from scratch at the same budget, eval.py --unseen 200
#   gpu_const:       the gpu preset as it is (a constant learning rate): DAgger, eval.py
#                    --unseen 200 on the test and the validation split, whole walls on 50
#                    unseen designs; no SAC
#   gpu_decay:       the same with the cosine decay to a tenth it had before
#   gpu_fast:        the same with the fast physics (--wall-contacts rigid --integrator
#                    implicitfast --substeps 4), judged by the evaluation env's full physics
#   gpu_seed1/2:     the gpu preset with --seed 1 / 2
# A run of those five kinds that a previous call left unfinished on the same warm machine is
# resumed from its checkpoint; one that is trained is evaluated only.
# The runs share the GPU (memory allocated on demand), so their wall-clocks are not a single
# run's, unless SERIAL=1: then the DAgger runs of those five kinds train one after another
# (each wall-clock its own), and their evaluations follow side by side. Logs and one tar per run
# (policy, metrics, configs, curves, reports, GIFs; no checkpoints) land in $OUT.
#   bash benchmarks/runbooks/gpu_precision.sh [SECONDS [RUN ...]]
#   SERIAL=1 bash benchmarks/runbooks/gpu_precision.sh 565 gpu_fast gpu_seed1
# stops waiting after SECONDS (default 560); RUNs among gpu_run (which starts sac after its
# DAgger), ablation, baseline, quick, gpu_const, gpu_decay, gpu_fast, gpu_seed1 and gpu_seed2
# (default: gpu_const gpu_decay)
set -u
OUT=${OUT:-runs/gpu_out}
LIMIT=${1:-560}
shift || true
RUNS=${*:-gpu_const gpu_decay}
mkdir -p "$OUT" runs
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export BRICKLAX_JAX_CACHE=${BRICKLAX_JAX_CACHE:-$PWD/runs/jax_cache}
S="$OUT/summary.txt"

pack() { tar czf "$OUT/$1.tgz" -C runs --exclude checkpoints "$1" 2>/dev/null; }
say() { echo "[$1] $2 at $SECONDS s" >> "$S"; }
diagnose() {
  python benchmarks/diagnose/precision_diagnosis.py --checkpoint "runs/$1" --unseen 50 \
    --episodes-per-design 6 --out "runs/$1/diagnosis"
}

sac_runs() {  # after gpu's DAgger
  { python train.py --phase sac --preset gpu --from runs/gpu --run-dir runs/sac && pack sac &&
    say sac trained && python eval.py --checkpoint runs/sac --unseen 200 && pack sac &&
    say sac evaluated &&
    python eval.py --checkpoint runs/sac --unseen 50 --full-wall --video 2 && pack sac
  } > "$OUT/sac.log" 2>&1
  say sac "exit $?"
}
gpu_run() {
  { python train.py --phase dagger --preset gpu --run-dir runs/gpu && pack gpu &&
    say gpu trained && { sac_runs & } &&
    python eval.py --checkpoint runs/gpu --unseen 200 && pack gpu && say gpu evaluated &&
    diagnose gpu && pack gpu &&
    python eval.py --checkpoint runs/gpu --unseen 50 --full-wall --video 2 && pack gpu
  } > "$OUT/gpu.log" 2>&1
  say gpu "exit $?"
}
ablation() {
  { python train.py --phase dagger --preset gpu --success paper --run-dir runs/gpu_paper_rule &&
    pack gpu_paper_rule && python eval.py --checkpoint runs/gpu_paper_rule --unseen 200 \
      --snapshots 0 && pack gpu_paper_rule && diagnose gpu_paper_rule && pack gpu_paper_rule
  } > "$OUT/gpu_paper_rule.log" 2>&1
  say gpu_paper_rule "exit $?"
}
quick() {  # the paper's budget (1,024 worlds, 1000 + 700 episodes, ~2 min on an H100) with the
  # strict end rule and the cosine decay, then the same budget under the paper's rule: the short
  # call for when too little device time is left for the gpu preset
  { python train.py --phase dagger --preset paper --success strict --set lr_final_fraction=0.1 \
      --run-dir runs/paper_strict && pack paper_strict && say paper_strict trained &&
    python eval.py --checkpoint runs/paper_strict --unseen 200 --snapshots 0 && pack paper_strict &&
    say paper_strict evaluated &&
    { { python train.py --phase dagger --preset paper --run-dir runs/paper_rule &&
        pack paper_rule && say paper_rule trained &&
        python eval.py --checkpoint runs/paper_rule --unseen 200 --snapshots 0 && pack paper_rule
      } > "$OUT/paper_rule.log" 2>&1; say paper_rule "exit $?"; } &
    diagnose paper_strict && pack paper_strict
  } > "$OUT/paper_strict.log" 2>&1
  say paper_strict "exit $?"
}
precision() {  # NAME TRAIN_FLAGS...: DAgger on the gpu preset (resumed or skipped when a
  # previous call got that far; killed at the time limit), eval.py --unseen 200 on the test
  # and the validation split, whole walls on 50 unseen designs; with TRAIN_ONLY=1 the DAgger
  # run alone
  local name=$1 start=$SECONDS; shift
  local train=(timeout -k 10 $((LIMIT - SECONDS)) python train.py --phase dagger --preset gpu
               --run-dir "runs/$name" "$@")
  if [ -d "runs/$name/policy_dagger" ]; then train=(true)
  elif [ -d "runs/$name/checkpoints/dagger" ]; then train+=(--resume); fi
  "${train[@]}" >> "$OUT/$name.log" 2>&1 || { say "$name" "train exit $?"; return; }
  [ "${train[0]}" = true ] || { pack "$name"; say "$name" "trained ($((SECONDS - start)) s)"; }
  [ "${TRAIN_ONLY:-0}" = 1 ] && return
  { python eval.py --checkpoint "runs/$name" --unseen 200 --snapshots 0 && pack "$name" &&
    say "$name" evaluated &&
    python eval.py --checkpoint "runs/$name" --unseen 200 --split val --snapshots 0 &&
    pack "$name" && say "$name" "val evaluated" &&
    python eval.py --checkpoint "runs/$name" --unseen 50 --full-wall --snapshots 0 &&
      pack "$name"
  } >> "$OUT/$name.log" 2>&1
  say "$name" "exit $?"
}
PRECISION_RUNS="gpu_const gpu_decay gpu_fast gpu_seed1 gpu_seed2"
gpu_const() { precision gpu_const; }
gpu_decay() { precision gpu_decay --set lr_final_fraction=0.1; }
gpu_fast() { precision gpu_fast --wall-contacts rigid --integrator implicitfast --substeps 4; }
gpu_seed1() { precision gpu_seed1 --seed 1; }
gpu_seed2() { precision gpu_seed2 --seed 2; }
baseline() {
  { python train.py --phase sac --preset gpu --baseline --run-dir runs/baseline &&
    python eval.py --checkpoint runs/baseline --unseen 200 --snapshots 0 && pack baseline
  } > "$OUT/baseline.log" 2>&1
  say baseline "exit $?"
}

nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$S"
python -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__)" \
  >> "$S" 2>&1
busy() {  # python processes of this script still running (the bracket keeps grep off itself)
  grep -lE "[t]rain\.py|[e]val\.py|[p]recision_diagnosis" /proc/[0-9]*/cmdline 2>/dev/null | wc -l
}
if [ "${SERIAL:-0}" = 1 ]; then  # the DAgger runs one after another, then all side by side
  for r in $RUNS; do
    case " $PRECISION_RUNS " in *" $r "*) TRAIN_ONLY=1 "$r" ;; esac
  done
fi
for r in $RUNS; do "$r" & done
sleep 30
while [ "$(busy)" -gt 0 ] && [ "$SECONDS" -lt "$LIMIT" ]; do sleep 5; done
say all "stopped waiting, $(busy) still running"
for r in gpu gpu_paper_rule sac baseline paper_strict paper_rule $PRECISION_RUNS; do pack "$r"; done
grep -H "done:\|^success (0.15\|^strict (10\|^settled strict\|^position error median\|walls completed" \
  "$OUT"/*.log >> "$S"
cat "$S"
