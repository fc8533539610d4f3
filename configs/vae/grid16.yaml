# The shipped embedded-default VAE (eco/assets/vae/grid16.pt): 16^3, latent 512, trained on one
# CPU core in under an hour. Defaults live in eco/genome/config.py; this file only overrides.
model:
  grid: 16
  latent_size: 512
  width: 16
  levels: 2
  blocks: 1
  pool_channels: 256
train:
  steps: 4000
  batch_size: 16
  lr: 1.0e-3
  warmup_steps: 100
  beta: 1.0
  beta_warmup_steps: 500
  eval_every: 250
  eval_count: 256
  checkpoint_every: 250
  stats_count: 1000
