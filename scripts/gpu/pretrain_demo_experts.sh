#!/usr/bin/env bash
# Pretrain the three demo experts at 16^3 on one GPU, then test that each walks.
# Expected run time: about 7 minutes (under 8) on one H100 with ~3 free CPU cores:
#   ~0.5 min start-up and Warp's CUDA kernel builds, 4.5 min training (three processes side by side,
#   one torch thread each, each stops itself at time_limit_minutes=4.5), 1-2.5 min walk reports
#   (worst case, every timeout reached: 320 s + 150 s = 7.8 min).
# Run from the repository root:  OUT=/some/dir bash scripts/gpu/pretrain_demo_experts.sh
# Results under $OUT (at most 8 files, one folder deep):
#   pretrain22.log            this script's log (timings, each run's last lines)
#   demoN.log                 each training run's progress lines (N = 1, 2, 3)
#   walk22.json               the walk reports (expert vs zero action vs random, 10 s, CUDA and CPU)
#   experts22.tar.gz          per demo: expert.pt (an eco.statefile of format eco.policy.expert/2, as
#                             GraphTransformerExpert.save writes it), expert.json (sidecar), history.jsonl,
#                             config.yaml, run.json; unpack into eco/assets/experts/ with scripts/gpu/unpack_demo_experts.sh
#                             (which checks each expert file's format before copying it)
set -u
OUT=${OUT:?set OUT to the results folder}
mkdir -p "$OUT"
LOG="$OUT/pretrain22.log"
WORK=$(mktemp -d)
PY=${PYTHON:-python}
export PYTHONUNBUFFERED=1 OMP_NUM_THREADS=1
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$LOG"; }
log "start; work dir $WORK; $(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1)"
START=$(date +%s)

# GPU sizes: 64 copies of the demo, 10 s episodes (6400 robot-steps per iteration), PPO minibatch
# 512 x 40 steps; everything else (reward, gamma, lambda, entropy, learning rates) from the config.
GPU_SIZES=${SIZES:-"robots=64 episode_seconds=10.0 ppo.batch_size=512 iterations=1000 validation.every=5 validation.robots=4 time_limit_minutes=4.5"}
DEVICE=${DEVICE:-cuda}          # SIZES, DEVICE, WALK_*, TRAIN_TIMEOUT: only for a dry run on a CPU
WALK_DEVICES=${WALK_DEVICES:-"cuda cpu"}
WALK_SECONDS=${WALK_SECONDS:-10.0}
TRAIN_TIMEOUT=${TRAIN_TIMEOUT:-320}
for N in 1 2 3; do
  timeout $TRAIN_TIMEOUT $PY -m eco.run.pretrain --config configs/pretrain/demo$N-16.yaml --device $DEVICE \
      --out "$WORK/demo$N" $GPU_SIZES > "$OUT/demo$N.log" 2>&1 &
  sleep 2
done
wait
log "training done after $(( $(date +%s) - START )) s"
for N in 1 2 3; do log "demo$N: $(tail -n 2 "$OUT/demo$N.log" | tr '\n' ' ')"; done

# walk reports, the three demos side by side: on CUDA, then on the CPU (the shipped test's device)
for N in 1 2 3; do
  DEMO=$(sed -n 's/^demo: //p' configs/pretrain/demo$N-16.yaml)
  ( for DEV in $WALK_DEVICES; do
      LIMIT=60; [ $DEV = cpu ] && LIMIT=90   # the CPU report may build Warp's CPU kernels first
      LIMIT=${WALK_TIMEOUT:-$LIMIT}
      timeout $LIMIT $PY -m eco.cli pretrain walk "$WORK/demo$N/expert.pt" --demo "$DEMO" --device $DEV --robots 4 --seconds $WALK_SECONDS \
          > "$WORK/walk-demo$N-$DEV.json" 2>>"$WORK/walk-demo$N.err"
    done ) &
done
wait
$PY - "$WORK" > "$OUT/walk22.json" <<'PYEOF'
import json, pathlib, sys
work = pathlib.Path(sys.argv[1])
out = {}
for f in sorted(work.glob("walk-demo*.json")):
    try:
        out[f.stem] = json.loads(f.read_text())
    except ValueError:
        out[f.stem] = {"error": (work / (f.stem.rsplit("-", 1)[0] + ".err")).read_text()[-2000:]}
print(json.dumps(out, indent=1))
PYEOF
log "walk reports done after $(( $(date +%s) - START )) s"

for N in 1 2 3; do
  mkdir -p "$WORK/pack/demo$N"
  for F in expert.pt expert.json history.jsonl config.yaml run.json; do
    cp "$WORK/demo$N/$F" "$WORK/pack/demo$N/" 2>/dev/null || log "demo$N: no $F"
  done
done
tar -czf "$OUT/experts22.tar.gz" -C "$WORK/pack" .
log "done after $(( $(date +%s) - START )) s"
