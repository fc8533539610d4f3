# Issue 17, claim (6) completed: evo by demo on Demo 1 with the pretrained expert, PretrainOnly and
# CoSteering, at the sizes of repro-16.yaml (whose upright-predesign is the third variant, PredesignOnly):
#   python -m eco.sweep configs/sweeps/repro-16-demo.yaml --out runs/repro-16-demo --workers 2
# then eco analysis compact runs/repro-16-demo --out docs/reproduction/repro-16-demo --finished-only;
# python -m eco.analysis docs/reproduction reads both sweeps (claims 6 and 6b: eco.analysis.claims).
# Needs the shipped Demo 1 expert at 16^3 (eco/assets/experts/quadruped-radial-8dof-16.pt, trained by
# python -m eco.run.pretrain --config configs/pretrain/demo1-16.yaml; its sidecar says how), which
# demo.pretrained_expert: shipped resolves; without it every trial stops at once saying so.
# Frozen in as expert 0 of reduced-4, fitness times c^alpha (Eq. 9), alpha 2.0 as configs/repro/*-demo1.yaml.
description: evo by demo, Demo 1, with the pretrained expert (PretrainOnly, CoSteering) at reduced scale
base: ../repro/base16.yaml
seeds: 5
conditions:
  upright-pretrainonly:
    description: Upright Locomotion, evo by demo PretrainOnly, Demo 1's pretrained expert frozen in as expert 0 (Eq. 9); CMA-ES from the VAE's latent statistics
    overrides:
      task: upright
      policy_preset: reduced-4
      ppo.diversity_weight: 0.01
      demo: {name: quadruped-radial-8dof, predesign: false, pretrained_expert: shipped, alpha: 2.0}
  upright-costeering:
    description: Upright Locomotion, evo by demo CoSteering, Demo 1's latent prior (Eq. 8) and its pretrained expert as expert 0 (Eq. 9)
    overrides:
      task: upright
      policy_preset: reduced-4
      ppo.diversity_weight: 0.01
      demo: {name: quadruped-radial-8dof, predesign: true, pretrained_expert: shipped, alpha: 2.0}
resources:
  num_cpus: 1
