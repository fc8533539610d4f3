# 32^3 VAE for one GPU. Measured on an H100 (2026-12-12, docs/benchmarks.md "The 32^3 lineage", row g32): with
# train.steps=9333 train.data_workers=5, 14 minutes next to two 16^3 runs, occupied / bone IoU
# 0.849 / 0.637, random-latent valid fraction 0.427; the 24000 x 64 designs here would take about 13 minutes alone
# (estimate from the 2091 designs/s model step, with 14 data workers feeding it).
# beta 0.02 at 32^3 gives the KL the same weight per voxel as beta 0.16 at 16^3.
# Width 12 keeps the fp16 export near 10 MB so that it can travel back from the GPU machine.
model:
  grid: 32
  latent_size: 512
  width: 12
  levels: 3
  blocks: 1
  pool_channels: 256
  coordinates: false
train:
  steps: 24000
  batch_size: 64
  lr: 1.0e-3
  warmup_steps: 200
  beta: 0.02
  weighted_ce: 0.1
  beta_warmup_steps: 1000
  eval_every: 2000
  eval_count: 256
  checkpoint_every: 2000
  stats_count: 2000
  data_workers: 14
