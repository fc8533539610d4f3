# Base config of configs/sweeps/repro-16.yaml (issue 17: the paper's claims at reduced scale): the
# paper's design (configs/paper/*.yaml) at 16^3 on the shipped VAE, sized for a 2-core CPU.
# Where it differs from the paper (64^3 at 1 cm, 120 generations, population 64 + 4 elites, 10 s
# episodes, 5000 voxel samples, 5 PPO learning epochs of batch 128 x 40 steps, the paper-K
# controllers of Table 3): see the numbers below and the sweep file's header. Kept as in the
# paper: CMA-ES with re-evaluated elites, several PPO learning epochs per generation, peak fitness
# (evo.fitness_signal default), the default fitness config (Upright's low-voxel term), matched
# parameter budgets across K (the reduced-K presets, eco/policy/config.py).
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
