# The resolved sweep, written by python -m eco.sweep from /work/sweep-16/configs/sweeps/repro-16-seeds.yaml.
# Base paths are absolute; rerun it with: python -m eco.sweep THIS_FILE --out THIS_DIRECTORY
description: claims 1-3 at reduced scale (16^3, reduced-K controllers, 40 generations),
  seeds 5..14
source: /work/sweep-16/configs/sweeps/repro-16-seeds.yaml
program: run
seeds:
- 5
- 6
- 7
- 8
- 9
- 10
- 11
- 12
- 13
- 14
baseline: null
resources:
  num_cpus: 1.0
  num_gpus: null
conditions:
  flat-moe4:
    description: Flat Ground, ECo-MoE, 4 experts (reduced-4), diversity loss
    base: /work/sweep-16/configs/repro/base16.yaml
    overrides:
      task: flat
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.01
  flat-baseline:
    description: Flat Ground, non-modular baseline, 1 expert (reduced-1)
    base: /work/sweep-16/configs/repro/base16.yaml
    overrides:
      task: flat
      policy_preset: reduced-1
      ppo:
        diversity_weight: 0.0
  upright-moe4:
    description: Upright Locomotion, ECo-MoE, 4 experts (reduced-4), diversity loss
    base: /work/sweep-16/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.01
  upright-baseline:
    description: Upright Locomotion, non-modular baseline, 1 expert (reduced-1)
    base: /work/sweep-16/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-1
      ppo:
        diversity_weight: 0.0
  potholes-moe4:
    description: Potholes, ECo-MoE, 4 experts (reduced-4), diversity loss
    base: /work/sweep-16/configs/repro/base16.yaml
    overrides:
      task: potholes
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.01
  potholes-baseline:
    description: Potholes, non-modular baseline, 1 expert (reduced-1)
    base: /work/sweep-16/configs/repro/base16.yaml
    overrides:
      task: potholes
      policy_preset: reduced-1
      ppo:
        diversity_weight: 0.0
