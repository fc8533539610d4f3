# Issue 17: claims 1-3 at a larger scale than repro-16.yaml, for a GPU machine: 16^3 designs on the
# shipped VAE (no 32^3 or 64^3 model meets its bar yet: issue 19), the paper's population, episode,
# PPO and controller sizes. 6 conditions x 5 seeds = 30 trials:
#   python -m eco.sweep configs/sweeps/repro-16-gpu.yaml --out runs/repro-16-gpu --device cuda --workers 1
# then python scripts/publish_reproduction.py runs/repro-16-gpu (eco.analysis reads it beside the
# CPU sweeps; its conditions are qualified by the folder name, repro-16-gpu).
#
# Sizes, the paper's in brackets where they differ: 16^3 at 4 cm (64^3 at 1 cm); 40 generations
# (120); population 64 + the 4 best of the previous generation re-evaluated (as the paper); 10 s
# episodes (as the paper); 1024 voxel samples per robot (5000; a 16^3 body has at most 4096
# voxels); 5 PPO learning epochs of batch 128 x 40 steps (as the paper); the paper's controllers,
# paper-4 (4 x 0.640M actor parameters) and paper-1 (2.563M), 2.038M critic (Table 3).
# Cost: not measured on a GPU yet. On the 2-core CPU (one torch thread, 2026-12-23, 14:28-15:18 UTC)
# generation 0 of upright-moe4 had not finished its learning phase (5 rollouts of 68 robots x 10 s,
# 5 x 40 PPO steps of batch 128 with paper-4) after 50 min, so a trial is more than 33 CPU-hours
# there: this is a GPU sweep. Time one generation first, on the GPU machine:
#   python -m eco.run --config configs/repro/base16.yaml --device cuda --out /tmp/g1 task=upright
#     policy_preset=paper-4 ppo.diversity_weight=0.01 episode_seconds=10.0 voxel_samples=1024
#     evo.population_size=64 evo.elite_count=4 ppo.learning_epochs=5 ppo.batch_size=128
#     ppo.steps_per_epoch=40 generations=1
description: claims 1-3 at the paper's population, episode, PPO and controller sizes (16^3)
base: ../repro/base16.yaml
seeds: 5
conditions:
  flat-moe4:
    description: Flat Ground, ECo-MoE, 4 experts (paper-4), diversity loss, the paper's sizes at 16^3
    overrides: {task: flat, policy_preset: paper-4, ppo.diversity_weight: 0.01, episode_seconds: 10.0, voxel_samples: 1024, evo.population_size: 64, evo.elite_count: 4, ppo.learning_epochs: 5, ppo.batch_size: 128, ppo.steps_per_epoch: 40}
  flat-baseline:
    description: Flat Ground, non-modular baseline, 1 expert (paper-1), the paper's sizes at 16^3
    overrides: {task: flat, policy_preset: paper-1, ppo.diversity_weight: 0.0, episode_seconds: 10.0, voxel_samples: 1024, evo.population_size: 64, evo.elite_count: 4, ppo.learning_epochs: 5, ppo.batch_size: 128, ppo.steps_per_epoch: 40}
  upright-moe4:
    description: Upright Locomotion, ECo-MoE, 4 experts (paper-4), diversity loss, the paper's sizes at 16^3
    overrides: {task: upright, policy_preset: paper-4, ppo.diversity_weight: 0.01, episode_seconds: 10.0, voxel_samples: 1024, evo.population_size: 64, evo.elite_count: 4, ppo.learning_epochs: 5, ppo.batch_size: 128, ppo.steps_per_epoch: 40}
  upright-baseline:
    description: Upright Locomotion, non-modular baseline, 1 expert (paper-1), the paper's sizes at 16^3
    overrides: {task: upright, policy_preset: paper-1, ppo.diversity_weight: 0.0, episode_seconds: 10.0, voxel_samples: 1024, evo.population_size: 64, evo.elite_count: 4, ppo.learning_epochs: 5, ppo.batch_size: 128, ppo.steps_per_epoch: 40}
  potholes-moe4:
    description: Potholes, ECo-MoE, 4 experts (paper-4), diversity loss, the paper's sizes at 16^3
    overrides: {task: potholes, policy_preset: paper-4, ppo.diversity_weight: 0.01, episode_seconds: 10.0, voxel_samples: 1024, evo.population_size: 64, evo.elite_count: 4, ppo.learning_epochs: 5, ppo.batch_size: 128, ppo.steps_per_epoch: 40}
  potholes-baseline:
    description: Potholes, non-modular baseline, 1 expert (paper-1), the paper's sizes at 16^3
    overrides: {task: potholes, policy_preset: paper-1, ppo.diversity_weight: 0.0, episode_seconds: 10.0, voxel_samples: 1024, evo.population_size: 64, evo.elite_count: 4, ppo.learning_epochs: 5, ppo.batch_size: 128, ppo.steps_per_epoch: 40}
