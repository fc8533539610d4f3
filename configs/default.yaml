# The embedded default of `python -m eco.run`: a small run on the shipped 16^3 VAE that finishes
# on 2 CPU cores in a few minutes (docs/benchmarks.md has the measured time). Every other field
# keeps its dataclass default (eco/run/config.py); configs/paper/ holds the paper's settings.
task: flat
grid: 16
generations: 15
episode_seconds: 4.0
voxel_samples: 512
policy_preset: small-4
evo:
  population_size: 16
  elite_count: 4
ppo:
  learning_epochs: 3
  batch_size: 64
  steps_per_epoch: 10
