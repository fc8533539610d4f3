"""ECo-MoE: experts mixed per joint by a linear softmax gate on the latent genotype z.

Eq. 3  w(z) = softmax(W z + b)
Eq. 4  pi(a | s, z) = sum_k w_k(z) pi^k(a | s)       (per joint, over the 5 target angles)
Eq. 5  L_div = -mean_{i<j} ||z_i - z_j||_2 * ||w(z_i) - w(z_j)||_2
Eq. 7  c(z) = w_P(z), the gate weight of the frozen pretrained expert P (compatibility score)
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping

import torch
from torch import nn

from eco.policy.batch import GraphBatch
from eco.policy.config import ACTION_ANGLES, PolicyConfig
from eco.policy.expert import GraphTransformerExpert, expert_state
from eco.policy.segment import segment_sum


def routing_diversity_loss(latent: torch.Tensor, gate_weights: torch.Tensor) -> torch.Tensor:
    """Eq. 5 over the N latents of a generation: -mean over pairs i < j of ||z_i - z_j|| * ||w_i - w_j||.

    ``latent`` (N, d), ``gate_weights`` (N, K). A scalar; 0 when N < 2. Minimising it spreads the
    routings of far-apart genotypes (the latent distances are constants, not differentiated).
    """
    count = latent.shape[0]
    if count < 2:
        return gate_weights.sum() * 0.0
    i, j = torch.triu_indices(count, count, offset=1, device=latent.device)
    latent_distance = torch.linalg.vector_norm(latent[i] - latent[j], dim=1).detach()
    routing_distance = torch.linalg.vector_norm(gate_weights[i] - gate_weights[j], dim=1)
    return -(latent_distance * routing_distance).mean()


@dataclasses.dataclass
class MixtureDistribution:
    """The mixture's per-joint categorical distributions for a batch.

    ``joint_log_probs`` (J, A): log pi(a | s, z) per joint and action (Eq. 4, computed as
    logsumexp_k(log w_k + log pi^k)); ``expert_log_probs`` (K, J, A); ``gate_weights`` (R, K);
    ``joint_robot`` (J,).
    """

    joint_log_probs: torch.Tensor
    expert_log_probs: torch.Tensor
    gate_weights: torch.Tensor
    joint_robot: torch.Tensor

    @property
    def robot_count(self) -> int:
        return int(self.gate_weights.shape[0])

    @property
    def joint_probs(self) -> torch.Tensor:
        """Mixture probabilities per joint, (J, A); rows sum to 1."""
        return self.joint_log_probs.exp()

    def log_prob(self, actions: torch.Tensor) -> torch.Tensor:
        """Log-probability of per-joint actions (J,) summed over each robot's joints, (R,)."""
        chosen = self.joint_log_probs.gather(1, actions.long().unsqueeze(1)).squeeze(1)
        return segment_sum(chosen, self.joint_robot, self.robot_count)

    def entropy(self) -> torch.Tensor:
        """Entropy of the joint action distribution summed over each robot's joints, (R,) [nats]."""
        per_joint = -(self.joint_probs * self.joint_log_probs).sum(dim=1)
        return segment_sum(per_joint, self.joint_robot, self.robot_count)

    def sample(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """One action index per joint, (J,) int64 on the distribution's device, drawn with ``generator``.

        The draw happens on the generator's device (a CPU generator keeps runs reproducible across
        devices), then moves back.
        """
        probs = self.joint_probs.detach()
        device = generator.device if generator is not None else probs.device
        return torch.multinomial(probs.to(device), 1, generator=generator).squeeze(1).to(probs.device)

    def mode(self) -> torch.Tensor:
        """The most probable action per joint, (J,) int64."""
        return self.joint_log_probs.argmax(dim=1)


def action_angles(actions: torch.Tensor) -> torch.Tensor:
    """Target joint angles [rad] of action indices (J,) -> (J,) float32."""
    return torch.tensor(ACTION_ANGLES, dtype=torch.float32, device=actions.device)[actions.long()]


class MixturePolicy(nn.Module):
    """The ECo-MoE actor: ``expert_count`` graph-transformer experts and a linear gate on z.

    ``forward(batch)`` -> ``MixtureDistribution``. Experts can be replaced by loaded, frozen,
    pretrained ones (``load_expert``); ``compatibility(z)`` is the frozen expert's gate weight.
    """

    def __init__(self, config: PolicyConfig = PolicyConfig()):
        super().__init__()
        if config.expert_count < 1:
            raise ValueError(f"expert_count must be >= 1, got {config.expert_count}")
        self.config = config
        self.expert_count = config.expert_count
        self.gate = nn.Linear(config.latent_dim, config.expert_count)
        self.experts = nn.ModuleList(GraphTransformerExpert(config.expert) for _ in range(config.expert_count))
        # Which experts are frozen; a buffer so that it survives state_dict round trips.
        self.register_buffer("frozen", torch.zeros(config.expert_count, dtype=torch.bool))

    # ----------------------------------------------------------------------------- gate
    def gate_weights(self, latent: torch.Tensor) -> torch.Tensor:
        """Eq. 3: w = softmax(W z + b); ``latent`` (R, d) -> (R, K), rows sum to 1."""
        return torch.softmax(self.gate(latent), dim=1)

    def diversity_loss(self, latent: torch.Tensor) -> torch.Tensor:
        """Eq. 5 on the generation's latents (N, d) with the current gate; a scalar."""
        return routing_diversity_loss(latent, self.gate_weights(latent))

    def compatibility(self, latent: torch.Tensor, expert_index: int | None = None) -> torch.Tensor:
        """Eq. 7: the gate weight of the pretrained (frozen) expert per robot, (R,) in [0, 1].

        ``expert_index`` defaults to the first frozen expert.
        """
        if expert_index is None:
            frozen = torch.nonzero(self.frozen).flatten()
            if len(frozen) == 0:
                raise ValueError("no expert is frozen: load a pretrained one with load_expert, or pass expert_index")
            expert_index = int(frozen[0])
        return self.gate_weights(latent)[:, expert_index]

    # ----------------------------------------------------------------------------- policy
    def forward(self, batch: GraphBatch) -> MixtureDistribution:
        """Eq. 4 per joint, in log space: log pi(a) = logsumexp_k(log w_k(z) + log pi^k(a | s))."""
        weights = self.gate_weights(batch.latent)
        expert_log_probs = torch.stack([torch.log_softmax(expert(batch), dim=1) for expert in self.experts])
        log_weights = torch.log_softmax(self.gate(batch.latent), dim=1)  # log w, exact (no log of a rounded 0)
        joint_log_weights = log_weights[batch.joint_robot].t().unsqueeze(2)  # (K, J, 1)
        joint_log_probs = torch.logsumexp(joint_log_weights + expert_log_probs, dim=0)
        return MixtureDistribution(joint_log_probs, expert_log_probs, weights, batch.joint_robot)

    # ----------------------------------------------------------------------------- experts
    def load_expert(self, index: int, source: "GraphTransformerExpert | Mapping[str, Any] | str | Path", freeze: bool = True) -> None:
        """Replace expert ``index`` by ``source`` (an expert, checkpoint dict/path or state dict).

        The architecture must fit: a mismatch raises ValueError naming the parameter (or setting).
        With ``freeze`` its parameters stop receiving gradients (evo by demo: expert 0).
        """
        if not 0 <= index < self.expert_count:
            raise IndexError(f"expert index {index} out of range for {self.expert_count} experts")
        state = expert_state(source, self.experts[index], f"expert {index}")
        self.experts[index].load_state_dict(state)
        if freeze:
            self.freeze_expert(index)

    def freeze_expert(self, index: int) -> None:
        """Stop expert ``index`` from learning (its parameters get no gradient)."""
        self.experts[index].requires_grad_(False)
        self.frozen[index] = True

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        result = super().load_state_dict(state_dict, strict=strict, assign=assign)
        for index in range(self.expert_count):
            self.experts[index].requires_grad_(not bool(self.frozen[index]))
        return result

    def trainable_parameters(self) -> list[nn.Parameter]:
        """Parameters that learn: the gate and every expert not frozen."""
        return [p for p in self.parameters() if p.requires_grad]
