"""``eco sizes``: parameter counts of the paper's controllers vs. the paper's Table 3.

Prints, for 1, 2, 4 and 8 experts, the per-expert, total policy (experts; the gate is listed
apart, the paper leaves it out) and critic parameter counts next to the paper's, with the relative
difference. ``search`` is how the widths in ``eco.policy.config`` were found: every width of the
reference architecture is scaled by one factor (each rounded to a multiple of 8) until the count is
closest to the budget. ``--reduced`` prints the reduced presets (``REDUCED_EXPERTS``): each K's
total and its ratio to the 1-expert total next to Table 3's ratio.
"""

from __future__ import annotations

import sys

import torch
from torch import nn

from eco.policy.config import (
    PAPER_CRITIC,
    PAPER_CRITIC_PARAMETERS,
    PAPER_EXPERT_PARAMETERS,
    PAPER_EXPERTS,
    PAPER_POLICY_PARAMETERS,
    REDUCED_CRITIC,
    REDUCED_EXPERTS,
    CriticConfig,
    ExpertConfig,
    GraphEncoderConfig,
)
from eco.policy.critic import Critic
from eco.policy.expert import GraphTransformerExpert

#: Allowed relative deviation from the paper's counts.
TOLERANCE = 0.05


def parameter_count(module: nn.Module) -> int:
    """Number of scalar parameters of ``module``."""
    return sum(p.numel() for p in module.parameters())


def expert_parameter_count(config: ExpertConfig) -> int:
    """Parameters of one expert with ``config`` (built on the meta device: no memory, no init)."""
    with torch.device("meta"):
        return parameter_count(GraphTransformerExpert(config))


def critic_parameter_count(config: CriticConfig) -> int:
    """Parameters of the critic with ``config``."""
    with torch.device("meta"):
        return parameter_count(Critic(config))


def _round8(x: float) -> int:
    return max(8, int(round(x / 8.0)) * 8)


def scaled_encoder(scale: float, graph_widths: tuple[int, ...] = (256, 512, 512)) -> GraphEncoderConfig:
    """The reference encoder (U-Net 64/128, graph 256-512-512) with every width times ``scale``."""
    return GraphEncoderConfig(
        unet_channels=(_round8(64 * scale), _round8(128 * scale)),
        graph_widths=tuple(_round8(w * scale) for w in graph_widths),
    )


def search(budget: int, critic: bool = False) -> tuple[float, int, ExpertConfig | CriticConfig]:
    """The width scale whose (expert or critic) count is closest to ``budget``: (scale, count, config)."""
    best = None
    for step in range(40, 241):
        scale = step / 200.0
        encoder = scaled_encoder(scale)
        head = (_round8(256 * scale),)
        if critic:
            config = CriticConfig(encoder=encoder, head_widths=head)
            count = critic_parameter_count(config)
        else:
            config = ExpertConfig(encoder=encoder, head_widths=head)
            count = expert_parameter_count(config)
        if best is None or abs(count - budget) < abs(best[1] - budget):
            best = (scale, count, config)
    return best


def size_rows(latent_dim: int = 512) -> list[dict]:
    """One row per paper variant: expert_count, expert, policy, gate, critic counts and the paper's."""
    critic = critic_parameter_count(PAPER_CRITIC)
    rows = []
    for expert_count, config in PAPER_EXPERTS.items():
        expert = expert_parameter_count(config)
        paper_expert = PAPER_EXPERT_PARAMETERS[expert_count]
        rows.append(
            dict(
                expert_count=expert_count,
                expert=expert,
                paper_expert=paper_expert,
                policy=expert * expert_count,
                paper_policy=PAPER_POLICY_PARAMETERS[expert_count],
                gate=latent_dim * expert_count + expert_count,
                critic=critic,
                paper_critic=PAPER_CRITIC_PARAMETERS,
            )
        )
    return rows


def reduced_rows() -> list[dict]:
    """One row per reduced preset: expert_count, expert, policy (K x expert), critic, and the policy's
    ratio to the 1-expert policy next to Table 3's ratio."""
    critic = critic_parameter_count(REDUCED_CRITIC)
    one = expert_parameter_count(REDUCED_EXPERTS[1])
    rows = []
    for k, config in REDUCED_EXPERTS.items():
        expert = expert_parameter_count(config)
        rows.append(dict(expert_count=k, expert=expert, policy=k * expert, critic=critic, ratio=k * expert / one,
                         paper_ratio=PAPER_POLICY_PARAMETERS[k] / PAPER_POLICY_PARAMETERS[1]))
    return rows


def _m(count: int) -> str:
    return f"{count / 1e6:.3f}M"


def _pct(ours: int, paper: int) -> str:
    return f"{100.0 * (ours / paper - 1.0):+.1f}%"


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("sizes", "Parameter counts of the paper's controllers (Table 3) and of the reduced presets; "
                        "exit status 1 when a paper size is off by more than the tolerance.")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--reduced", action="store_true", help="the reduced presets (the paper's widths / 4) instead")
    which.add_argument("--search", action="store_true", help="search the width scale that meets each paper budget")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.search:
        for expert_count, budget in PAPER_EXPERT_PARAMETERS.items():
            scale, count, config = search(budget)
            print(f"{expert_count} experts: scale {scale:.3f} -> {count} ({_pct(count, budget)}): {config}")
        scale, count, config = search(PAPER_CRITIC_PARAMETERS, critic=True)
        print(f"critic: scale {scale:.3f} -> {count} ({_pct(count, PAPER_CRITIC_PARAMETERS)}): {config}")
        return 0
    if args.reduced:
        print(f"{'experts':>7}  {'expert':>8} {'policy':>8} {'ratio':>6} {'paper':>6}   {'critic':>8}")
        for row in reduced_rows():
            print(f"{row['expert_count']:>7}  {_m(row['expert']):>8} {_m(row['policy']):>8} {row['ratio']:>6.3f} "
                  f"{row['paper_ratio']:>6.3f}   {_m(row['critic']):>8}")
        return 0
    rows = size_rows()
    header = f"{'experts':>7}  {'expert':>8} {'paper':>8} {'diff':>6}   {'policy':>8} {'paper':>8} {'diff':>6}   {'gate':>6}   {'critic':>8} {'paper':>8} {'diff':>6}"
    print(header)
    print("-" * len(header))
    worst = 0.0
    for row in rows:
        print(
            f"{row['expert_count']:>7}  {_m(row['expert']):>8} {_m(row['paper_expert']):>8} {_pct(row['expert'], row['paper_expert']):>6}"
            f"   {_m(row['policy']):>8} {_m(row['paper_policy']):>8} {_pct(row['policy'], row['paper_policy']):>6}"
            f"   {row['gate']:>6}   {_m(row['critic']):>8} {_m(row['paper_critic']):>8} {_pct(row['critic'], row['paper_critic']):>6}"
        )
        for ours, paper in ((row["expert"], row["paper_expert"]), (row["critic"], row["paper_critic"])):
            worst = max(worst, abs(ours / paper - 1.0))
    print(f"\nlargest deviation {100 * worst:.2f}% (tolerance {100 * TOLERANCE:.0f}%); the gate (latent 512) is not in the paper's counts")
    return 0 if worst <= TOLERANCE else 1
