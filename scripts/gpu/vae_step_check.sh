#!/usr/bin/env bash
# Where g32s4's compiled training (2026-12-24, H200, R = 3) lost its rate: a median 2120 designs/s
# presented, where the compiled model step was timed at 3559 on an H100. On one GPU machine, in
# about 4 minutes, most telling first (a call cut short still returns it): 1 minute of eager
# training from stage g32s4 at R = 3 (the reuse pool and the whole loop; its log rows give the
# presented designs/s and data_wait_fraction), then the 32^3 model step eager and compiled
# (train.compile's path, eco.genome.bench) and the valid-design stream of 12 workers.
#   bash scripts/gpu/vae_step_check.sh $OUT      -> r3check-metrics.jsonl (the loop's rows), step_check.jsonl (the benchmarks), step_check.log
set -u
dir=${1:-${OUT:?give an output folder or set OUT}}
py=${PYTHON:-python3}
cfg=configs/vae/grid32-grow.yaml
export PYTHONUNBUFFERED=1
log="$dir/step_check.log"
{ nvidia-smi -L; date -u; } 2>&1 | tee -a "$log"
rm -rf /tmp/r3check
timeout 170 $py -m eco.genome.train --config $cfg --device cuda --out /tmp/r3check --max-minutes 1 --init stages/vae/grid32-s4.pt \
  --set train.batch_size=255 train.reuse=3 train.data_workers=12 train.seed=29 train.lr=1e-4 train.eval_every=100000 \
  train.checkpoint_every=100000 2>&1 | tee -a "$log"
cp /tmp/r3check/metrics.jsonl "$dir/r3check-metrics.jsonl"
for c in false true; do
  $py -m eco.genome.bench --config $cfg --device cuda --seconds 6 --set train.batch_size=255 train.reuse=1 train.compile=$c \
    2>>"$log" | tr -d '\n' | tee -a "$dir/step_check.jsonl"; echo >> "$dir/step_check.jsonl"
done
$py -m eco.genome.bench --config $cfg --data-only --workers 12 --seconds 12 2>>"$log" | tr -d '\n' | tee -a "$dir/step_check.jsonl"
echo >> "$dir/step_check.jsonl"
date -u >> "$log"
