# Condition upright-baseline of the sweep in /work/sweep-16/runs/repro-16-seeds: /work/sweep-16/configs/repro/base16.yaml with the overrides
# {"task": "upright", "policy_preset": "reduced-1", "ppo": {"diversity_weight": 0.0}}. Its trials run python -m eco.run --config THIS_FILE --seed K.
task: upright
grid: 16
vae_checkpoint: shipped
generations: 40
episode_seconds: 4.0
voxel_samples: 512
policy_preset: reduced-1
evo:
  population_size: 16
  elite_count: 4
ppo:
  learning_epochs: 3
  batch_size: 64
  steps_per_epoch: 10
  diversity_weight: 0.0
