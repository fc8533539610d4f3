# Evo by demo on Upright Locomotion, Demo 1, the 8-DoF radially symmetric quadruped (quadruped-radial-8dof).
# CoSteering: the demo's latent prior (Eq. 8) and its pretrained expert frozen in as expert 0 (Eq. 9).
# Reduced scale: configs/repro/base16.yaml (16^3, shipped VAE, 40 generations, population 16 + 4 elites,
# 4 s episodes, reduced-4 controller) with the demo block below; diversity loss 0.01 as repro-16's moe4.
# The expert: the shipped one (eco/assets/experts/quadruped-radial-8dof-16.pt, its sidecar .json says how it was
# trained: configs/pretrain/demo1-16.yaml); an expert of reduced-4's expert-0 architecture.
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
