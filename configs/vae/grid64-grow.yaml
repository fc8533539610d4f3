# The compact 64^3 recipe of scripts/gpu/vae64.sh: the 32^3 model (configs/vae/grid32-grow.yaml,
# eco/assets/vae/grid32.pt) grown by one level (eco.genome.train --grow; eco/genome/grow.py).
# Levels 1-4 have the 32^3 model's channels (12, 16, 32, 64) and start from its weights, latent
# heads and genome basis; the new full-resolution level has 8 channels and no residual blocks
# (top_blocks 0: stem -> stride-2 conv, and the last transposed conv -> 1x1 output): 3.72M
# parameters, 8.5 MB as fp16 (<= 20 MB), about 8 train GFLOP/design against the reference's 426
# (configs/vae/grid64.yaml: width 32, 82.9M parameters, 182 designs/s on an H100).
# Where a 64^3 step's time goes (docs/benchmarks.md; CPU proxy in /work/notes/issue19.md): valid
# 64^3 designs cost a generation and a compile of about 1.9 designs each, ~4x a 32^3 one, so with
# a few data workers the run is data-bound by far: reuse 16 in random cube symmetries, batch 64
# (4 fresh designs per step; valid-only stream chunks of that size), a 32768-design ring (8.6 GB
# on the GPU). Otherwise the 32^3 recipe: valid designs only, lr 5e-4, beta 0.02, weighted CE 0.1.
model:
  grid: 64
  latent_size: 512
  channels: [8, 12, 16, 32, 64]
  levels: 4
  blocks: 1
  top_blocks: 0
  pool_channels: 256
  coordinates: true
train:
  steps: 12000
  batch_size: 64
  lr: 5.0e-4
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
