# Evo by demo, CoSteering: Demo 1 as the latent prior (Eq. 8) and its pretrained expert frozen in
# as expert 0 (fitness augmented by the compatibility score squared, Eq. 9).
task: upright
grid: 64
voxel_size: 0.01
generations: 120
vae_checkpoint: shipped  # eco/assets/vae/grid64.pt, the VAE shipped for grid 64 (scripts/gpu/vae64.sh trains it)
policy_preset: paper-4
evo: {population_size: 64, elite_count: 4}
ppo: {learning_epochs: 5, batch_size: 128, steps_per_epoch: 40, micro_batch_size: 16}
demo:
  name: quadruped-radial-8dof
  predesign: true
  pretrained_expert: experts/quadruped-radial-8dof.pt
  alpha: 2.0
