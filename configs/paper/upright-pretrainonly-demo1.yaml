# Evo by demo on Upright Locomotion, Demo 1, the 8-DoF radially symmetric quadruped (quadruped-radial-8dof).
# PretrainOnly: the pretrained expert frozen in as expert 0 (fitness times c^alpha, Eq. 9), CMA-ES from the VAE's latent statistics.
# The paper's settings (configs/paper/upright-moe.yaml): 64^3 at 1 cm, 120 generations, population 64 + 4 elites,
# paper-4 controller, 5 learning epochs of PPO (batch 128, 40 steps), 10 s episodes.
# The expert: python -m eco.run.pretrain --config configs/pretrain/demo1-64.yaml --out runs/pretrain-demo1-64
# then copy runs/pretrain-demo1-64/expert.pt to experts/quadruped-radial-8dof-64.pt.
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
  name: quadruped-radial-8dof
  predesign: false
  pretrained_expert: experts/quadruped-radial-8dof-64.pt
  alpha: 2.0
