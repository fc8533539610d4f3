#!/usr/bin/env bash
# Two open questions of the 32^3 training on one GPU machine, in about 4 minutes, most telling first
# (a call cut short still returns it):
# 1. Where g32s4's compiled training (2026-12-24, H200, R = 3) lost its rate: it presented a median
#    2120 designs/s where g32s5, eager at the same R on an H200, presented 2935 with 1.5% of its
#    time waiting for data. 1 minute of *compiled* training from the current stage (INIT, default
#    eco/assets/vae/grid32.pt; g32s8 on 2026-12-24) at R = 3 (its log rows give the presented
#    designs/s and data_wait_fraction), then the model step eager and compiled
#    (train.compile's path, eco.genome.bench). Run on an H200 on 2026-12-24 (fifth session): compiled
#    training kept 3661-3734 designs/s there (docs/benchmarks.md "Stage g32s8").
# 2. Whether the data stream's speed-up of 2026-12-24 (1.8x per worker on the development VM) holds
#    on this host: the valid-design stream of 1 and of 12 workers, alone; with BASE=DIR (a folder
#    holding another version's eco package, e.g. b7447f5's, made before the call with
#    `mkdir -p .ab && git archive b7447f5 eco ':(exclude)eco/assets' | tar -x -C .ab`: untracked, so
#    it travels with the tree, about 1 MB) the same streams of that version, interleaved.
#   bash scripts/gpu/vae_step_check.sh $OUT      -> compiled-r3-metrics.jsonl (the loop's rows), step_check.jsonl (benchmarks), step_check.log
set -u
dir=${1:-${OUT:?give an output folder or set OUT}}
py=${PYTHON:-python3}
cfg=configs/vae/grid32-grow.yaml
here=$PWD
export PYTHONUNBUFFERED=1
log="$dir/step_check.log"
{ nvidia-smi -L; date -u; $py -c "import numpy, scipy; print('numpy', numpy.__version__, 'scipy', scipy.__version__)"; } 2>&1 | tee -a "$log"
rm -rf /tmp/c3check
timeout 200 $py -m eco.cli genome train --config $cfg --device cuda --out /tmp/c3check --max-minutes 1 --init "${INIT:-eco/assets/vae/grid32.pt}" \
  --set train.batch_size=255 train.reuse=3 train.compile=true train.data_workers=12 train.seed=31 train.lr=1e-4 \
  train.eval_every=100000 train.checkpoint_every=100000 2>&1 | tee -a "$log"
cp /tmp/c3check/metrics.jsonl "$dir/compiled-r3-metrics.jsonl"
for c in false true; do
  $py -m eco.cli bench vae --config $cfg --device cuda --seconds 6 --set train.batch_size=255 train.reuse=1 train.compile=$c \
    2>>"$log" | tr -d '\n' | tee -a "$dir/step_check.jsonl"; echo >> "$dir/step_check.jsonl"
done
for w in 1 12; do
  for tree in "$here" ${BASE:+"$BASE"}; do
    # python -m runs the eco package of the working directory
    (cd "$tree" && $py -m eco.cli bench vae --config "$here/$cfg" --data-only --workers $w --seconds 12 2>>"$log" |
      $py -c "import json, sys; r = json.load(sys.stdin); r['tree'] = sys.argv[1]; print(json.dumps(r))" "$tree") | tee -a "$dir/step_check.jsonl"
  done
done
date -u >> "$log"
