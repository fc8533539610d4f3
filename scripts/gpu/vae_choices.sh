#!/usr/bin/env bash
# Measure each VAE training choice's effect on the step rate, one GPU call (~5-9 min).
#
# The model step (eco.genome.bench: forward + backward + AdamW on a fixed batch, no data cost) of
# the 32^3 recipe (configs/vae/grid32-grow.yaml, batch 256), the compact 64^3 one
# (configs/vae/grid64-grow.yaml, batch 64) and the coarse 64^3 one (configs/vae/grid64-coarse.yaml),
# each as trained (bf16 autocast, contiguous) and with one choice changed: fp32, channels-last 3D,
# torch.compile. Then the valid-design stream (the trainer's data path) of W data workers at 32^3
# and 64^3, for W in WORKERS (default "4 15"; 12 was measured on 2026-12-23), one at a time so that
# they do not share cores. The compiled cases run last, each limited to COMPILE_LIMIT s (150), the
# others to 120 s: a case over its limit is recorded as failed.
# The reference-size 64^3 model (configs/vae/grid64.yaml, 82.9M parameters) was measured on
# 2026-12-12 (182 designs/s, bf16, batch 32) and is not repeated.
#
# Every result is one JSON line appended to DIR/choices.jsonl as it finishes (one file, so that the
# call's file-count limit never drops any; a cut-off call keeps what finished), with "case" naming
# it; DIR/choices.log has everything printed. Needs only torch with CUDA (no bundle).
#
# Usage, from the repo root on the GPU machine:   bash scripts/gpu/vae_choices.sh $OUT
# Environment: GRIDS ("32 64 64c": which models; the data streams follow 32 and 64), SECONDS_MODEL (6),
# SECONDS_DATA (12), WORKERS ("4 15"; empty: no data streams), COMPILE_LIMIT (150), PYTHON (python3),
# DRY=1 (CPU, tiny batches and times, the 16^3 config in place of 32^3; checks the paths only).
set -u
dir=${1:-${OUT:?give an output folder or set OUT}}
mkdir -p "$dir"
py=${PYTHON:-python3}
out="$dir/choices.jsonl"
log="$dir/choices.log"
dev=cuda; ms=${SECONDS_MODEL:-6}; ds=${SECONDS_DATA:-12}; workers=${WORKERS-4 15}; compile_limit=${COMPILE_LIMIT:-150}
c32=configs/vae/grid32-grow.yaml; b32=256; b64=64
if [ "${DRY:-0}" = 1 ]; then dev=cpu; ms=1; ds=2; workers=${WORKERS:-1}; c32=configs/vae/grid16.yaml; b32=2; b64=1; compile_limit=${COMPILE_LIMIT:-20}; fi
say() { echo "$(date -u +%T) $*" | tee -a "$log"; }
{ nvidia-smi -L 2>/dev/null || echo "no nvidia-smi"; $py -c "import torch, sys; print(sys.version.split()[0], 'torch', torch.__version__)"; nproc; } 2>&1 | tee -a "$log"

# one result: case name, then the eco.genome.bench arguments; its JSON goes to one line of $out
measure() {
  local case=$1; shift
  say "$case: $*"
  local t0=$SECONDS
  if timeout "${limit:-120}" $py -m eco.cli bench vae "$@" > /tmp/vae-choice.json 2>>"$log"; then
    $py - "$case" "$((SECONDS - t0))" /tmp/vae-choice.json >> "$out" <<'EOF'
import json, sys
row = json.load(open(sys.argv[3]))
print(json.dumps({"case": sys.argv[1], "wall_s": int(sys.argv[2]), **row}))
EOF
    say "$case: $(tail -n 1 "$out" | grep -o '"\(model\|stream\)_designs_per_s": [0-9.]*')"
  else
    say "$case: failed (see above)"
    echo "{\"case\": \"$case\", \"failed\": true}" >> "$out"
  fi
}

specs=""
for g in ${GRIDS:-32 64 64c}; do
  case $g in
    32) specs="$specs 32:$c32:$b32" ;;
    64) specs="$specs 64:configs/vae/grid64-grow.yaml:$b64" ;;
    64c) specs="$specs 64c:configs/vae/grid64-coarse.yaml:$b64" ;;
    *) say "GRIDS: unknown grid $g (use 32, 64 and 64c)"; exit 2 ;;
  esac
done
for spec in $specs; do
  IFS=: read -r g config b <<< "$spec"
  base="--config $config --device $dev --seconds $ms"
  measure "g$g-bf16" $base --set train.batch_size=$b train.reuse=1 train.channels_last=false
  measure "g$g-fp32" $base --precision fp32 --set train.batch_size=$b train.reuse=1 train.channels_last=false
  [ "$g" != 64c ] && measure "g$g-bf16-channels_last" $base --set train.batch_size=$b train.reuse=1 train.channels_last=true
done
for g in ${GRIDS:-32 64}; do
  [ "$g" = 64c ] && continue  # the coarse model reads the same 64^3 stream
  config=$c32; [ "$g" = 64 ] && config=configs/vae/grid64-grow.yaml
  for w in $workers; do measure "g$g-data-w$w" --config $config --data-only --workers "$w" --seconds $ds; done
done
# last, so that a call cut off in a slow compilation keeps everything else
for spec in $specs; do
  IFS=: read -r g config b <<< "$spec"
  limit=$compile_limit measure "g$g-bf16-compile" --config $config --device $dev --seconds $ms --compile \
    --set train.batch_size=$b train.reuse=1 train.channels_last=false
done
say "done: $(wc -l < "$out") results in $out"
