# A short run of the paper's pretraining reward-weight sweep (Appx. B, Table 4): the conditions of
# pretrain-rewards.yaml (Demo 1 at 16^3, w_stand, w_height in {0.005, 0.01, 0.02} x w_act in
# {1e-4, 5e-4}) with 1 seed and 50 iterations instead of 2 seeds and 100, to fit a 2-core CPU
# (measured 2026-12-23 on the 2-core VM: 8.9-11.3 CPU-min a trial, 3.0 CPU-hours in all; results in
# docs/pretrain/rewards-short.md and docs/benchmarks.md):
#   python -m eco.sweep configs/sweeps/pretrain-rewards-short.yaml --out runs/pretrain-rewards-short --workers 2
#   eco analysis pretrain runs/pretrain-rewards-short --out docs/pretrain/rewards-short.md \
#     --copy-to docs/pretrain/rewards-short
# The shipped Demo 1 expert's best validation came at iteration 45 of 100; here 10 of the 18 trials
# were still improving at iteration 50, so the full sweep's 100 iterations could change the order.
# Selection as in pretrain-rewards.yaml: the move term among conditions whose kept expert stays
# upright (eco.analysis.pretrain).
description: pretraining reward weights (Table 4), Demo 1 at 16^3, 1 seed x 50 iterations
program: pretrain
base: ../pretrain/demo1-16.yaml
seeds: 1
overrides: {iterations: 50}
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
