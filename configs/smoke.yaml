# CI smoke run: two tiny generations end to end on CPU in well under two minutes.
task: flat
grid: 16
generations: 2
episode_seconds: 1.0
voxel_samples: 64
policy_preset: small-4
policy:
  expert:
    head_widths: [16]
evo:
  population_size: 4
  elite_count: 1
ppo:
  learning_epochs: 1
  batch_size: 16
  steps_per_epoch: 2
