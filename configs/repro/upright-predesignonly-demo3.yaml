# Evo by demo on Upright Locomotion, Demo 3, the 8-DoF bilaterally symmetric quadruped (quadruped-bilateral-8dof).
# PredesignOnly: CMA-ES from the demo's latent prior (Eq. 8), no pretrained expert.
# Reduced scale: configs/repro/base16.yaml (16^3, shipped VAE, 40 generations, population 16 + 4 elites,
# 4 s episodes, reduced-4 controller) with the demo block below; diversity loss 0.01 as repro-16's moe4.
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
  name: quadruped-bilateral-8dof
  predesign: true
  alpha: 2.0
