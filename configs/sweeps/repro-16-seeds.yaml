# Issue 41: claims 1-3 (Flat Ground, Upright Locomotion, Potholes) with 10 more seeds, 5..14, so that
# with repro-16's seeds 0..4 each of the six conditions has 15 trials. 6 conditions x 10 seeds = 60 trials.
# The conditions are repro-16.yaml's, exactly: the same base and the same overrides (eco.analysis pools
# a condition's trials across the two sweep directories because its condition.yaml is the same config
# in both and no seed repeats; eco/analysis/load.py load_sweeps). These trials also record each
# rollout's d_T and low-voxel fraction f apart (rollout_distance, rollout_low_fraction in the history),
# which the claims' sensitivity table reads for its bounded Upright fitness F'; what runs is as in repro-16.
#
#   python -m eco.sweep configs/sweeps/repro-16-seeds.yaml --out runs/repro-16-seeds --workers 1
# then the compact copy to commit (a later session continues with --skip-finished-in docs/reproduction/repro-16-seeds):
#   python -m eco.analysis.compact runs/repro-16-seeds --out docs/reproduction/repro-16-seeds --finished-only
# and the analysis of both sweeps together (docs/reproduction stands for every sweep under it):
#   python -m eco.analysis docs/reproduction/repro-16 docs/reproduction/repro-16-seeds --out runs/report
#   python -m eco.analysis.claims docs/reproduction/repro-16 docs/reproduction/repro-16-seeds
#   (python -m eco.analysis.claims docs/reproduction --update docs/reproduction.md for the committed table;
#   python scripts/publish_reproduction.py runs/repro-16-seeds does the compact copy, the table and the figures)
#
# Cost (repro-16.yaml's header, the 2-core CPU): ~11 min per trial at one trial at a time, so ~11 h
# with 1 worker for the 60 trials.
description: claims 1-3 at reduced scale (16^3, reduced-K controllers, 40 generations), seeds 5..14
base: ../repro/base16.yaml
seeds: [5, 6, 7, 8, 9, 10, 11, 12, 13, 14]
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
resources:
  num_cpus: 1
