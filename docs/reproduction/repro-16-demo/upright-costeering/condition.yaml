# Condition upright-costeering of the sweep in /work/main/runs/repro-16-demo: /work/main/configs/repro/base16.yaml with the overrides
# {"task": "upright", "policy_preset": "reduced-4", "ppo": {"diversity_weight": 0.01}, "demo": {"name": "quadruped-radial-8dof", "predesign": true, "pretrained_expert": "shipped", "alpha": 2.0}}. Its trials run python -m eco.run --config THIS_FILE --seed K.
task: upright
grid: 16
vae_checkpoint: shipped
generations: 40
episode_seconds: 4.0
voxel_samples: 512
policy_preset: reduced-4
evo:
  population_size: 16
  elite_count: 4
ppo:
  learning_epochs: 3
  batch_size: 64
  steps_per_epoch: 10
  diversity_weight: 0.01
demo:
  name: quadruped-radial-8dof
  predesign: true
  pretrained_expert: shipped
  alpha: 2.0
