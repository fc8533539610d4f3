# Pretraining the Demo 3 expert (quadruped-bilateral-8dof) at 16^3 for the reduced evo-by-demo matrix
# (configs/repro/*-demo3.yaml): expert 0 of reduced-4, so it plugs into those runs' mixture.
#   python -m eco.run.pretrain --config configs/pretrain/demo3-16.yaml --out runs/pretrain-demo3
# gamma, lambda, the entropy bonus, w_act, eta_cos and h_min are the paper's selected values
# (Appx. B, Table 6). Unlike Table 6: w_stand = w_height = 0.1 (Table 4's grid ends at 0.02): the
# shipped expert must walk upright, and at 0.02 it learnt to move lying down. Measured on the CPU,
# Demo 1, 70 iterations (10 CPU-min, 2026-12-17): its best validation moved the COM +0.78 m in
# 10 s upright 5% of the time (return 8.2 > 4.0 for standing still). At 0.1 a step, standing
# (0.2 / step) beats tumbling forward slower than 0.2 m/s, and walking beats both. Learning rates
# actor 3e-4, critic 1e-3 (Table 5's grid) instead of 6e-5, for a
# budget of minutes rather than the paper's 600 updates. Not in the paper: bootstrap_time_limit
# (the episode end is a time limit, so the returns end with gamma V(s_T): eco/run/pretrain/config.py).
# The kept expert: the best validation return among those upright 80% of the time (the paper:
# "without frequent falls"; the walking test's uprightness), if any is.
demo: quadruped-bilateral-8dof
grid: 16
policy_preset: reduced-4
robots: 8
episode_seconds: 4.0
voxel_samples: 512
iterations: 70
reward: {move: 1.0, stand: 0.1, height: 0.1, act: 1.0e-4, eta_cos: 0.9, h_min: 0.15}
ppo: {gamma: 0.99, gae_lambda: 0.95, entropy_weight: 0.01, actor_lr: 3.0e-4, critic_lr: 1.0e-3, batch_size: 128, steps_per_epoch: 40}
validation: {every: 5, robots: 2, deterministic: true, seconds: 10.0, min_upright_fraction: 0.8}
bootstrap_time_limit: true
