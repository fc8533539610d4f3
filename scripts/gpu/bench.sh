#!/usr/bin/env bash
# The speed measurements on the GPU in one go on one H100. Expected run time: about 6-7
# minutes, never more than BUDGET (default 450 s = 7.5 min; every step runs under `timeout`).
#
#   OUT=/path/to/results bash scripts/gpu/bench.sh       # on the device machine, repo as cwd
#   SMOKE=1 OUT=/tmp/b18 PYTHON=.venv/bin/python bash scripts/gpu/bench.sh   # tiny CPU rehearsal
#
# Steps, in order; each one's output goes to "$OUT/<step>.txt" as it runs, its JSON record (the
# last line) is appended to "$OUT/records.jsonl", and a failing step is logged in
# "$OUT/bench18.log" and the next step still runs:
#   1. env         nvidia-smi, Python, torch, warp, newton versions (into bench18.log)
#   2. smoke       python -m eco.run --device cuda generations=2 (the embedded default) into a
#                  temp dir: the CUDA path of eco.run, never run before; the history's per-phase
#                  seconds are printed after it (its first generation compiles the CUDA kernels)
#   2b. sync       scripts/gpu/sync_calls.py: the synchronising torch calls of a learning and an
#                  evaluation rollout (torch.cuda.set_sync_debug_mode("warn")), by source line
#   3. generation  python -m eco.bench generation --config configs/paper/upright-moe.yaml
#                  --device cuda --synthetic-designs episode_seconds=$EPISODE (default 2 s: 20
#                  control steps; rollout physics and controller scale with the episode length,
#                  PPO does not)
#   4. sim         python -m eco.bench sim --device cuda --robots 64 --grid 64 --seconds 1
#                  --stacks ours --profile
#   5. generic     ours vs Newton's generic stack (particles + add_spring + bones,
#                  SolverSemiImplicit, and the same model on SolverXPBD), when eco.bench sim offers
#                  --stacks generic (16 robots at 64^3: the generic stack's Python-side build of a
#                  64-robot model takes minutes), each at the largest stable dt its probe finds for
#                  these robots (--generic-probe: the CPU defaults were probed at 16^3)
#   6. full        the same generation as 3 at the paper's 10 s episodes, only if the time left
#                  in BUDGET allows it (its timeout is the remaining budget)
# At most 8 files come back: bench18.log, records.jsonl, smoke.txt, sync.txt, generation.txt,
# sim.txt, generic.txt, full.txt.
set -u
OUT=${OUT:?set OUT to the results folder}
PY=${PYTHON:-python3}
BUDGET=${BUDGET:-450}
EPISODE=${EPISODE:-2}
mkdir -p "$OUT"
LOG="$OUT/bench18.log"
RECORDS="$OUT/records.jsonl"
TMP=$(mktemp -d)
START=$(date +%s)
export PYTHONUNBUFFERED=1

if [ "${SMOKE:-0}" = "1" ]; then
  DEVICE=cpu
  RUN_ARGS=(--config configs/smoke.yaml)
  GEN_ARGS=(--config configs/smoke.yaml --synthetic-designs episode_seconds=0.3 evo.population_size=2 evo.elite_count=1 voxel_samples=32)
  FULL_ARGS=("${GEN_ARGS[@]}" episode_seconds=0.5)
  SIM_ARGS=(--robots 2 --grid 16 --seconds 0.1)
  GENERIC_ARGS=(--robots 2 --grid 16 --seconds 0.1)
  SYNC_ARGS=(--robots 2 --steps 3)
else
  DEVICE=cuda
  RUN_ARGS=()
  GEN_ARGS=(--config configs/paper/upright-moe.yaml --synthetic-designs "episode_seconds=$EPISODE")
  FULL_ARGS=(--config configs/paper/upright-moe.yaml --synthetic-designs)
  SIM_ARGS=(--robots 64 --grid 64 --seconds 1)
  GENERIC_ARGS=(--robots 16 --grid 64 --seconds 0.2 --generic-probe)
  SYNC_ARGS=()
fi

log() { echo "[$(date -u +%H:%M:%S) +$(( $(date +%s) - START ))s] $*" | tee -a "$LOG"; }

left() { echo $(( BUDGET - ($(date +%s) - START) )); }

# step NAME LIMIT_S CMD...: run CMD under timeout into $OUT/NAME.txt, log its exit status and
# append its last line to records.jsonl when it is a JSON object
step() {
  local name=$1 limit=$2; shift 2
  local room; room=$(left)
  if [ "$room" -lt 20 ]; then log "$name: skipped, only ${room}s of the ${BUDGET}s budget left"; return; fi
  [ "$limit" -gt "$room" ] && limit=$room
  log "$name: start (limit ${limit}s): $*"
  timeout -k 10 "$limit" "$@" >"$OUT/$name.txt" 2>&1
  local rc=$?
  if [ $rc -eq 0 ]; then log "$name: ok"; elif [ $rc -eq 124 ] || [ $rc -eq 137 ]; then log "$name: TIMED OUT after ${limit}s"; else log "$name: FAILED (exit $rc); tail:"; tail -n 15 "$OUT/$name.txt" | sed 's/^/    /' | tee -a "$LOG"; fi
  local last; last=$(grep '^{' "$OUT/$name.txt" | tail -n 1)
  if [ -n "$last" ]; then echo "{\"step\": \"$name\", \"rc\": $rc, \"record\": $last}" >>"$RECORDS"; fi
}

log "bench18: device $DEVICE, budget ${BUDGET}s, episode ${EPISODE}s, python $PY, out $OUT"

{
  nvidia-smi -L 2>&1 || true
  nvidia-smi --query-gpu=name,driver_version,memory.used,memory.total,utilization.gpu --format=csv 2>&1 || true
  timeout 60 "$PY" -c "import sys, torch, warp, newton; print('python', sys.version.split()[0], 'torch', torch.__version__, 'cuda', torch.cuda.is_available(), 'warp', warp.__version__, 'newton', newton.__version__)" 2>&1
  echo "cpus $(nproc)"; git log --oneline -1 2>/dev/null || true
} >"$TMP/env.txt" 2>&1
log "env:"; sed 's/^/    /' "$TMP/env.txt" >>"$LOG"

step smoke 180 "$PY" -m eco.run ${RUN_ARGS[@]+"${RUN_ARGS[@]}"} --device "$DEVICE" --out "$TMP/smoke" generations=2
if [ -f "$TMP/smoke/history.jsonl" ]; then  # the generations' per-phase seconds, after the run's output
  "$PY" -c "
import json
for line in open('$TMP/smoke/history.jsonl'):
    r = json.loads(line)
    print('history', json.dumps({'generation': r['generation'], 'valid_fraction': r['valid_fraction'], 'best_fitness': r['best_fitness'], 'seconds': r['seconds']}))
" >>"$OUT/smoke.txt" 2>&1
  grep '^history' "$OUT/smoke.txt" | sed 's/^/    /' | cut -c1-600 | tee -a "$LOG"
fi

step sync 150 "$PY" scripts/gpu/sync_calls.py --device "$DEVICE" ${SYNC_ARGS[@]+"${SYNC_ARGS[@]}"}

step generation 200 "$PY" -m eco.bench generation "${GEN_ARGS[@]}" --device "$DEVICE"

step sim 100 "$PY" -m eco.bench sim --device "$DEVICE" "${SIM_ARGS[@]}" --stacks ours --profile

if "$PY" -m eco.bench sim --help 2>/dev/null | grep -q generic; then
  step generic 240 "$PY" -m eco.bench sim --device "$DEVICE" "${GENERIC_ARGS[@]}" --stacks ours,generic,generic_xpbd
else
  log "generic: skipped, this eco.bench sim has no generic stack"
fi

step full 600 "$PY" -m eco.bench generation "${FULL_ARGS[@]}" --device "$DEVICE"

rm -rf "$TMP"
log "bench18: done in $(( $(date +%s) - START ))s"
