#!/usr/bin/env bash
# The run config's `deterministic` option on CUDA. Expected run time: about 1-2 minutes
# on one H100 (never more than 170 s: each step runs under `timeout`).
#
#   OUT=/path/to/results bash scripts/gpu/determinism.sh        # on the device machine, repo as cwd
#   SMOKE=1 OUT=/tmp/d18 PYTHON=.venv/bin/python bash scripts/gpu/determinism.sh   # tiny CPU rehearsal
#
# Steps (each one's output goes to "$OUT/<step>.txt" as it runs; a failing step is logged in
# "$OUT/determinism18.log" and the next step still runs):
#   1. env     nvidia-smi, Python, torch versions (into determinism18.log)
#   2. repeat  scripts/gpu/determinism.py: the paper's 4-expert controller + critic on 64
#              synthetic robots x 5000 voxels, sparse pooling and the dense U-Net (16^3), each
#              with the default scatters and with the deterministic segment ops: max |difference|
#              between two identical forward passes, two identical backward passes, two identical
#              10-step Adam runs, and the time per pass; one JSON line per case in
#              "$OUT/determinism18.jsonl"
#   3. bench   eco bench policy --device cuda --deterministic (1 and 4 experts, both
#              poolings, 64 robots x 5000 voxels): the cost of the option, JSON as its last line
# Files that come back: determinism18.log, determinism18.jsonl, repeat.txt, bench.txt.
set -u
OUT=${OUT:?set OUT to the results folder}
PY=${PYTHON:-python3}
mkdir -p "$OUT"
LOG="$OUT/determinism18.log"
export PYTHONUNBUFFERED=1
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"  # the repository's eco for `eco bench policy` too
if [ "${SMOKE:-0}" = 1 ]; then
  DEVICE=cpu; SIZE=(--robots 2 --voxels 100); REPEAT_EXTRA=(--steps 2 --repeats 1 --grid 8 --experts 1); BENCH_EXTRA=(--grid 8 --repeats 1 --experts 1)
else
  DEVICE=cuda; SIZE=(--robots 64 --voxels 5000); REPEAT_EXTRA=(); BENCH_EXTRA=(--experts 1,4 --repeats 10)
fi
step() {  # step NAME TIMEOUT COMMAND...
  local name=$1 limit=$2; shift 2
  echo "[$(date -u +%H:%M:%S)] $name: $*" >>"$LOG"
  timeout "$limit" "$@" >"$OUT/$name.txt" 2>&1
  local rc=$?
  echo "[$(date -u +%H:%M:%S)] $name: exit $rc" >>"$LOG"
}
{ nvidia-smi 2>&1 | head -15; "$PY" -c "import sys, torch; print(sys.version); print('torch', torch.__version__, 'cuda', torch.version.cuda, torch.cuda.is_available())"; } >>"$LOG" 2>&1
step repeat 120 "$PY" scripts/gpu/determinism.py --out "$OUT/determinism18.jsonl" --device "$DEVICE" "${SIZE[@]}" "${REPEAT_EXTRA[@]}"
step bench 55 "$PY" -m eco.cli bench policy --device "$DEVICE" "${SIZE[@]}" --deterministic "${BENCH_EXTRA[@]}"
echo "[$(date -u +%H:%M:%S)] done" >>"$LOG"
