# The resolved sweep, written by python -m eco.sweep from /work/main/configs/sweeps/repro-16.yaml.
# Base paths are absolute; rerun it with: python -m eco.sweep THIS_FILE --out THIS_DIRECTORY
description: the paper's claims at reduced scale (16^3, reduced-K controllers, 40
  generations)
source: /work/main/configs/sweeps/repro-16.yaml
program: run
seeds:
- 0
- 1
- 2
- 3
- 4
baseline: null
resources:
  num_cpus: 1.0
  num_gpus: null
conditions:
  flat-moe4:
    description: Flat Ground, ECo-MoE, 4 experts (reduced-4), diversity loss
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: flat
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.01
  flat-baseline:
    description: Flat Ground, non-modular baseline, 1 expert (reduced-1)
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: flat
      policy_preset: reduced-1
      ppo:
        diversity_weight: 0.0
  upright-moe4:
    description: Upright Locomotion, ECo-MoE, 4 experts (reduced-4), diversity loss
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.01
  upright-baseline:
    description: Upright Locomotion, non-modular baseline, 1 expert (reduced-1)
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-1
      ppo:
        diversity_weight: 0.0
  potholes-moe4:
    description: Potholes, ECo-MoE, 4 experts (reduced-4), diversity loss
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: potholes
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.01
  potholes-baseline:
    description: Potholes, non-modular baseline, 1 expert (reduced-1)
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: potholes
      policy_preset: reduced-1
      ppo:
        diversity_weight: 0.0
  upright-moe4-nodiv:
    description: Upright Locomotion, ECo-MoE, 4 experts without the diversity loss
      (Eq. 5 weight 0)
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.0
  upright-moe2:
    description: Upright Locomotion, ECo-MoE, 2 experts (reduced-2, matched budget),
      diversity loss
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-2
      ppo:
        diversity_weight: 0.01
  upright-moe8:
    description: Upright Locomotion, ECo-MoE, 8 experts (reduced-8, matched budget),
      diversity loss
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-8
      ppo:
        diversity_weight: 0.01
  upright-predesign:
    description: Upright Locomotion, evo by demo PredesignOnly, CMA-ES from Demo 1's
      latent prior (Eq. 8); ECo-MoE, 4 experts
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.01
      demo:
        name: quadruped-radial-8dof
        predesign: true
  upright-moe4-whole:
    description: Upright Locomotion, ECo-MoE, 4 experts, policy.mixture_form whole_action
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.01
      policy:
        mixture_form: whole_action
