# Not in the paper: ECo-MoE on the upright task with Eq. 4 read as a mixture of whole-action
# policies (log pi(a) = logsumexp_k(log w_k + sum_j log pi^k_j(a_j)); policy.mixture_form in
# eco/policy/config.py) instead of the default per-joint mixture. Otherwise upright-moe.yaml.
task: upright
grid: 64
voxel_size: 0.01
generations: 120
vae_checkpoint: shipped  # eco/assets/vae/grid64.pt, the VAE shipped for grid 64 (configs/vae/grid64-coarse.yaml; scripts/gpu/vae64.sh trains a finer one)
episode_seconds: 10.0
voxel_samples: 5000
policy_preset: paper-4
policy: {mixture_form: whole_action}
evo:
  population_size: 64
  elite_count: 4
ppo:
  learning_epochs: 5
  batch_size: 128
  steps_per_epoch: 40
