# The embedded default of `python -m eco.run`: a small run that finishes on 2 CPU cores in
# minutes. Every other field keeps its dataclass default (eco/run/config.py); see
# configs/paper/ for the paper's settings.
task: flat
grid: 16
generations: 6
episode_seconds: 3.0
voxel_samples: 256
policy_preset: small-4
evo:
  population_size: 8
  elite_count: 2
ppo:
  learning_epochs: 2
  batch_size: 64
  steps_per_epoch: 8
