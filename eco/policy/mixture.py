"""ECo-MoE: experts mixed by a linear softmax gate on the latent genotype z.

Eq. 3  w(z) = softmax(W z + b)
Eq. 4  pi(a | s, z) = sum_k w_k(z) pi^k(a | s)
Eq. 5  L_div = -mean_{i<j} ||z_i - z_j||_2 * ||w(z_i) - w(z_j)||_2
Eq. 7  c(z) = w_P(z), the gate weight of the frozen pretrained expert P (compatibility score)

Eq. 4 has two readings (``PolicyConfig.mixture_form``); expert k gives each joint j of a robot a
categorical pi^k_j over the 5 target angles, and a = (a_1, ..., a_J) is the robot's action.

- ``per_joint`` (the default): a in Eq. 4 is one joint's angle. Each joint has the mixture
  categorical p_j(a_j) = sum_k w_k pi^k_j(a_j), and the joints are independent:
  log pi(a) = sum_j log p_j(a_j). Its entropy is exact (a sum of per-joint entropies) and its
  mode is the per-joint argmax.
- ``whole_action``: a in Eq. 4 is the whole action, so the policy is a mixture of whole-action
  policies: log pi(a) = logsumexp_k(log w_k + sum_j log pi^k_j(a_j)). Sampling draws one expert
  k ~ w per robot, then every joint of that robot from expert k. The per-joint marginals are the
  same p_j as above, but the joints are correlated through the shared expert.
  Its entropy has no closed form: ``entropy`` returns the lower bound sum_k w_k H(pi^k) (mixing
  never lowers entropy below the weighted mean of the components'), which is exact when one
  expert has all the weight; the true entropy is at most that plus H(w) and at most the sum of
  the marginals' entropies (``entropy_bounds``). Raising a lower bound raises the entropy it
  bounds, its gradient is the experts' own entropy gradients weighted by w, and unlike the upper
  bound it does not push the gate towards uniform weights (the entropy bonus would otherwise
  fight the gate's specialisation). Its mode is the best of the experts' modes (see ``mode``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping

import torch
from torch import nn

from eco.policy.batch import GraphBatch
from eco.policy.config import ACTION_ANGLES, MIXTURE_FORMS, PolicyConfig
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
    """The mixture's distribution over the joint actions of a batch of robots (see the module
    docstring for the two forms of Eq. 4).

    ``joint_log_probs`` (J, A): log p_j(a), the mixture's per-joint categorical (the policy's
    per-joint factor in the ``per_joint`` form, the per-joint marginal in both), computed as
    logsumexp_k(log w_k + log pi^k_j); ``expert_log_probs`` (K, J, A) log pi^k_j; ``gate_weights``
    (R, K) w; ``joint_robot`` (J,); ``log_gate_weights`` (R, K) log w computed without rounding w
    to 0 (None: log of ``gate_weights``); ``form`` "per_joint" or "whole_action".
    """

    joint_log_probs: torch.Tensor
    expert_log_probs: torch.Tensor
    gate_weights: torch.Tensor
    joint_robot: torch.Tensor
    log_gate_weights: torch.Tensor | None = None
    form: str = "per_joint"

    def __post_init__(self) -> None:
        if self.form not in MIXTURE_FORMS:
            raise ValueError(f"form must be one of {', '.join(MIXTURE_FORMS)}, got {self.form!r}")
        if self.log_gate_weights is None:
            self.log_gate_weights = torch.log(self.gate_weights)

    @property
    def robot_count(self) -> int:
        return int(self.gate_weights.shape[0])

    @property
    def joint_probs(self) -> torch.Tensor:
        """Per-joint mixture probabilities p_j (the marginals in either form), (J, A); rows sum to 1."""
        return self.joint_log_probs.exp()

    def expert_log_prob(self, actions: torch.Tensor) -> torch.Tensor:
        """log pi^k(a) of each expert for each robot's whole action, (R, K): sum_j log pi^k_j(a_j)."""
        index = actions.long().view(1, -1, 1).expand(self.expert_log_probs.shape[0], -1, 1)
        chosen = self.expert_log_probs.gather(2, index).squeeze(2)  # (K, J)
        return segment_sum(chosen.t(), self.joint_robot, self.robot_count)

    def log_prob(self, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a) of each robot's whole action from per-joint actions (J,), shape (R,).

        per_joint: sum_j log p_j(a_j); whole_action: logsumexp_k(log w_k + sum_j log pi^k_j(a_j)).
        """
        if self.form == "whole_action":
            return torch.logsumexp(self.log_gate_weights + self.expert_log_prob(actions), dim=1)
        chosen = self.joint_log_probs.gather(1, actions.long().unsqueeze(1)).squeeze(1)
        return segment_sum(chosen, self.joint_robot, self.robot_count)

    def _expert_entropy(self) -> torch.Tensor:
        """H(pi^k) of each expert's whole-action policy per robot, (R, K) [nats] (a sum over joints)."""
        per_joint = -(self.expert_log_probs.exp() * self.expert_log_probs).sum(dim=2)  # (K, J)
        return segment_sum(per_joint.t(), self.joint_robot, self.robot_count)

    def _marginal_entropy(self) -> torch.Tensor:
        """sum_j H(p_j) per robot, (R,) [nats]."""
        per_joint = -(self.joint_probs * self.joint_log_probs).sum(dim=1)
        return segment_sum(per_joint, self.joint_robot, self.robot_count)

    def entropy(self) -> torch.Tensor:
        """The entropy of each robot's action distribution, (R,) [nats]; the entropy bonus.

        per_joint: exact, sum_j H(p_j). whole_action: the lower bound sum_k w_k H(pi^k) (see the
        module docstring; ``entropy_bounds`` gives both bounds).
        """
        if self.form == "whole_action":
            return (self.gate_weights * self._expert_entropy()).sum(dim=1)
        return self._marginal_entropy()

    def entropy_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(lower, upper) bounds of the entropy of each robot's action distribution, (R,) each [nats].

        per_joint: both are the exact entropy. whole_action: lower = sum_k w_k H(pi^k) (concavity
        of entropy); upper = min(lower + H(w), sum_j H(p_j)): the first because pi is the marginal
        of the pair (k, a), whose entropy is H(w) + sum_k w_k H(pi^k); the second by
        subadditivity (the joint entropy is at most the sum of the marginals' entropies).
        """
        if self.form != "whole_action":
            exact = self._marginal_entropy()
            return exact, exact
        lower = self.entropy()
        gate_entropy = -(self.gate_weights * self.log_gate_weights).sum(dim=1)
        return lower, torch.minimum(lower + gate_entropy, self._marginal_entropy())

    def sample(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """One action index per joint, (J,) int64 on the distribution's device, drawn with ``generator``.

        per_joint: each joint from p_j. whole_action: an expert k ~ w per robot first (R draws),
        then each joint of the robot from that expert's pi^k_j. The draws happen on the
        generator's device (the learner's is on the networks' device, so nothing waits for the
        device on CUDA), then move back.
        """
        probs = self.joint_probs.detach()
        device = generator.device if generator is not None else probs.device
        if self.form == "whole_action":
            experts = torch.multinomial(self.gate_weights.detach().to(device), 1, generator=generator).squeeze(1)
            joint_expert = experts[self.joint_robot.to(device)].to(probs.device)
            joints = torch.arange(probs.shape[0], device=probs.device)
            probs = self.expert_log_probs.detach()[joint_expert, joints].exp()  # (J, A)
        return torch.multinomial(probs.to(device), 1, generator=generator).squeeze(1).to(probs.device)

    def mode(self) -> torch.Tensor:
        """A most probable action per joint, (J,) int64.

        per_joint: the per-joint argmax of p_j, which is the exact mode of the product. whole_action:
        the per-joint argmax of the marginals is not the mode of a mixture (nor even a likely action:
        it can mix the modes of different experts), and the exact mode needs a search over A^J
        actions. It returns, per robot, the expert mode a^k = argmax pi^k (per joint) with the
        highest mixture probability pi(a^k): exact when one expert has all the weight, and within a
        factor K of the exact mode's probability in general, since
        max_a pi(a) <= sum_k w_k pi^k(a^k) <= K max_k w_k pi^k(a^k) <= K max_k pi(a^k).
        Ties go to the lower expert index.
        """
        if self.form != "whole_action":
            return self.joint_log_probs.argmax(dim=1)
        candidates = self.expert_log_probs.argmax(dim=2)  # (K, J): each expert's per-joint mode
        scores = torch.stack([self.log_prob(candidate) for candidate in candidates], dim=1)  # (R, K)
        best = scores.argmax(dim=1)  # (R,)
        joints = torch.arange(candidates.shape[1], device=candidates.device)
        return candidates[best[self.joint_robot], joints]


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
        """Eq. 4 in log space, in the config's ``mixture_form``; the per-joint mixture is
        log p_j(a) = logsumexp_k(log w_k(z) + log pi^k_j(a | s)) in both forms."""
        weights = self.gate_weights(batch.latent)
        expert_log_probs = torch.stack([torch.log_softmax(expert(batch), dim=1) for expert in self.experts])
        log_weights = torch.log_softmax(self.gate(batch.latent), dim=1)  # log w, exact (no log of a rounded 0)
        joint_log_weights = log_weights[batch.joint_robot].t().unsqueeze(2)  # (K, J, 1)
        joint_log_probs = torch.logsumexp(joint_log_weights + expert_log_probs, dim=0)
        return MixtureDistribution(joint_log_probs, expert_log_probs, weights, batch.joint_robot, log_weights,
                                   self.config.mixture_form)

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
