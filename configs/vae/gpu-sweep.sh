#!/usr/bin/env bash
# One GPU call (H100/H200, 16 cores) to train 16^3 and 32^3 VAEs (not yet run: no machine
# started in this session's five attempts):
# a solo throughput benchmark, then four runs in parallel on the one GPU (16^3: the shipped config,
# the same with coordinate channels, the same with beta 1; one 32^3 run), each stopped by --max-minutes, exported to fp16 and evaluated on 1000
# held-out designs. Usage on the GPU machine, from the repo root: bash configs/vae/gpu-sweep.sh OUT
set -u
out=${1:?output folder}
min=${MINUTES:-4}
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1
nvidia-smi -L
python3 -m eco.genome.bench --config configs/vae/grid16.yaml --device cuda --seconds 8 --set train.batch_size=64 > /tmp/bench16.json 2>&1
python3 -m eco.genome.bench --config configs/vae/grid32.yaml --device cuda --seconds 8 > /tmp/bench32.json 2>&1
cat /tmp/bench16.json /tmp/bench32.json
mkdir -p /tmp/r /tmp/x
train() {  # name config overrides...
  local name=$1 config=$2; shift 2
  local cmd="python3 -m eco.genome.train --config $config --device cuda --out /tmp/r/$name --max-minutes $min --set $*"
  $cmd > /tmp/x/$name.train.log 2>&1
  python3 -m eco.genome.export /tmp/r/$name/checkpoint.pt /tmp/x/$name.pt --device cuda --train-command "$cmd" \
    --note "$(nvidia-smi --query-gpu=name --format=csv,noheader), 4 runs sharing one GPU and 16 cores" > /tmp/x/$name.export.log 2>&1
  cp /tmp/r/$name/metrics.jsonl /tmp/x/$name.metrics.jsonl
  cp /tmp/x/$name.pt "$out/"
}
common16="train.batch_size=64 train.steps=10000 train.eval_every=2500 train.checkpoint_every=2500 train.stats_count=2000 train.data_workers=3"
train g16 configs/vae/grid16.yaml $common16 &
train g16c configs/vae/grid16.yaml $common16 model.coordinates=true &
train g16b1 configs/vae/grid16.yaml $common16 train.beta=1.0 &
train g32 configs/vae/grid32.yaml train.steps=6000 train.data_workers=5 &
wait
cp /tmp/bench16.json /tmp/bench32.json /tmp/x/
tar czf "$out/logs.tar.gz" -C /tmp/x $(cd /tmp/x && ls | grep -v '\.pt$')
tail -n 3 /tmp/x/*.train.log
grep -h '"occupied_iou"\|"bone_iou"\|valid_fraction\|"step"' /tmp/x/*.json
