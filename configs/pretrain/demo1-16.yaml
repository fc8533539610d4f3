# Pretraining the Demo 1 expert (quadruped-radial-8dof) at 16^3 for the reduced evo-by-demo matrix
# (configs/repro/*-demo1.yaml): expert 0 of reduced-4, so it plugs into those runs' mixture.
#   python -m eco.run.pretrain --config configs/pretrain/demo1-16.yaml --out runs/pretrain-demo1
# gamma, lambda, the entropy bonus, w_act, eta_cos and h_min are the paper's selected values
# (Appx. B, Table 6). Unlike Table 6: w_stand = w_height = 0.05 (Table 4's grid ends at 0.02): the
# shipped expert must walk upright. Measured on the CPU, Demo 1, 70 iterations each (2026-12-17):
# at 0.02 the best validation moved +0.78 m in 10 s upright 5% (return 8.2 > 4.0 for standing);
# at 0.1 a stander (20.0) outranked an upright mover (+0.31 m, 83% upright: 19.8). At 0.05 the
# order is walker (mover 11.4) > stander (10) > the tumbler (8.3). Learning rates
# actor 3e-4, critic 1e-3 (Table 5's grid) instead of 6e-5, for a
# budget of minutes rather than the paper's 600 updates. Not in the paper: bootstrap_time_limit
# (the episode end is a time limit, so the returns end with gamma V(s_T): eco/run/pretrain/config.py).
# The kept expert: the best validation return among those upright 80% of the time (the paper:
# "without frequent falls"; the walking test's uprightness), if any is.
# Not in the paper: the gait warm start (eco/run/pretrain/gait.py). PPO alone on a CPU budget
# does not find a gait (Demo 1, 2026-12-17: 244 iterations of 8 copies and 50 of 32 copies left the
# most probable actions standing, +0.03 m in 10 s); 256 random open-loop gaits scored by Eq. 10,
# 3000 imitation steps of the best, then PPO on Eq. 10 as above (Demo 1: the imitating expert
# moved +0.80 m upright, PPO took it to +1.22 m by iteration 20). 32 copies (1280 samples per
# iteration, each used 4 times by the 40 x 128 minibatches) rather than 8 (16 times).
demo: quadruped-radial-8dof
grid: 16
policy_preset: reduced-4
robots: 32
episode_seconds: 4.0
voxel_samples: 512
iterations: 100
reward: {move: 1.0, stand: 0.05, height: 0.05, act: 1.0e-4, eta_cos: 0.9, h_min: 0.15}
ppo: {gamma: 0.99, gae_lambda: 0.95, entropy_weight: 0.01, actor_lr: 3.0e-4, critic_lr: 1.0e-3, batch_size: 128, steps_per_epoch: 40}
validation: {every: 5, robots: 2, deterministic: true, seconds: 10.0, min_upright_fraction: 0.8}
bootstrap_time_limit: true
warm_start: {candidates: 256, steps: 3000, lr: 2.0e-3}
