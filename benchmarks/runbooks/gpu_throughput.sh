#!/usr/bin/env bash
# Issue 28's GPU half in one call: env steps per second of the batched MJX env against the
# world count for three variants, and where one env step's time goes at 16,384 worlds.
#
# The GPU command (from the repository root; everything ends within SECONDS, default 540):
#   OUT=$OUT bash benchmarks/runbooks/gpu_throughput.sh 540
#
# It runs benchmarks/env_throughput.py --worlds 256 1024 4096 16384 32768 --steps 20
# --variants V1 V2 V3 as one process per (worlds, variant) row, so that each row's peak GPU
# memory is its own:
#   V1 kinematic+image+policy-bf16+reach                the default training physics, the
#                                                       64 x 64 image and the bfloat16 policy
#   V2 rigid+image+policy-bf16+implicit+sub4+reach      the fast physics
#   V3 kinematic+image+policy-bf16+implicit+sub4+reach  kinematic contacts, fast integrator
# in order of importance: 16,384 worlds first (V1 and V2 with --profile: one env step traced and
# its top ten kernels tabled), then 32,768, 4,096, 1,024 and 256. A row is not started with
# less than RESERVE seconds left (default 60) and is killed at the limit; what finished stays:
#   $OUT/rows/<worlds>-<variant>.json   each row (env_throughput.py --out), the profile inside
#   $OUT/logs/<worlds>-<variant>.log    each row's output
#   $OUT/profile/<worlds>-<variant>/    the trace (perfetto_trace.json.gz), summary.{json,md}
#   $OUT/device.txt                     nvidia-smi's name, driver and memory; package versions
#   $OUT/summary.md, $OUT/rows.json     the rows merged (env_throughput.py --tables), and which
#                                       rows were skipped; summary.md is printed at the end
# On a cold compile cache each row compiles for about 30-50 s, so 540 s may end before the
# smaller world counts; a second call can run those alone: WORLDS="4096 1024 256".
#
# Settings by environment variable (defaults for the GPU): WORLDS (in the order run), STEPS,
# IMAGE, PROFILE_WORLDS (the world count profiled), VARIANTS and PROFILED (space-separated
# variant names: those run at every world count, and those profiled; default V1 V2 V3 and V1 V2),
# ONLY (space-separated "worlds:variant" rows: run just these, in this order, instead of every
# pair), RESERVE, OUT. A CPU dry run:
#   OUT=/tmp/gpu_dry WORLDS="4 2" PROFILE_WORLDS=4 STEPS=1 IMAGE=16 \
#     bash benchmarks/runbooks/gpu_throughput.sh 400
set -u
LIMIT=${1:-540}
OUT=${OUT:-runs/gpu_out}
WORLDS=${WORLDS:-16384 32768 4096 1024 256}
PROFILE_WORLDS=${PROFILE_WORLDS:-16384}
STEPS=${STEPS:-20}
IMAGE=${IMAGE:-64}
RESERVE=${RESERVE:-60}
FINISH=15  # seconds kept for the summary at the end
if [ -n "${VARIANTS:-}" ]; then
  read -r -a VARIANTS <<< "$VARIANTS"
else
  VARIANTS=(
    kinematic+image+policy-bf16+reach
    rigid+image+policy-bf16+implicit+sub4+reach
    kinematic+image+policy-bf16+implicit+sub4+reach
  )
fi
if [ -n "${PROFILED:-}" ]; then
  read -r -a PROFILED <<< "$PROFILED"
else
  PROFILED=("${VARIANTS[0]}" "${VARIANTS[1]}")
fi
mkdir -p "$OUT/rows" "$OUT/logs" "$OUT/profile"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export JAX_COMPILATION_CACHE_DIR=/tmp/bricklax_jax_cache
SKIPPED="$OUT/skipped.txt"
: > "$SKIPPED"

device_info() {  # the card and the versions the rows ran on
  if command -v nvidia-smi > /dev/null; then
    nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>&1
  else
    echo "nvidia-smi: not available"
  fi
  python - <<'EOF' 2>&1
import importlib.metadata as m
import platform

print("python", platform.python_version())
for name in ("jax", "jaxlib", "jax-cuda12-plugin", "jax-cuda12-pjrt", "mujoco", "mujoco-mjx"):
    try:
        print(name, m.version(name))
    except m.PackageNotFoundError:
        pass
EOF
  echo "commit $(git rev-parse HEAD 2>/dev/null || echo unknown)"
}

profiled() {  # is this (worlds, variant) row one to profile?
  [ "$1" = "$PROFILE_WORLDS" ] || return 1
  local v
  for v in "${PROFILED[@]}"; do [ "$v" = "$2" ] && return 0; done
  return 1
}

prune() {  # the trace's xplane.pb and its raw trace.json.gz copy: the perfetto trace holds both
  find "$1" \( -name '*.xplane.pb' -o -name '*.trace.json.gz' \) -delete 2>/dev/null
}

row() {  # one (worlds, variant) row in its own process, killed at the time limit
  local n=$1 v=$2 name left
  name="$n-${v//\//@}"
  left=$((LIMIT - FINISH - SECONDS))
  if [ "$left" -lt "$RESERVE" ]; then
    echo "$n $v: not started, $left s left (a row needs $RESERVE)" | tee -a "$SKIPPED"
    return
  fi
  local extra=()
  profiled "$n" "$v" && extra=(--profile "$OUT/profile")
  echo "[$SECONDS s] $n worlds, $v${extra:+ (profiled)}, at most $left s"
  timeout -k 10 "$left" python benchmarks/env_throughput.py --worlds "$n" --steps "$STEPS" \
    --image "$IMAGE" --variants "$v" "${extra[@]}" --out "$OUT/rows/$name.json" \
    > "$OUT/logs/$name.log" 2>&1
  local rc=$?
  [ "$rc" -eq 0 ] || echo "$n $v: exit $rc (124: killed at the time limit), see logs/$name.log" |
    tee -a "$SKIPPED"
  prune "$OUT/profile"
}

PAIRS=${ONLY:-}  # the (worlds, variant) rows in the order run, as "worlds:variant"
if [ -z "$PAIRS" ]; then
  for n in $WORLDS; do for v in "${VARIANTS[@]}"; do PAIRS+=" $n:$v"; done; done
fi

device_info > "$OUT/device.txt"
cat "$OUT/device.txt"
for pair in $PAIRS; do row "${pair%%:*}" "${pair#*:}"; done

{
  echo "# env_throughput.py, ${STEPS} steps, ${IMAGE} x ${IMAGE} image, one process per row"
  echo
  sed 's/^/    /' "$OUT/device.txt"
  files=()  # the rows that finished, variant by variant (ONLY: in its order) for the tables
  if [ -n "${ONLY:-}" ]; then order=$PAIRS; else
    order=""; for v in "${VARIANTS[@]}"; do for n in $WORLDS; do order+=" $n:$v"; done; done
  fi
  for pair in $order; do
    name="${pair%%:*}-${pair#*:}"
    f="$OUT/rows/${name//\//@}.json"
    [ -f "$f" ] && files+=("$f")
  done
  if [ "${#files[@]}" -gt 0 ]; then
    python benchmarks/env_throughput.py --tables "${files[@]}" --out "$OUT/rows.json" 2>&1 |
      grep -v "import warp\|import mujoco_warp"
  else
    echo "no row finished"
  fi
  echo
  echo "not run or failed:"
  if [ -s "$SKIPPED" ]; then sed 's/^/- /' "$SKIPPED"; else echo "- none"; fi
  echo
  echo "script wall time: $SECONDS s of $LIMIT"
} > "$OUT/summary.md"
cat "$OUT/summary.md"
