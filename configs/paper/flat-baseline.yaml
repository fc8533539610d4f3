# The paper's flat task with the non-modular baseline (1 expert).
# 64^3 designs at 1 cm, latent 512 (the shipped 64^3 VAE, eco/assets/vae/grid64.pt),
# population 64 + top-4 elites, 5 learning epochs of PPO (batch 128, 40 steps), 10 s episodes.
task: flat
grid: 64
voxel_size: 0.01
generations: 120
vae_checkpoint: shipped  # eco/assets/vae/grid64.pt, the VAE shipped for grid 64 (configs/vae/grid64-coarse.yaml; scripts/gpu/vae64.sh trains a finer one)
episode_seconds: 10.0
voxel_samples: 5000
policy_preset: paper-1
evo:
  population_size: 64
  elite_count: 4
ppo:
  learning_epochs: 5
  batch_size: 128
  steps_per_epoch: 40
  diversity_weight: 0.0
