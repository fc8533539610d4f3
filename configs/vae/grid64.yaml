# The reference VAE (reference-facts.md, "VAE"): 64^3, latent 512, 32 -> 64 -> 128 -> 256 channels,
# three levels to an 8^3 bottleneck, AdamW lr 3e-5, batch 32 (8 per GPU x 4), ~12.8M designs
# (400k steps at batch 32). Not trained here: docs/benchmarks.md estimates its cost (19.5 H100-hours).
# The 64^3 model this project trains is the compact one grown from 32^3: configs/vae/grid64-grow.yaml.
model:
  grid: 64
  latent_size: 512
  width: 32
  levels: 3
  blocks: 1
  pool_channels: 256
train:
  steps: 400000
  batch_size: 32
  lr: 3.0e-5
  warmup_steps: 0
  lr_final_fraction: 1.0
  beta: 1.0
  beta_warmup_steps: 0
  eval_every: 10000
  eval_count: 1000
  checkpoint_every: 5000
  stats_count: 2000
  data_workers: 15
