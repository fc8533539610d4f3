# Smoke-sized sweep: the paper's comparison (ECo-MoE vs the 1-expert baseline vs evo by demo) at
# the CI smoke scale (configs/smoke.yaml: 16^3, population 4 + 1 elite, 1 s episodes), 4
# generations and 2 seeds per condition, so that eco.analysis has curves and seeds to compare.
# 6 trials; on a 2-core CPU: python -m eco.sweep configs/sweeps/smoke.yaml --out runs/smoke-sweep
# (the measured time is in the README's Sweeps section).
description: ECo-MoE vs 1-expert baseline vs evo by demo (predesign), smoke scale
base: ../smoke.yaml          # relative to this file
seeds: 2                     # seeds 0 and 1 (the paper: 5 trials per condition)
baseline: baseline           # eco.analysis compares the other conditions with it
overrides:                   # every condition
  generations: 4
conditions:
  moe:
    description: ECo-MoE, 4 small experts with the routing diversity loss (Eq. 5)
    overrides: {policy_preset: small-4, ppo.diversity_weight: 0.01}
  baseline:
    description: non-modular baseline, 1 expert (no routing, so no diversity loss)
    overrides: {policy_preset: small-1, ppo.diversity_weight: 0.0}
  predesign:
    description: evo by demo, CMA-ES starts at Demo 1's latent prior (Eq. 8); ECo-MoE controller
    overrides:
      policy_preset: small-4
      demo: {name: quadruped-radial-8dof, predesign: true}
resources:
  num_cpus: 1                # one torch thread per trial (torch_threads: 1)
