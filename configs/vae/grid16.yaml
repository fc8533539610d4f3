# The shipped embedded-default VAE (eco/assets/vae/grid16.pt): 16^3, latent 512, trained on one
# H100 in 14 minutes (run g16b of configs/vae/gpu-sweep.sh, 1.05M fresh designs; the exact command
# is in eco/assets/vae/grid16.json). Defaults live in eco/genome/config.py; this file only overrides.
# Deviations from the reference loss, chosen for a budget of ~1e6 designs instead of 1.28e7:
# beta 0.02 (KL averaged over 512 dims weighs ~8x a voxel's CE at 16^3 with beta 1; 0.1 on the CPU
# budget, 0.02 kept the random-latent valid fraction at 0.63 on the GPU) and the class-weighted CE
# at weight 0.1 (at 1 it stalled occupied IoU near 0.43; docs/benchmarks.md). Coordinate input
# channels are on. data_workers 4 generate designs in parallel (the GPU run was data-bound); on a
# 2-core CPU set train.data_workers=0.
model:
  grid: 16
  latent_size: 512
  width: 16
  levels: 2
  blocks: 1
  pool_channels: 256
  coordinates: true
train:
  steps: 8166
  batch_size: 128
  lr: 1.0e-3
  warmup_steps: 200
  beta: 0.02
  beta_warmup_steps: 500
  weighted_ce: 0.1
  eval_every: 4666
  eval_count: 256
  checkpoint_every: 2333
  stats_count: 2000
  data_workers: 4
