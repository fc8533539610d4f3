#!/usr/bin/env bash
# One GPU session's VAE work (H100/H200, 16 cores): solo throughput benchmarks at 16^3, 32^3 and
# the reference 64^3, then the training runs named by RUNS (default: g16a g16b g32 g64) sharing the
# one GPU, each stopped by --max-minutes, exported to fp16 and evaluated on held-out designs:
#   g16a  16^3 with coordinate channels (CoordConv), width 24, beta 0.05
#   g16b  16^3 with coordinate channels, beta 0.02: the run that trained the shipped model
#         (2026-12-12, MINUTES=14 W16=4 next to g16a and g32; docs/benchmarks.md)
#   g32   the 32^3 config
#   f16   continues the shipped 16^3 model (ran 2026-12-12 from g16b: stage 2 of the shipped one;
#         --init eco/assets/vae/grid16.pt, fresh optimizer and schedule, train.seed 1 so that it
#         sees new designs, peak lr 5e-4, half the first run's, as it starts from a trained model;
#         docs/benchmarks.md); meant to run alone or with g64 only.
#         Batch B16F (default 256) and --fit-steps: train.steps is fitted to MINUTES from the
#         throughput of the second half of its 400-step warm-up, so the schedule ends at the limit
#   vg16  continues the shipped 16^3 model on valid designs only (train.valid_only: batches and latent
#         stats from designs that compile; held-out metrics still on all designs), seed 4, peak lr
#         2e-4, beta 0.04, batch B16F, --fit-steps like f16; about 240 valid designs/s per data worker.
#         f16 and vg16 export with --lineage eco/assets/vae/grid16.json: the sidecar is ready to ship
#   g64   a small 64^3 stand-in (width 16, a few minutes of training) for the paper-scale loop
#         timing of configs/paper/*.yaml: not the reference model, see docs/benchmarks.md
# Usage on the GPU machine, from the repo root:  bash configs/vae/gpu-sweep.sh OUT
# It may run detached (setsid); OUT/DONE appears when every run is exported.
# DRY=1 runs the same commands on the CPU for a few steps (checks the overrides and the paths).
# BENCH=0 skips the solo model-step benchmarks (measured on 2026-12-12; docs/benchmarks.md).
set -u
out=${1:?output folder}
min=${MINUTES:-8}
dev=cuda
scale=1
if [ "${DRY:-0}" = 1 ]; then dev=cpu; min=${MINUTES:-1}; scale=0; fi
export PYTHONUNBUFFERED=1
py=${PYTHON:-python3}
mkdir -p "$out/runs"
rm -f "$out/DONE"
# step counts are sized for 6-minute runs and scaled with MINUTES, so that the cosine schedule ends near the stop;
# S16/S32 (6-minute step counts) and B16 (16^3 batch) size them to the data workers given (W16/W32)
steps() { if [ $scale = 1 ]; then python3 -c "print(max(2, int($1 * $min / 6)))"; else echo 2; fi; }
if [ $scale = 1 ] && [ "${BENCH:-1}" = 1 ]; then
  nvidia-smi -L
  for g in 16 32 64; do
    $py -m eco.cli bench vae --config configs/vae/grid$g.yaml --device $dev --seconds ${BENCH_SECONDS:-4} \
      $( [ $g = 16 ] && echo --set train.batch_size=64 ) > "$out/bench$g.json" 2> "$out/bench$g.err"
  done
  cat "$out"/bench*.json
fi
train() {  # name config count overrides...
  local name=$1 config=$2 count=$3; shift 3
  local cmd="$py -m eco.cli genome train --config $config --device $dev --out $out/runs/$name --max-minutes $min ${INIT:-} --set $*"
  $cmd > "$out/$name.train.log" 2>&1
  $py -m eco.cli genome export "$out/runs/$name/checkpoint.pt" "$out/$name.pt" --device $dev --count "$count" ${LINEAGE:-} \
    --train-command "$cmd" \
    --note "$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null || echo cpu), $(date -u +%F), $(echo ${RUNS:-g16a g16b g32 g64} | wc -w) runs sharing one GPU and 16 cores for $min min" \
    > "$out/$name.export.log" 2>&1
  cp "$out/runs/$name/history.jsonl" "$out/$name.history.jsonl"
}
want() { [[ " ${RUNS:-g16a g16b g32 g64} " == *" $1 "* ]]; }  # RUNS="g16a g32" picks runs
c16="train.batch_size=${B16:-128} train.steps=$(steps ${S16:-3500}) train.warmup_steps=200 train.eval_every=$(steps 2000) train.checkpoint_every=$(steps 1000) train.stats_count=2000 train.data_workers=${W16:-2} model.coordinates=true"
want g16a && train g16a configs/vae/grid16.yaml 1000 $c16 model.width=24 train.beta=0.05 &
want g16b && train g16b configs/vae/grid16.yaml 1000 $c16 train.beta=0.02 &
fit=$( [ $scale = 1 ] && echo --fit-steps )
# f16 and vg16 continue the shipped model: the same start, schedule fitting and batch
shipped="--init eco/assets/vae/grid16.pt --resume $fit"
lineage="--lineage eco/assets/vae/grid16.json"
c16f="train.batch_size=${B16F:-256} train.warmup_steps=$( [ $scale = 1 ] && echo 400 || echo 1 ) train.steps=$(steps ${S16F:-6000}) train.eval_every=$(steps 1500) train.checkpoint_every=$(steps 1000) train.data_workers=${W16:-2}"
want f16 && LINEAGE=$lineage INIT=$shipped train f16 configs/vae/grid16.yaml 1000 $c16f train.seed=1 train.lr=5e-4 &
want vg16 && LINEAGE=$lineage INIT=$shipped train vg16 configs/vae/grid16.yaml 1000 $c16f train.seed=4 train.lr=2e-4 train.beta=0.04 train.valid_only=true &
want g32 && train g32 configs/vae/grid32.yaml 1000 train.steps=$(steps ${S32:-4000}) train.eval_every=$(steps 1500) train.checkpoint_every=$(steps 1000) train.data_workers=${W32:-3} &
# 64^3: KL per nat weighted like beta 0.1 at 16^3 (beta / latent vs 1 / G^3 per voxel): 0.1 * 4096 / 262144
want g64 && train g64 configs/vae/grid64.yaml 200 model.width=16 train.steps=$(steps 2500) train.batch_size=16 train.lr=1e-3 \
  train.warmup_steps=200 train.lr_final_fraction=0.1 train.beta=0.0016 train.beta_warmup_steps=500 train.weighted_ce=0.1 \
  train.eval_every=$(steps 2500) train.eval_count=64 train.checkpoint_every=$(steps 1000) train.stats_count=500 train.data_workers=6 &
wait
tail -n 2 "$out"/*.train.log
grep -h '"occupied_iou"\|"bone_iou"\|valid_fraction_r\|"step"' "$out"/*.json
touch "$out/DONE"
