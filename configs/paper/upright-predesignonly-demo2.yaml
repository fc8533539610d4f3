# Evo by demo on Upright Locomotion, Demo 2, the 4-DoF bilaterally symmetric quadruped (quadruped-bilateral-4dof).
# PredesignOnly: CMA-ES from the demo's latent prior (Eq. 8), no pretrained expert.
# The paper's settings (configs/paper/upright-moe.yaml): 64^3 at 1 cm, 120 generations, population 64 + 4 elites,
# paper-4 controller, 5 learning epochs of PPO (batch 128, 40 steps), 10 s episodes.
task: upright
grid: 64
voxel_size: 0.01
generations: 120
vae_checkpoint: shipped  # eco/assets/vae/grid64.pt, the VAE shipped for grid 64 (configs/vae/grid64-coarse.yaml; scripts/gpu/vae64.sh trains a finer one)
episode_seconds: 10.0
voxel_samples: 5000
policy_preset: paper-4
evo:
  population_size: 64
  elite_count: 4
ppo:
  learning_epochs: 5
  batch_size: 128
  steps_per_epoch: 40

demo:
  name: quadruped-bilateral-4dof
  predesign: true
  alpha: 2.0
