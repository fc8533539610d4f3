# The 16^3 VAE recipe, from scratch, and stage 1 of the shipped embedded-default VAE
# (eco/assets/vae/grid16.pt). The shipped model was trained in four stages, each continuing the
# previous export (--init) with this file and --set overrides: g16b (this file as it stands, one
# H100, 14 min, 1.05M designs), f16 and h16 (H100, 25 min, 7.2M designs), v16 (CPU, 65 min, 179k
# designs with train.valid_only). Each stage's exact command and held-out metrics are in the
# "lineage" of eco/assets/vae/grid16.json; a test checks that the checkpoint's config is this file
# with the last stage's overrides. Defaults live in eco/genome/config.py; this file only overrides.
# Deviations from the reference loss, chosen for a budget of ~1e6-1e7 designs instead of 1.28e7:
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
