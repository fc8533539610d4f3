"""Controller configs: frozen dataclasses (the schema; YAML only overrides via ``eco.config.from_dict``).

The presets are named constructors of ``PolicyConfig``: ``PolicyConfig.paper(expert_count)`` sets
width and depth so that each variant matches the parameter budget of the ECo-MoE paper's Table 3
(``PAPER_EXPERTS``, ``PAPER_CRITIC``; ``eco sizes`` prints the table);
``PolicyConfig.reduced`` is the paper's family scaled down for CPU reproductions at 16^3
(``REDUCED_EXPERTS``, ``REDUCED_CRITIC``); ``PolicyConfig.small`` is the CPU-sized controller of the
smoke and default runs and ``PolicyConfig.tiny`` a smaller one for tests. A run config names a
preset as ``policy_preset: paper-4``; ``POLICY_PRESETS`` is the one table from those names to the
constructors. Every value range is declared on its field (``eco.config.invariant``: no controller
config can be built outside them).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable, Literal

from eco.config import AT_LEAST_1, POSITIVE, ConfigError, at_least, check_fields, each, invariant, one_of, rule

#: Target joint angles [rad] of the categorical action (index 0..4).
ACTION_ANGLES = (-1.4, -0.7, 0.0, 0.7, 1.4)
#: The two readings of Eq. 4 (``PolicyConfig.mixture_form``).
MIXTURE_FORMS = ("per_joint", "whole_action")

#: The U-Net's compute types (``GraphEncoderConfig.unet_dtype``).
UNET_DTYPES = ("float32", "bfloat16")
#: Every layer width of every network [features].
WIDTH = at_least(1, " (a layer width)")


@dataclasses.dataclass(frozen=True)
class GraphEncoderConfig:
    """Voxel branch + graph-transformer trunk shared by experts and the critic."""

    voxel_mlp_widths: tuple[int, ...] = invariant(
        (64,), rule(len, "needs at least one layer (its last width is the voxel feature width)"), each(WIDTH))
    """Hidden/output widths of the per-voxel MLP on (velocity, strain); the last is the voxel feature width."""
    voxel_pooling: Literal["unet", "sparse"] = "unet"
    """How voxel features reach the bones: "unet" = scatter-max into a dense grid around the robot COM,
    a 2-level 3D U-Net, each bone reads the cell of its COM (the reference); "sparse" = segment-max of
    the voxel features onto each voxel's bone (no grid, much cheaper)."""
    unet_channels: tuple[int, int] = invariant(
        (64, 128), rule(lambda v: len(v) == 2, "needs 2 entries (full, half resolution)"), each(WIDTH))
    """U-Net channels at full and half resolution; the bone reads ``unet_channels[0]`` features."""
    grid_cells: int = invariant(64, rule(lambda v: v >= 2 and v % 2 == 0, "must be even and at least 2"))
    """Cells per side of the dense voxel grid (even; "unet" only)."""
    grid_half_width: float = invariant(0.384, POSITIVE)
    """Half the side of the dense grid [m], centred on the robot COM ("unet" only)."""
    unet_dtype: Literal["float32", "bfloat16"] = invariant("float32", one_of(UNET_DTYPES))
    """"unet" only: the precision of the U-Net's convolutions. ``bfloat16`` runs them under
    ``torch.autocast`` (weights and gradients stay float32, the output is cast back to float32):
    on a GPU the convolutions use tensor cores; values agree with float32 to bfloat16's 8-bit
    mantissa. A different function in the last bits, so it is part of the experiment."""
    sparse_position_input: bool = True
    """"sparse" only: also feed each voxel's position relative to its bone's COM to the voxel MLP
    (the dense grid encodes where a voxel is; segment pooling would otherwise lose it)."""
    graph_widths: tuple[int, ...] = invariant((256, 512, 512), rule(len, "needs at least one layer"), each(WIDTH))
    """Output width of each transformer-convolution layer (depth = number of entries)."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class ExpertConfig:
    """One graph-transformer expert: encoder + per-joint categorical head."""

    encoder: GraphEncoderConfig = GraphEncoderConfig()
    """The voxel branch and graph trunk."""
    head_widths: tuple[int, ...] = invariant((256,), each(WIDTH))
    """Hidden widths of the per-joint head MLP on [layer-1 feature of both bones, pooled feature]."""
    action_count: int = invariant(len(ACTION_ANGLES), rule(
        lambda v: v == len(ACTION_ANGLES), f"must be {len(ACTION_ANGLES)}, the number of target angles {list(ACTION_ANGLES)} [rad]"))
    """Number of categorical target angles per joint."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class CriticConfig:
    """The value network: its own encoder + an MLP on the pooled graph feature."""

    encoder: GraphEncoderConfig = GraphEncoderConfig(unet_channels=(56, 120), graph_widths=(240, 472, 472))
    """The voxel branch and graph trunk (separate from every expert's); default: the reference's
    widths times 0.925, which matches the paper's 2.038M critic."""
    head_widths: tuple[int, ...] = invariant((240,), each(WIDTH))
    """Hidden widths of the value MLP on the pooled feature."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    """The ECo-MoE controller: K experts mixed by a linear gate on the latent genotype, plus the critic."""

    expert_count: int = invariant(4, AT_LEAST_1)
    """Number of experts K (1 = the non-modular baseline)."""
    latent_dim: int = invariant(512, AT_LEAST_1)
    """Width of the latent genotype z read by the gate."""
    expert: ExpertConfig = ExpertConfig()
    """Architecture of every expert (all experts share it)."""
    critic: CriticConfig = CriticConfig()
    """Architecture of the critic (the same for every expert count)."""
    mixture_form: Literal["per_joint", "whole_action"] = invariant("per_joint", one_of(MIXTURE_FORMS))
    """How Eq. 4, pi(a | s, z) = sum_k w_k(z) pi^k(a | s), reads its action a (``eco.policy.mixture``).
    "per_joint": a is one joint's target angle; each joint's categorical is the w-weighted mixture
    of the experts' categoricals and the robot's action is the product over its joints (the
    joints are independent given s, z). "whole_action": a is the robot's whole action (one angle per
    joint); the policy is a mixture of the experts' whole-action policies, log pi(a) =
    logsumexp_k(log w_k + sum_j log pi^k_j(a_j)): each step one expert, drawn from w, drives every
    joint of the robot. Both have the same per-joint marginals; they agree when one expert has
    all the weight."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)

    # ---- presets: named constructors (``POLICY_PRESETS`` maps a run config's names to them) ----
    @classmethod
    def paper(cls, expert_count: int = 4, latent_dim: int = 512) -> "PolicyConfig":
        """The paper's controller (Table 3) with ``expert_count`` in {1, 2, 4, 8} experts
        (``PAPER_EXPERTS``; the critic ``PAPER_CRITIC``, about 2.04M parameters, for every count);
        ``latent_dim`` the width of z [features]."""
        return cls(expert_count=expert_count, latent_dim=latent_dim, critic=PAPER_CRITIC,
                   expert=_preset_expert(PAPER_EXPERTS, expert_count, "the paper has"))

    @classmethod
    def reduced(cls, expert_count: int = 4, latent_dim: int = 512) -> "PolicyConfig":
        """The paper's controller scaled down for 16^3 CPU runs (``REDUCED_EXPERTS``): ``expert_count``
        in {1, 2, 4, 8}, the same critic for all, total actor parameters in Table 3's proportions."""
        return cls(expert_count=expert_count, latent_dim=latent_dim, critic=REDUCED_CRITIC,
                   expert=_preset_expert(REDUCED_EXPERTS, expert_count, "the reduced presets have"))

    @classmethod
    def small(cls, expert_count: int = 4, latent_dim: int = 512) -> "PolicyConfig":
        """The CPU-sized controller of the smoke and default runs: ``tiny`` at width 32 with
        "sparse" voxel pooling, ``expert_count`` experts."""
        return cls.tiny(expert_count=expert_count, latent_dim=latent_dim, voxel_pooling="sparse", width=32)

    @classmethod
    def tiny(cls, expert_count: int = 2, latent_dim: int = 8, voxel_pooling: str = "sparse", width: int = 16) -> "PolicyConfig":
        """A small controller for tests and CPU smoke runs: every layer ``width`` wide (the graph's
        second layer and the U-Net's half resolution 2 x ``width``), an 8^3 grid of half width 0.2 m
        when ``voxel_pooling="unet"``; the critic has the experts' encoder."""
        encoder = GraphEncoderConfig(
            voxel_mlp_widths=(width,),
            voxel_pooling=voxel_pooling,
            unet_channels=(width, 2 * width),
            grid_cells=8,
            grid_half_width=0.2,
            graph_widths=(width, 2 * width),
        )
        return cls(
            expert_count=expert_count,
            latent_dim=latent_dim,
            expert=ExpertConfig(encoder=encoder, head_widths=(width,)),
            critic=CriticConfig(encoder=encoder, head_widths=(width,)),
        )

    @classmethod
    def preset(cls, name: str, latent_dim: int) -> "PolicyConfig":
        """The preset a run config's ``policy_preset`` names (``POLICY_PRESETS``: ``paper-4`` is
        ``PolicyConfig.paper(4, latent_dim)``); a ``ConfigError`` listing the valid names if none."""
        if name not in POLICY_PRESETS:
            raise ConfigError(f"policy_preset = {name!r} is not one of {', '.join(POLICY_PRESETS)}")
        return POLICY_PRESETS[name](latent_dim)


def _preset_expert(table: dict[int, "ExpertConfig"], expert_count: int, family: str) -> "ExpertConfig":
    if expert_count not in table:
        raise ConfigError(f"{family} configs for {sorted(table)} experts, not {expert_count}")
    return table[expert_count]


# Paper budgets (Table 3): per-expert parameters for 1, 2, 4, 8 experts and the critic. The
# widths below were found with ``eco.policy.sizes.search``; each lands within 2% of its budget.
PAPER_EXPERT_PARAMETERS = {1: 2_563_000, 2: 1_168_000, 4: 597_000, 8: 304_000}
PAPER_CRITIC_PARAMETERS = 2_038_000
#: Table 3's total policy sizes (as printed; 8 x 0.304M rounds to 2.432M, the table says 2.439M).
PAPER_POLICY_PARAMETERS = {1: 2_563_000, 2: 2_337_000, 4: 2_388_000, 8: 2_439_000}

PAPER_EXPERTS: dict[int, ExpertConfig] = {
    # Every width of the reference (U-Net 64/128, graph 256-512-512, head 256) times a factor.
    1: ExpertConfig(  # factor 1: the reference expert
        encoder=GraphEncoderConfig(unet_channels=(64, 128), graph_widths=(256, 512, 512)),
        head_widths=(256,),
    ),
    2: ExpertConfig(  # factor 0.675
        encoder=GraphEncoderConfig(unet_channels=(40, 88), graph_widths=(176, 344, 344)),
        head_widths=(176,),
    ),
    4: ExpertConfig(  # factor 0.455
        encoder=GraphEncoderConfig(unet_channels=(32, 56), graph_widths=(120, 232, 232)),
        head_widths=(120,),
    ),
    8: ExpertConfig(  # factor 0.315
        encoder=GraphEncoderConfig(unet_channels=(24, 40), graph_widths=(80, 160, 160)),
        head_widths=(80,),
    ),
}
"""Per-expert architectures of the paper's 1-, 2-, 4- and 8-expert controllers."""

PAPER_CRITIC = CriticConfig()
"""The paper's critic (about 2.04M parameters for every expert count)."""


# Reduced presets (the paper's claims at reduced scale on CPU, docs/reproduction.md). Every width of the paper's
# K-expert preset (PAPER_EXPERTS[K]) and of its critic divided by 4, rounded to a multiple of 4 (the
# direction of each rounding chosen so that the totals keep Table 3's proportions); the voxel MLP
# 64 / 4 = 16 for every K (as the paper keeps its voxel MLP at 64 for every K); "sparse" voxel
# pooling instead of the dense 64-cell U-Net (which the CPU cannot afford per step), so there are
# no U-Net parameters. Totals (``eco sizes --reduced``): 1 x 127.0k, 2 x 59.0k =
# 118.0k, 4 x 30.0k = 119.8k, 8 x 15.2k = 121.2k, i.e. 0.929 / 0.943 / 0.954 of the 1-expert total
# where Table 3 has 2.337 / 2.388 / 2.439 over 2.563 = 0.912 / 0.932 / 0.952; critic 104.9k for
# every K (the paper's critic is 0.795 of its 1-expert policy, this one 0.826).
def _reduced_encoder(graph_widths: tuple[int, ...]) -> GraphEncoderConfig:
    return GraphEncoderConfig(voxel_mlp_widths=(16,), voxel_pooling="sparse", graph_widths=graph_widths)


REDUCED_EXPERTS: dict[int, ExpertConfig] = {
    1: ExpertConfig(encoder=_reduced_encoder((64, 128, 128)), head_widths=(64,)),  # paper 256-512-512, 256
    2: ExpertConfig(encoder=_reduced_encoder((44, 84, 84)), head_widths=(44,)),  # paper 176-344-344, 176
    4: ExpertConfig(encoder=_reduced_encoder((28, 60, 60)), head_widths=(28,)),  # paper 120-232-232, 120
    8: ExpertConfig(encoder=_reduced_encoder((20, 40, 40)), head_widths=(20,)),  # paper 80-160-160, 80
}
"""Per-expert architectures of the reduced 1-, 2-, 4- and 8-expert controllers (the paper's / 4)."""

REDUCED_CRITIC = CriticConfig(encoder=_reduced_encoder((60, 120, 120)), head_widths=(60,))
"""The reduced critic (the paper's 240-472-472, 240 divided by 4), the same for every K."""


#: A run config's ``policy_preset`` names -> the constructor each stands for, called with the VAE's
#: latent size: ``paper-K`` ``PolicyConfig.paper(K)``, ``reduced-K`` ``PolicyConfig.reduced(K)``,
#: ``small-K`` ``PolicyConfig.small(K)``, ``custom`` the class defaults (the run's ``policy``
#: block then says the rest). The only place a preset name is read.
POLICY_PRESETS: dict[str, Callable[[int], PolicyConfig]] = {
    **{f"paper-{k}": functools.partial(PolicyConfig.paper, k) for k in sorted(PAPER_EXPERTS)},
    **{f"reduced-{k}": functools.partial(PolicyConfig.reduced, k) for k in sorted(REDUCED_EXPERTS)},
    **{f"small-{k}": functools.partial(PolicyConfig.small, k) for k in (1, 4)},
    "custom": lambda latent_dim: PolicyConfig(latent_dim=latent_dim),
}
