# Issue 17: the paper's claims at reduced scale (16^3, CPU). 11 conditions x 5 seeds = 55 trials:
#   python -m eco.sweep configs/sweeps/repro-16.yaml --out runs/repro-16 --workers 2
# then eco analysis compact runs/repro-16 --out docs/reproduction/repro-16 --finished-only (the compact copy to
# commit; a later session continues with --skip-finished-in docs/reproduction/repro-16), python -m eco.analysis
# docs/reproduction/repro-16 --out runs/report and eco analysis claims docs/reproduction/repro-16.
#
# Sizes (base: ../repro/base16.yaml), the paper's in brackets: 16^3 designs on the shipped VAE
# (64^3 at 1 cm); 40 generations (120); CMA-ES population 16 + the 4 best of the previous
# generation re-evaluated (64 + 4); 4 s episodes = 40 control steps (10 s); 512 voxel samples per
# robot (5000); 3 PPO learning epochs per generation of batch 64 x 10 steps (5 of 128 x 40); the
# reduced-K controllers (every width of the paper's Table 3 presets / 4, totals in Table 3's
# proportions: 1 x 127.0k, 2 x 59.0k, 4 x 30.0k, 8 x 15.2k actor parameters, critic 104.9k for
# every K; eco/policy/config.py REDUCED_EXPERTS) instead of 1 x 2.563M ... 8 x 0.304M and a
# 2.038M critic. As in the paper: peak fitness (evo.fitness_signal default), the default fitness
# config (Upright's low-voxel term, upright_fitness: continuous; the paper gives no formula),
# diversity loss 0.01 for the mixtures and 0 for the 1-expert baseline, 5 trials per condition.
#
# Measured cost on this 2-core CPU (torch_threads 1, one trial at a time, the other core busy
# with other work): 3 generations of each kind: 5-7 s for generation 0 (16 designs, ~30% valid),
# then 8-16 s per generation (20 designs, 55-90% valid: about 0.6-0.8 s per valid design; flat
# reduced-4 8-10 s, flat reduced-1 11-12 s, upright reduced-8 9-11 s, potholes reduced-4 10-16 s,
# upright whole_action reduced-4 9-15 s); upright predesign reduced-4 22-23 s (its demo bodies are
# larger). A first attempt at 50 generations (flat-moe4/seed-0, 18 generations, load average 3-4.6
# on the 2 cores) took 13-34 s per generation, 19 s on average. So: ~17 s x 40 = ~11 min per
# trial, ~20 min for a predesign trial; the sweep 50 x 11 + 5 x 20 = ~650 min = ~11 core-hours:
# ~5.5 h with 2 workers, ~11 h with 1.
#
# Claim (6)'s other variants, PretrainOnly and CoSteering, need the shipped Demo 1 expert: they are
# the second sweep, configs/sweeps/repro-16-demo.yaml (same sizes; eco.analysis reads both).
description: the paper's claims at reduced scale (16^3, reduced-K controllers, 40 generations)
base: ../repro/base16.yaml
seeds: 5
conditions:
  # (1) Flat Ground: no significant difference between ECo-MoE and the baseline
  flat-moe4:
    description: Flat Ground, ECo-MoE, 4 experts (reduced-4), diversity loss
    overrides: {task: flat, policy_preset: reduced-4, ppo.diversity_weight: 0.01}
  flat-baseline:
    description: Flat Ground, non-modular baseline, 1 expert (reduced-1)
    overrides: {task: flat, policy_preset: reduced-1, ppo.diversity_weight: 0.0}
  # (2) Upright Locomotion: ECo-MoE increases evolvability
  upright-moe4:
    description: Upright Locomotion, ECo-MoE, 4 experts (reduced-4), diversity loss
    overrides: {task: upright, policy_preset: reduced-4, ppo.diversity_weight: 0.01}
  upright-baseline:
    description: Upright Locomotion, non-modular baseline, 1 expert (reduced-1)
    overrides: {task: upright, policy_preset: reduced-1, ppo.diversity_weight: 0.0}
  # (3) Potholes: ECo-MoE increases evolvability
  potholes-moe4:
    description: Potholes, ECo-MoE, 4 experts (reduced-4), diversity loss
    overrides: {task: potholes, policy_preset: reduced-4, ppo.diversity_weight: 0.01}
  potholes-baseline:
    description: Potholes, non-modular baseline, 1 expert (reduced-1)
    overrides: {task: potholes, policy_preset: reduced-1, ppo.diversity_weight: 0.0}
  # (4) ablation: the routing diversity loss
  upright-moe4-nodiv:
    description: Upright Locomotion, ECo-MoE, 4 experts without the diversity loss (Eq. 5 weight 0)
    overrides: {task: upright, policy_preset: reduced-4, ppo.diversity_weight: 0.0}
  # (5) ablation: the number of experts at the matched parameter budget
  upright-moe2:
    description: Upright Locomotion, ECo-MoE, 2 experts (reduced-2, matched budget), diversity loss
    overrides: {task: upright, policy_preset: reduced-2, ppo.diversity_weight: 0.01}
  upright-moe8:
    description: Upright Locomotion, ECo-MoE, 8 experts (reduced-8, matched budget), diversity loss
    overrides: {task: upright, policy_preset: reduced-8, ppo.diversity_weight: 0.01}
  # (6) evo by demo, Demo 1: PredesignOnly (PretrainOnly and CoSteering: see the header)
  upright-predesign:
    description: Upright Locomotion, evo by demo PredesignOnly, CMA-ES from Demo 1's latent prior (Eq. 8); ECo-MoE, 4 experts
    overrides:
      task: upright
      policy_preset: reduced-4
      ppo.diversity_weight: 0.01
      demo: {name: quadruped-radial-8dof, predesign: true}
  # (7) not in the paper: Eq. 4 read as a mixture of whole-action policies
  upright-moe4-whole:
    description: Upright Locomotion, ECo-MoE, 4 experts, policy.mixture_form whole_action
    overrides: {task: upright, policy_preset: reduced-4, ppo.diversity_weight: 0.01, policy.mixture_form: whole_action}
resources:
  num_cpus: 1
