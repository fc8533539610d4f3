# The 32^3 recipe of scripts/gpu/vae32.sh: the shipped 16^3 model grown by one level
# (eco genome train --grow eco/assets/vae/grid16.pt; eco/genome/grow.py), trained on
# valid designs only, each reused and seen in random cube symmetries. Why, from the history in
# docs/benchmarks.md:
# - from scratch, 32^3 learns like 16^3 (g32: 0.849 / 0.637 after 597k designs; g16b: 0.846 /
#   0.655 after 1.05M), and 16^3 needed ~8M designs to reach the bar: more than a 20-minute window
#   gives. The generator scales every body to the grid, so a 32^3 design is a 16^3 one at twice the
#   resolution: levels 1-3 here have the shipped model's channels (16, 32, 64) and start from
#   its weights, latent heads and genome basis; only the full-resolution layers are new (12
#   channels at 32^3, as g32's width 12).
# - valid designs only (train.valid_only) and the principal-axes genome basis lifted the 16^3
#   random-latent valid fraction from 0.30 to 0.55 (stages v16, vg16).
# - valid 32^3 designs cost about 1.9 generated designs and as many compiles each: a data worker
#   makes roughly 90/s on the device machine, 4 workers ~350/s, against thousands per second of
#   model step. train.reuse presents each fresh design R times on average (R fitted by vae32.sh
#   to model rate / data rate), each time in one of the 48 cube symmetries (train.augment: the
#   generator is isotropic and the compiler geometric, so neither distribution nor validity change).
# - batch 256 and peak lr 5e-4 as the 16^3 continuations (f16); beta 0.02 as g32 (a 32^3 design's
#   per-voxel CE is lower: half the boundary fraction of 16^3), at full weight from the start (the
#   latent already has its structure); class-weighted CE 0.1 as every shipped stage.
model:
  grid: 32
  latent_size: 512
  channels: [12, 16, 32, 64]
  levels: 3
  blocks: 1
  pool_channels: 256
  coordinates: true
train:
  steps: 12000
  batch_size: 256
  lr: 5.0e-4
  warmup_steps: 400
  beta: 0.02
  beta_warmup_steps: 0
  weighted_ce: 0.1
  valid_only: true
  reuse: 4
  pool_size: 131072
  augment: true
  eval_every: 2000
  eval_count: 256
  checkpoint_every: 500
  stats_count: 2000
  data_workers: 4
