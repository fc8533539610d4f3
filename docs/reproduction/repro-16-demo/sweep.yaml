# The resolved sweep, written by python -m eco.sweep from /work/main/configs/sweeps/repro-16-demo.yaml.
# Base paths are absolute; rerun it with: python -m eco.sweep THIS_FILE --out THIS_DIRECTORY
description: evo by demo, Demo 1, with the pretrained expert (PretrainOnly, CoSteering)
  at reduced scale
source: /work/main/configs/sweeps/repro-16-demo.yaml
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
  upright-pretrainonly:
    description: Upright Locomotion, evo by demo PretrainOnly, Demo 1's pretrained
      expert frozen in as expert 0 (Eq. 9); CMA-ES from the VAE's latent statistics
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.01
      demo:
        name: quadruped-radial-8dof
        predesign: false
        pretrained_expert: shipped
        alpha: 2.0
  upright-costeering:
    description: Upright Locomotion, evo by demo CoSteering, Demo 1's latent prior
      (Eq. 8) and its pretrained expert as expert 0 (Eq. 9)
    base: /work/main/configs/repro/base16.yaml
    overrides:
      task: upright
      policy_preset: reduced-4
      ppo:
        diversity_weight: 0.01
      demo:
        name: quadruped-radial-8dof
        predesign: true
        pretrained_expert: shipped
        alpha: 2.0
