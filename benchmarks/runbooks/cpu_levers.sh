#!/usr/bin/env bash
# The precision levers of the exact cell's five-layer recipe (`--preset exact` at 24 px, the
# five-layer encoder and 96 updates a chunk: the cpu preset until 2026-12-24, which trained
# pretrained/dagger_exact), one after another on this machine's CPU: each lever
# trains DAgger into runs/levers/<name> and is judged by `eval.py --unseen 200` (3,600 unseen
# episodes, physics contacts, settling). Logs land in runs/levers/<name>.log.
#   bash benchmarks/runbooks/cpu_levers.sh LEVER [LEVER ...]
# LEVERs: no_decay, no_tool, px32, budget30 (1.6x the preset's episodes and updates, ~30 min),
# budget60 (3.2x), worlds1024 (the paper preset's shape: 1,024 worlds, so 1,000 + 1,500
# episodes are ~10 DAgger iterations instead of ~150, with about the same number of updates),
# sac_paper and sac_precision (SAC on the cpu preset from runs/cpu's DAgger policy with that
# reward), baseline (SAC from scratch at the cpu SAC budget), it<N> (runs/cpu's DAgger policy at
# its kept checkpoint N, benchmarks/diagnose/policy_at_step.py), diagnosis
# (benchmarks/diagnose/precision_diagnosis.py on the DAgger policies of runs/cpu and no_decay:
# where the error is left).
set -u
ROOT=runs/levers
mkdir -p "$ROOT"
export PYTHONUNBUFFERED=1

dagger() {  # name, then train.py's extra arguments
  local name=$1; shift
  python train.py --phase dagger --preset exact --image-size 24 --set encoder=cnn5 \
    --set updates_per_chunk=96 --run-dir "$ROOT/$name" "$@" &&
    python eval.py --checkpoint "$ROOT/$name" --unseen 200 --snapshots 0
}
sac_from_cpu() {  # name, reward: fine-tune runs/cpu's DAgger policy
  python train.py --phase sac --preset exact --from runs/cpu --run-dir "$ROOT/$1" --reward "$2" &&
    python eval.py --checkpoint "$ROOT/$1" --unseen 200 --snapshots 0
}

for lever in "$@"; do
  start=$SECONDS
  case $lever in
    no_decay) dagger no_decay --set lr_final_fraction=1.0 ;;
    no_tool) dagger no_tool --set tool_features=false ;;
    px32) dagger px32 --image-size 32 ;;
    budget30) dagger budget30 --bc-episodes 1600 --dagger-episodes 2400 ;;
    budget60) dagger budget60 --bc-episodes 3200 --dagger-episodes 4800 ;;
    worlds1024) dagger worlds1024 --worlds 1024 --set updates_per_chunk=1600 \
      --set dataset_capacity=131072 ;;
    sac_paper) sac_from_cpu sac_paper paper ;;
    sac_precision) sac_from_cpu sac_precision precision ;;
    baseline)
      python train.py --phase sac --baseline --run-dir "$ROOT/baseline" &&
        python eval.py --checkpoint "$ROOT/baseline" --unseen 200 --snapshots 0 ;;
    it[0-9]*)
      python benchmarks/diagnose/policy_at_step.py runs/cpu "${lever#it}" "$ROOT/cpu_$lever" &&
        python eval.py --checkpoint "$ROOT/cpu_$lever" --unseen 200 --snapshots 0 ;;
    diagnosis)  # the DAgger policies of runs/cpu (decay) and of no_decay
      python benchmarks/diagnose/precision_diagnosis.py --checkpoint runs/cpu/policy_dagger \
        --unseen 50 --episodes-per-design 6 --out runs/cpu/diagnosis_dagger &&
        python benchmarks/diagnose/precision_diagnosis.py --checkpoint "$ROOT/no_decay" \
          --unseen 50 --episodes-per-design 6 --out "$ROOT/no_decay/diagnosis" ;;
    *) echo "unknown lever $lever" >&2; exit 2 ;;
  esac > "$ROOT/$lever.log" 2>&1
  echo "[$lever] exit $? after $((SECONDS - start)) s" | tee -a "$ROOT/summary.txt"
done
