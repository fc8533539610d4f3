# Ablation: 2 experts at the matched parameter budget (Table 3).
task: upright
grid: 64
voxel_size: 0.01
generations: 120
vae_checkpoint: shipped  # eco/assets/vae/grid64.pt, the VAE shipped for grid 64 (configs/vae/grid64-coarse.yaml; scripts/gpu/vae64.sh trains a finer one)
policy_preset: paper-2
evo: {population_size: 64, elite_count: 4}
ppo: {learning_epochs: 5, batch_size: 128, steps_per_epoch: 40}
