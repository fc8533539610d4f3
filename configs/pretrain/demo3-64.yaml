# Pretraining the Demo 3 expert (quadruped-bilateral-8dof) at the paper's scale (Appx. B) for
# configs/paper/upright-{pretrainonly,costeering}-demo3.yaml: expert 0 of paper-4 at 64^3 (1 cm).
#   python -m eco.run.pretrain --config configs/pretrain/demo3-64.yaml --device cuda --out runs/pretrain-demo3-64
# The paper's selected values (Table 6): learning rates 6e-5, GAE lambda 0.95, entropy 0.01, gamma
# 0.99, w_stand = w_height = 0.005, w_act = 1e-4, h_min 0.15 m; "the same PPO training batch size,
# steps per epoch, and total epochs as the base tasks": batch 128 x 40 steps, 120 x 5 = 600
# updates; 64 copies (the base task's population) of 10 s episodes, 5000 voxel samples.
demo: quadruped-bilateral-8dof
grid: 64
voxel_size: 0.01
vae_checkpoint: shipped  # eco/assets/vae/grid64.pt, the VAE shipped for grid 64 (as configs/paper/*.yaml)
policy_preset: paper-4
robots: 64
episode_seconds: 10.0
voxel_samples: 5000
iterations: 600
reward: {move: 1.0, stand: 0.005, height: 0.005, act: 1.0e-4, eta_cos: 0.9, h_min: 0.15}
ppo: {gamma: 0.99, gae_lambda: 0.95, entropy_weight: 0.01, actor_lr: 6.0e-5, critic_lr: 6.0e-5, batch_size: 128, steps_per_epoch: 40}
validation: {every: 10, robots: 8, deterministic: true, seconds: 10.0}
