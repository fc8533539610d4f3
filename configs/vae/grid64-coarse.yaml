# The coarse 64^3 model (issue 19): the 32^3 network of configs/vae/grid32-grow.yaml run at half
# the design's resolution (model.resample 2: the encoder reads the 64^3 design mode-pooled over
# 2^3 blocks, the decoder's logits are trilinearly upsampled to 64^3; eco/genome/model.py). Its
# parameters are the 32^3 model's, so it starts as a trained 32^3 model (stage g32s1 lives in git's
# history since 2026-12-23: git show db6de1a:stages/vae/grid32-s1.pt > stages/vae/grid32-s1.pt, and .json):
#   eco genome train --config configs/vae/grid64-coarse.yaml --init stages/vae/grid32-s1.pt \
#     --out runs/vae64c --set train.steps=0 train.reuse=1 train.augment=false train.data_workers=0
#   eco genome export runs/vae64c/checkpoint.pt eco/assets/vae/grid64.pt --calibrate-empty 500 \
#     --lineage stages/vae/grid32-s1.json --train-command '...'
# (train.steps 0: the 32^3 weights as they are, the latent stats measured on 64^3 designs;
# --calibrate-empty fits the empty-class logit offset on designs the evaluation never sees,
# eco/genome/calibrate.py). With no learned layer at full resolution its IoU is bounded by what
# 2^3 pooling keeps of a 64^3 design: occupied 0.926, bone 0.836 with trilinear upsampling
# (docs/benchmarks.md). It costs a 32^3 network's step, so training it further at 64^3 (the train
# section below, on a GPU) is cheap in the model; the 64^3 data stream is the bottleneck, as for
# configs/vae/grid64-grow.yaml, whose full-resolution level is the way past that bound.
model:
  grid: 64
  resample: 2
  latent_size: 512
  channels: [12, 16, 32, 64]
  levels: 3
  blocks: 1
  pool_channels: 256
  coordinates: true
train:
  steps: 12000
  batch_size: 64
  lr: 3.0e-4
  warmup_steps: 400
  beta: 0.02
  beta_warmup_steps: 0
  weighted_ce: 0.1
  valid_only: true
  reuse: 16
  pool_size: 32768
  augment: true
  eval_every: 2000
  eval_count: 256
  checkpoint_every: 500
  stats_count: 2000
  data_workers: 4
