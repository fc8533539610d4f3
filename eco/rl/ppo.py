"""PPO for the ECo-MoE controller: clipped surrogate + entropy bonus + routing diversity (actor),
squared-error value loss (critic), separate AdamW optimisers, gradient-norm clipping.

Per robot-step sample n: log pi(a_n | s_n, z_n) and the entropy are summed over the robot's joints.
Actor loss = L_clip - entropy_weight * mean(entropy) + diversity_weight * L_div(latents of the
generation); critic loss = value_weight * mean((V - G)^2).

Samples flagged invalid (``RolloutSamples.valid``: robots whose simulation diverged) take no part:
minibatches are drawn from the valid samples only, the advantages are standardised with the mean
and std of the valid samples, and every logged statistic (losses, entropy, approx KL, clip
fraction, explained variance) is over valid samples. An update on a rollout with invalid samples
is therefore the same update, bit for bit, as one on the rollout with those samples removed. The
routing diversity loss (Eq. 5) reads the generation's latents, not the rollout's samples, so a
diverged design's genotype still takes part in it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import nn

from eco.config import from_dict, to_dict
from eco.policy.batch import GraphBatch
from eco.policy.critic import Critic
from eco.policy.mixture import MixturePolicy
from eco.rl.config import PPOConfig
from eco.rl.graphs import ActGraphs
from eco.rl.losses import approx_kl, clip_fraction, clipped_surrogate_loss, explained_variance, normalize
from eco.rl.storage import RolloutSamples


@dataclasses.dataclass(frozen=True)
class ActStep:
    """What ``PPO.act`` returns for one control step of R robots.

    ``actions`` (J,) int64 action indices; ``log_probs``, ``values`` (R,) (``values`` None when
    ``act`` was told not to run the critic); ``gate_weights`` (R, K).
    """

    actions: torch.Tensor
    log_probs: torch.Tensor
    values: torch.Tensor | None
    gate_weights: torch.Tensor


def gate_statistics(gate_weights: torch.Tensor) -> tuple[float, list[float]]:
    """(mean gate entropy [nats], per-expert usage = mean gate weight) over robots; (R, K) input."""
    entropy = -(gate_weights * torch.log(gate_weights.clamp_min(1e-12))).sum(dim=1).mean()
    return float(entropy), [float(u) for u in gate_weights.mean(dim=0)]


def learning_advantages(samples: RolloutSamples, standardize: bool) -> torch.Tensor:
    """The advantages the update uses, (N,): those of the valid samples, standardised with the mean
    and std of the valid samples alone when ``standardize``; 0 for invalid samples (never drawn)."""
    pool = samples.valid_index
    advantages = torch.zeros_like(samples.advantages)
    advantages[pool] = normalize(samples.advantages[pool]) if standardize else samples.advantages[pool]
    return advantages


class PPO:
    """The learner: owns the optimisers and the generator for sampling and minibatching.

    ``cuda_graphs``: on CUDA, each acting step replays a CUDA graph captured once per population
    structure (``eco.rl.graphs``; the same actions, log-probabilities and values, bit for
    bit, for a fraction of the host's launch cost); False, or networks on the CPU: eager."""

    def __init__(self, policy: MixturePolicy, critic: Critic, config: PPOConfig = PPOConfig(),
                 cuda_graphs: bool = True):
        self.policy = policy
        self.critic = critic
        self.config = config
        device = next(policy.parameters()).device
        # on the networks' device: sampling and minibatch draws then never wait for the device
        # (a CPU generator would copy the probabilities to the host every control step)
        self.generator = torch.Generator(device=device).manual_seed(config.seed)
        self.act_graphs = ActGraphs(self._act, self.generator) if cuda_graphs and device.type == "cuda" else None
        """The captured acting steps (None: every step eager)."""
        self._build_optimizers()
        self.update_count = 0

    def _build_optimizers(self) -> None:
        # Only trainable parameters: a frozen (pretrained) expert is never handed to the optimiser,
        # so neither gradients nor weight decay can move it.
        # foreach: torch's multi-tensor AdamW, the same arithmetic per element as the single-tensor
        # loop that is the CPU default (bit for bit) in one call per operation for all parameters
        self.actor_optimizer = torch.optim.AdamW(
            self.policy.trainable_parameters(), lr=self.config.actor_lr, weight_decay=self.config.weight_decay,
            foreach=True,
        )
        self.critic_optimizer = torch.optim.AdamW(
            self.critic.parameters(), lr=self.config.critic_lr, weight_decay=self.config.weight_decay, foreach=True
        )

    # ----------------------------------------------------------------------------- acting
    @torch.inference_mode()
    def act(self, batch: GraphBatch, deterministic: bool = False, values: bool = True) -> ActStep:
        """Sample (or, ``deterministic``, take the mode of) one action per joint, with V(s) unless
        ``values`` is False (a rollout that stores nothing needs no critic; no random draw depends
        on it).

        Under ``torch.inference_mode`` (no autograd bookkeeping at all, cheaper per operation
        than ``no_grad``): the returned tensors are inference tensors, which can be read, copied
        and concatenated anywhere but not modified in place or saved for a backward pass
        (``RolloutStorage`` copies them)."""
        if self.act_graphs is not None and batch.device.type == "cuda":
            return self.act_graphs.act(batch, deterministic, values)
        return self._act(batch, deterministic, values)

    def _act(self, batch: GraphBatch, deterministic: bool, values: bool) -> ActStep:
        """``act``'s step, launched operation by operation (what ``act_graphs`` captures)."""
        distribution = self.policy(batch)
        actions = distribution.mode() if deterministic else distribution.sample(self.generator)
        return ActStep(actions, distribution.log_prob(actions), self.critic(batch) if values else None,
                       distribution.gate_weights)

    @torch.inference_mode()
    def values(self, batch: GraphBatch) -> torch.Tensor:
        """V(s) per robot, (R,) (e.g. to bootstrap ``RolloutStorage.finish``)."""
        return self.critic(batch)

    # ----------------------------------------------------------------------------- learning
    def _minibatches(self, pool: torch.Tensor):
        """Sample indices of ``steps_per_epoch`` minibatches drawn from ``pool`` (P,): a permutation of
        the pool used chunk by chunk, redrawn when spent.

        The permutation is of positions in the pool, so the draws depend only on the pool's size:
        a rollout with invalid samples, minibatched over its valid ones, sees the same minibatches
        as the rollout with the invalid samples removed.
        """
        count = len(pool)
        size = min(self.config.batch_size, count)
        device = self.generator.device
        order, cursor = torch.randperm(count, generator=self.generator, device=device), 0
        for _ in range(self.config.steps_per_epoch):
            if cursor + size > count:
                order, cursor = torch.randperm(count, generator=self.generator, device=device), 0
            yield pool[order[cursor : cursor + size].to(pool.device)]
            cursor += size

    def update(self, samples: RolloutSamples) -> dict[str, Any]:
        """``steps_per_epoch`` actor and critic steps on the rollout's valid samples; returns the logs
        (means over steps). With no valid sample nothing is updated and the per-sample logs are NaN.

        Invalid samples are left out by drawing minibatches from the valid ones rather than by a
        masked mean over mixed minibatches: every gradient step then holds ``batch_size`` samples
        that count (a masked minibatch could be mostly or wholly invalid and still take an AdamW
        step, with its weight decay and moment updates), and a diverged robot's values, which may
        be inf or NaN, never enter a product (0 * NaN is NaN in a masked mean).
        """
        config = self.config
        pool = samples.valid_index
        valid_advantages = samples.advantages[pool]
        samples = dataclasses.replace(samples, advantages=learning_advantages(samples, config.normalize_advantages))
        sums: dict[str, torch.Tensor] = {}  # kept on the device, read once after the last step
        logs: dict[str, Any] = {
            "valid_fraction": len(pool) / max(1, samples.sample_count),
            # raw advantage statistics over the valid samples (before any standardisation)
            "advantage_mean": float(valid_advantages.mean()) if len(pool) else float("nan"),
            "advantage_std": float(valid_advantages.std(unbiased=False)) if len(pool) else float("nan"),
        }
        if len(pool) == 0:
            for name in ("diversity_loss", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction",
                         "actor_grad_norm", "critic_grad_norm", "explained_variance"):
                logs[name] = float("nan")
            with torch.no_grad():
                logs["gate_entropy"], logs["expert_usage"] = gate_statistics(self.policy.gate_weights(samples.latent))
            return logs

        def log(name: str, value: torch.Tensor) -> None:  # summed here, averaged over steps below
            value = value.detach().double()
            sums[name] = sums[name] + value if name in sums else value

        self.policy.train()
        self.critic.train()
        actor_parameters, critic_parameters = self.policy.trainable_parameters(), list(self.critic.parameters())
        for index in self._minibatches(pool):
            self.actor_optimizer.zero_grad(set_to_none=True)
            self.critic_optimizer.zero_grad(set_to_none=True)
            # Eq. 5 over the whole generation's latents (not the minibatch's): the gate alone.
            diversity = self.policy.diversity_loss(samples.latent)
            (config.diversity_weight * diversity).backward()
            log("diversity_loss", diversity.detach())
            micro = config.micro_batch_size or len(index)
            for chunk in index.split(micro):
                # Each chunk's mean loss weighted by its share: the accumulated gradient is the
                # minibatch-mean gradient, whatever the micro-batch size.
                share = len(chunk) / len(index)
                batch = samples.select(chunk)
                distribution = self.policy(batch.observations)
                log_prob = distribution.log_prob(batch.actions)
                entropy = distribution.entropy()
                policy_loss = clipped_surrogate_loss(log_prob, batch.log_probs, batch.advantages, config.clip_ratio)
                # The entropy bonus is subtracted: minimising the loss raises the entropy.
                (share * (policy_loss - config.entropy_weight * entropy.mean())).backward()
                value = self.critic(batch.observations)
                value_loss = config.value_weight * (value - batch.returns).pow(2).mean()
                (share * value_loss).backward()
                with torch.no_grad():
                    log("policy_loss", share * policy_loss)
                    log("value_loss", share * value_loss)
                    log("entropy", share * entropy.mean())
                    log("approx_kl", share * approx_kl(log_prob, batch.log_probs))
                    log("clip_fraction", share * clip_fraction(log_prob, batch.log_probs, config.clip_ratio))
            log("actor_grad_norm", nn.utils.clip_grad_norm_(actor_parameters, config.max_grad_norm))
            log("critic_grad_norm", nn.utils.clip_grad_norm_(critic_parameters, config.max_grad_norm))
            self.actor_optimizer.step()
            self.critic_optimizer.step()
        self.update_count += 1
        totals = torch.stack(list(sums.values())).cpu().tolist()  # one host copy for every statistic
        logs.update({name: total / config.steps_per_epoch for name, total in zip(sums, totals)})
        logs["explained_variance"] = explained_variance(samples.values[pool], samples.returns[pool])
        with torch.no_grad():
            logs["gate_entropy"], logs["expert_usage"] = gate_statistics(self.policy.gate_weights(samples.latent))
        return logs

    # ----------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Policy, critic, both optimisers, the generator state and the config."""
        return {
            "policy": self.policy.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "generator_device": self.generator.device.type,
            "update_count": self.update_count,
            "config": to_dict(self.config),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore everything ``state_dict`` saved (the networks must have the same architecture)."""
        saved_config = from_dict(PPOConfig, state["config"])
        if saved_config != self.config:
            raise ValueError(f"the checkpoint's PPO config {saved_config} differs from this learner's {self.config}")
        if self.act_graphs is not None:
            self.act_graphs.clear()
        self.policy.load_state_dict(state["policy"])  # also restores which experts are frozen
        self.critic.load_state_dict(state["critic"])
        self._build_optimizers()  # the trainable set may have changed with the frozen flags
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        saved_device = state.get("generator_device", "cpu")  # checkpoints before it was recorded: CPU generators
        if saved_device != self.generator.device.type:
            raise ValueError(f"the checkpoint's sampling generator ran on {saved_device}, this learner's on "
                             f"{self.generator.device.type}: their random streams cannot continue one another; resume "
                             f"on the device the run started on (--device {saved_device})")
        self.generator.set_state(state["generator"])
        self.update_count = int(state["update_count"])

