# The paper's pretraining reward-weight sweep (Appx. B, Table 4) for Demo 1 at 16^3, through eco.sweep:
#   python -m eco.sweep configs/sweeps/pretrain-rewards.yaml --out runs/pretrain-rewards --workers 2
# w_move fixed at 1; w_stand, w_height in {0.005, 0.01, 0.02}; w_act in {1e-4, 5e-4}: 18 conditions x 2
# seeds. The paper selects by validation return and stability (sustained forward motion without
# falls): each trial's history.jsonl has the validation return (best_validation_return) and the
# upright fraction of its validation episodes; its expert.pt is its best-validation expert.
# Other demos: change base to ../pretrain/demo2-16.yaml or demo3-16.yaml (paper scale: demo*-64.yaml).
# Cost: the base's gait warm start (~2-5 CPU-min: eco/run/pretrain/gait.py; not in the paper) and 100
# iterations of 32 copies, ~6 CPU-s each (2026-12-17, 2-core CPU, torch_threads 1): ~15 CPU-min a
# trial, ~9 core-hours for the 36 trials. The paper's own protocol, PPO from a fresh policy:
# add warm_start.candidates: 0 to overrides (on a CPU budget that policy does not learn to walk).
# Returns are comparable across conditions only in their move term (the weights change the others):
# compare validation.terms.move and validation.upright_fraction.
description: pretraining reward weights (Table 4), Demo 1 at 16^3
program: pretrain
base: ../pretrain/demo1-16.yaml
seeds: 2
conditions:
  stand0.005-height0.005-act0.0001:
    description: w_stand 0.005, w_height 0.005, w_act 0.0001
    overrides: {reward.stand: 0.005, reward.height: 0.005, reward.act: 0.0001}
  stand0.005-height0.005-act0.0005:
    description: w_stand 0.005, w_height 0.005, w_act 0.0005
    overrides: {reward.stand: 0.005, reward.height: 0.005, reward.act: 0.0005}
  stand0.005-height0.01-act0.0001:
    description: w_stand 0.005, w_height 0.01, w_act 0.0001
    overrides: {reward.stand: 0.005, reward.height: 0.01, reward.act: 0.0001}
  stand0.005-height0.01-act0.0005:
    description: w_stand 0.005, w_height 0.01, w_act 0.0005
    overrides: {reward.stand: 0.005, reward.height: 0.01, reward.act: 0.0005}
  stand0.005-height0.02-act0.0001:
    description: w_stand 0.005, w_height 0.02, w_act 0.0001
    overrides: {reward.stand: 0.005, reward.height: 0.02, reward.act: 0.0001}
  stand0.005-height0.02-act0.0005:
    description: w_stand 0.005, w_height 0.02, w_act 0.0005
    overrides: {reward.stand: 0.005, reward.height: 0.02, reward.act: 0.0005}
  stand0.01-height0.005-act0.0001:
    description: w_stand 0.01, w_height 0.005, w_act 0.0001
    overrides: {reward.stand: 0.01, reward.height: 0.005, reward.act: 0.0001}
  stand0.01-height0.005-act0.0005:
    description: w_stand 0.01, w_height 0.005, w_act 0.0005
    overrides: {reward.stand: 0.01, reward.height: 0.005, reward.act: 0.0005}
  stand0.01-height0.01-act0.0001:
    description: w_stand 0.01, w_height 0.01, w_act 0.0001
    overrides: {reward.stand: 0.01, reward.height: 0.01, reward.act: 0.0001}
  stand0.01-height0.01-act0.0005:
    description: w_stand 0.01, w_height 0.01, w_act 0.0005
    overrides: {reward.stand: 0.01, reward.height: 0.01, reward.act: 0.0005}
  stand0.01-height0.02-act0.0001:
    description: w_stand 0.01, w_height 0.02, w_act 0.0001
    overrides: {reward.stand: 0.01, reward.height: 0.02, reward.act: 0.0001}
  stand0.01-height0.02-act0.0005:
    description: w_stand 0.01, w_height 0.02, w_act 0.0005
    overrides: {reward.stand: 0.01, reward.height: 0.02, reward.act: 0.0005}
  stand0.02-height0.005-act0.0001:
    description: w_stand 0.02, w_height 0.005, w_act 0.0001
    overrides: {reward.stand: 0.02, reward.height: 0.005, reward.act: 0.0001}
  stand0.02-height0.005-act0.0005:
    description: w_stand 0.02, w_height 0.005, w_act 0.0005
    overrides: {reward.stand: 0.02, reward.height: 0.005, reward.act: 0.0005}
  stand0.02-height0.01-act0.0001:
    description: w_stand 0.02, w_height 0.01, w_act 0.0001
    overrides: {reward.stand: 0.02, reward.height: 0.01, reward.act: 0.0001}
  stand0.02-height0.01-act0.0005:
    description: w_stand 0.02, w_height 0.01, w_act 0.0005
    overrides: {reward.stand: 0.02, reward.height: 0.01, reward.act: 0.0005}
  stand0.02-height0.02-act0.0001:
    description: w_stand 0.02, w_height 0.02, w_act 0.0001
    overrides: {reward.stand: 0.02, reward.height: 0.02, reward.act: 0.0001}
  stand0.02-height0.02-act0.0005:
    description: w_stand 0.02, w_height 0.02, w_act 0.0005
    overrides: {reward.stand: 0.02, reward.height: 0.02, reward.act: 0.0005}
resources:
  num_cpus: 1
