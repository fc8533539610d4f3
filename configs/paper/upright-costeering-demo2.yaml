# Evo by demo on Upright Locomotion, Demo 2, the 4-DoF bilaterally symmetric quadruped (quadruped-bilateral-4dof).
# CoSteering: the demo's latent prior (Eq. 8) and its pretrained expert frozen in as expert 0 (Eq. 9).
# The paper's settings (configs/paper/upright-moe.yaml): 64^3 at 1 cm, 120 generations, population 64 + 4 elites,
# paper-4 controller, 5 learning epochs of PPO (batch 128, 40 steps), 10 s episodes.
# The expert: python -m eco.run.pretrain --config configs/pretrain/demo2-64.yaml --out runs/pretrain-demo2-64
# then copy runs/pretrain-demo2-64/expert.pt to experts/quadruped-bilateral-4dof-64.pt.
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
  pretrained_expert: experts/quadruped-bilateral-4dof-64.pt
  alpha: 2.0
