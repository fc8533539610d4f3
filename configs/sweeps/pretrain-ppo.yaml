# The paper's pretraining PPO sweep (Appx. B, Table 5) for Demo 1 at 16^3, through eco.sweep:
#   python -m eco.sweep configs/sweeps/pretrain-ppo.yaml --out runs/pretrain-ppo --workers 2
# actor and critic learning rates in {1e-3, 3e-4, 1e-4}, GAE lambda in {0.8, 0.9, 0.95, not used}
# (null: discounted return minus the value baseline); gamma 0.99 and the entropy bonus 0.01 fixed;
# the reward weights of Table 6: 36 conditions x 2 seeds. The paper selects by validation return and
# training stability (consistent return improvement without collapse across seeds): compare
# best_validation_return and the train.episode_return curve of each trial's history.jsonl.
# Other demos: change base to ../pretrain/demo2-16.yaml or demo3-16.yaml (paper scale: demo*-64.yaml).
# Cost: the base's gait warm start (~2-5 CPU-min: eco/run/pretrain/gait.py; not in the paper) and 100
# iterations of 32 copies, ~6 CPU-s each (2026-12-17, 2-core CPU, torch_threads 1): ~15 CPU-min a
# trial, ~18 core-hours for the 72 trials. The paper's own protocol, PPO from a fresh policy:
# add warm_start.candidates: 0 to overrides (on a CPU budget that policy does not learn to walk).
description: pretraining PPO settings (Table 5), Demo 1 at 16^3
program: pretrain
base: ../pretrain/demo1-16.yaml
seeds: 2
overrides: {reward.stand: 0.005, reward.height: 0.005, reward.act: 1.0e-4, ppo.gamma: 0.99, ppo.entropy_weight: 0.01}
conditions:
  actor0.001-critic0.001-gae0.8:
    description: actor lr 0.001, critic lr 0.001, GAE lambda 0.8
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.001, ppo.gae_lambda: 0.8}
  actor0.001-critic0.001-gae0.9:
    description: actor lr 0.001, critic lr 0.001, GAE lambda 0.9
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.001, ppo.gae_lambda: 0.9}
  actor0.001-critic0.001-gae0.95:
    description: actor lr 0.001, critic lr 0.001, GAE lambda 0.95
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.001, ppo.gae_lambda: 0.95}
  actor0.001-critic0.001-gaenone:
    description: actor lr 0.001, critic lr 0.001, GAE lambda not used
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.001, ppo.gae_lambda: null}
  actor0.001-critic0.0003-gae0.8:
    description: actor lr 0.001, critic lr 0.0003, GAE lambda 0.8
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.0003, ppo.gae_lambda: 0.8}
  actor0.001-critic0.0003-gae0.9:
    description: actor lr 0.001, critic lr 0.0003, GAE lambda 0.9
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.0003, ppo.gae_lambda: 0.9}
  actor0.001-critic0.0003-gae0.95:
    description: actor lr 0.001, critic lr 0.0003, GAE lambda 0.95
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.0003, ppo.gae_lambda: 0.95}
  actor0.001-critic0.0003-gaenone:
    description: actor lr 0.001, critic lr 0.0003, GAE lambda not used
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.0003, ppo.gae_lambda: null}
  actor0.001-critic0.0001-gae0.8:
    description: actor lr 0.001, critic lr 0.0001, GAE lambda 0.8
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.0001, ppo.gae_lambda: 0.8}
  actor0.001-critic0.0001-gae0.9:
    description: actor lr 0.001, critic lr 0.0001, GAE lambda 0.9
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.0001, ppo.gae_lambda: 0.9}
  actor0.001-critic0.0001-gae0.95:
    description: actor lr 0.001, critic lr 0.0001, GAE lambda 0.95
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.0001, ppo.gae_lambda: 0.95}
  actor0.001-critic0.0001-gaenone:
    description: actor lr 0.001, critic lr 0.0001, GAE lambda not used
    overrides: {ppo.actor_lr: 0.001, ppo.critic_lr: 0.0001, ppo.gae_lambda: null}
  actor0.0003-critic0.001-gae0.8:
    description: actor lr 0.0003, critic lr 0.001, GAE lambda 0.8
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.001, ppo.gae_lambda: 0.8}
  actor0.0003-critic0.001-gae0.9:
    description: actor lr 0.0003, critic lr 0.001, GAE lambda 0.9
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.001, ppo.gae_lambda: 0.9}
  actor0.0003-critic0.001-gae0.95:
    description: actor lr 0.0003, critic lr 0.001, GAE lambda 0.95
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.001, ppo.gae_lambda: 0.95}
  actor0.0003-critic0.001-gaenone:
    description: actor lr 0.0003, critic lr 0.001, GAE lambda not used
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.001, ppo.gae_lambda: null}
  actor0.0003-critic0.0003-gae0.8:
    description: actor lr 0.0003, critic lr 0.0003, GAE lambda 0.8
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.0003, ppo.gae_lambda: 0.8}
  actor0.0003-critic0.0003-gae0.9:
    description: actor lr 0.0003, critic lr 0.0003, GAE lambda 0.9
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.0003, ppo.gae_lambda: 0.9}
  actor0.0003-critic0.0003-gae0.95:
    description: actor lr 0.0003, critic lr 0.0003, GAE lambda 0.95
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.0003, ppo.gae_lambda: 0.95}
  actor0.0003-critic0.0003-gaenone:
    description: actor lr 0.0003, critic lr 0.0003, GAE lambda not used
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.0003, ppo.gae_lambda: null}
  actor0.0003-critic0.0001-gae0.8:
    description: actor lr 0.0003, critic lr 0.0001, GAE lambda 0.8
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.0001, ppo.gae_lambda: 0.8}
  actor0.0003-critic0.0001-gae0.9:
    description: actor lr 0.0003, critic lr 0.0001, GAE lambda 0.9
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.0001, ppo.gae_lambda: 0.9}
  actor0.0003-critic0.0001-gae0.95:
    description: actor lr 0.0003, critic lr 0.0001, GAE lambda 0.95
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.0001, ppo.gae_lambda: 0.95}
  actor0.0003-critic0.0001-gaenone:
    description: actor lr 0.0003, critic lr 0.0001, GAE lambda not used
    overrides: {ppo.actor_lr: 0.0003, ppo.critic_lr: 0.0001, ppo.gae_lambda: null}
  actor0.0001-critic0.001-gae0.8:
    description: actor lr 0.0001, critic lr 0.001, GAE lambda 0.8
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.001, ppo.gae_lambda: 0.8}
  actor0.0001-critic0.001-gae0.9:
    description: actor lr 0.0001, critic lr 0.001, GAE lambda 0.9
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.001, ppo.gae_lambda: 0.9}
  actor0.0001-critic0.001-gae0.95:
    description: actor lr 0.0001, critic lr 0.001, GAE lambda 0.95
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.001, ppo.gae_lambda: 0.95}
  actor0.0001-critic0.001-gaenone:
    description: actor lr 0.0001, critic lr 0.001, GAE lambda not used
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.001, ppo.gae_lambda: null}
  actor0.0001-critic0.0003-gae0.8:
    description: actor lr 0.0001, critic lr 0.0003, GAE lambda 0.8
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.0003, ppo.gae_lambda: 0.8}
  actor0.0001-critic0.0003-gae0.9:
    description: actor lr 0.0001, critic lr 0.0003, GAE lambda 0.9
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.0003, ppo.gae_lambda: 0.9}
  actor0.0001-critic0.0003-gae0.95:
    description: actor lr 0.0001, critic lr 0.0003, GAE lambda 0.95
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.0003, ppo.gae_lambda: 0.95}
  actor0.0001-critic0.0003-gaenone:
    description: actor lr 0.0001, critic lr 0.0003, GAE lambda not used
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.0003, ppo.gae_lambda: null}
  actor0.0001-critic0.0001-gae0.8:
    description: actor lr 0.0001, critic lr 0.0001, GAE lambda 0.8
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.0001, ppo.gae_lambda: 0.8}
  actor0.0001-critic0.0001-gae0.9:
    description: actor lr 0.0001, critic lr 0.0001, GAE lambda 0.9
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.0001, ppo.gae_lambda: 0.9}
  actor0.0001-critic0.0001-gae0.95:
    description: actor lr 0.0001, critic lr 0.0001, GAE lambda 0.95
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.0001, ppo.gae_lambda: 0.95}
  actor0.0001-critic0.0001-gaenone:
    description: actor lr 0.0001, critic lr 0.0001, GAE lambda not used
    overrides: {ppo.actor_lr: 0.0001, ppo.critic_lr: 0.0001, ppo.gae_lambda: null}
resources:
  num_cpus: 1
