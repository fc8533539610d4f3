# The shipped embedded-default VAE (eco/assets/vae/grid16.pt): 16^3, latent 512, trained on one
# shared CPU core in about an hour. Defaults live in eco/genome/config.py; this file only overrides.
# Deviations from the reference loss, chosen for a budget of ~1e5 designs instead of 1.28e7:
# beta 0.1 (KL averaged over 512 dims weighs ~8x a voxel's CE at 16^3 with beta 1) and the
# class-weighted CE at weight 0.1 (at 1 it stalled occupied IoU near 0.43; docs/benchmarks.md).
model:
  grid: 16
  latent_size: 512
  width: 16
  levels: 2
  blocks: 1
  pool_channels: 256
train:
  steps: 7000
  batch_size: 16
  lr: 1.0e-3
  warmup_steps: 100
  beta: 0.1
  beta_warmup_steps: 500
  weighted_ce: 0.1
  eval_every: 250
  eval_count: 256
  checkpoint_every: 250
  stats_count: 1000
