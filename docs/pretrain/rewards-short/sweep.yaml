# The resolved sweep, written by python -m eco.sweep from /work/main/configs/sweeps/pretrain-rewards-short.yaml.
# Base paths are absolute; rerun it with: python -m eco.sweep THIS_FILE --out THIS_DIRECTORY
description: pretraining reward weights (Table 4), Demo 1 at 16^3, 1 seed x 50 iterations
source: /work/main/configs/sweeps/pretrain-rewards-short.yaml
program: pretrain
seeds:
- 0
baseline: null
resources:
  num_cpus: 1.0
  num_gpus: null
conditions:
  stand0.005-height0.005-act0.0001:
    description: w_stand 0.005, w_height 0.005, w_act 0.0001
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.005
        height: 0.005
        act: 0.0001
  stand0.005-height0.005-act0.0005:
    description: w_stand 0.005, w_height 0.005, w_act 0.0005
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.005
        height: 0.005
        act: 0.0005
  stand0.005-height0.01-act0.0001:
    description: w_stand 0.005, w_height 0.01, w_act 0.0001
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.005
        height: 0.01
        act: 0.0001
  stand0.005-height0.01-act0.0005:
    description: w_stand 0.005, w_height 0.01, w_act 0.0005
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.005
        height: 0.01
        act: 0.0005
  stand0.005-height0.02-act0.0001:
    description: w_stand 0.005, w_height 0.02, w_act 0.0001
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.005
        height: 0.02
        act: 0.0001
  stand0.005-height0.02-act0.0005:
    description: w_stand 0.005, w_height 0.02, w_act 0.0005
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.005
        height: 0.02
        act: 0.0005
  stand0.01-height0.005-act0.0001:
    description: w_stand 0.01, w_height 0.005, w_act 0.0001
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.01
        height: 0.005
        act: 0.0001
  stand0.01-height0.005-act0.0005:
    description: w_stand 0.01, w_height 0.005, w_act 0.0005
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.01
        height: 0.005
        act: 0.0005
  stand0.01-height0.01-act0.0001:
    description: w_stand 0.01, w_height 0.01, w_act 0.0001
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.01
        height: 0.01
        act: 0.0001
  stand0.01-height0.01-act0.0005:
    description: w_stand 0.01, w_height 0.01, w_act 0.0005
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.01
        height: 0.01
        act: 0.0005
  stand0.01-height0.02-act0.0001:
    description: w_stand 0.01, w_height 0.02, w_act 0.0001
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.01
        height: 0.02
        act: 0.0001
  stand0.01-height0.02-act0.0005:
    description: w_stand 0.01, w_height 0.02, w_act 0.0005
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.01
        height: 0.02
        act: 0.0005
  stand0.02-height0.005-act0.0001:
    description: w_stand 0.02, w_height 0.005, w_act 0.0001
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.02
        height: 0.005
        act: 0.0001
  stand0.02-height0.005-act0.0005:
    description: w_stand 0.02, w_height 0.005, w_act 0.0005
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.02
        height: 0.005
        act: 0.0005
  stand0.02-height0.01-act0.0001:
    description: w_stand 0.02, w_height 0.01, w_act 0.0001
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.02
        height: 0.01
        act: 0.0001
  stand0.02-height0.01-act0.0005:
    description: w_stand 0.02, w_height 0.01, w_act 0.0005
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.02
        height: 0.01
        act: 0.0005
  stand0.02-height0.02-act0.0001:
    description: w_stand 0.02, w_height 0.02, w_act 0.0001
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.02
        height: 0.02
        act: 0.0001
  stand0.02-height0.02-act0.0005:
    description: w_stand 0.02, w_height 0.02, w_act 0.0005
    base: /work/main/configs/pretrain/demo1-16.yaml
    overrides:
      iterations: 50
      reward:
        stand: 0.02
        height: 0.02
        act: 0.0005
