"""Config schema of the latent genome: the VAE's shape and its training run.

Frozen dataclasses are the schema; a YAML file under ``configs/vae/`` only overrides fields
(``{model: {...}, train: {...}}``); unknown keys are errors that name the key.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar, Literal, Mapping

from eco.config import AT_LEAST_1, NON_NEGATIVE, at_least, check_fields, from_dict, invariant, load_yaml, relation

#: Labels per voxel: 0 empty, 1 soft, 2..9 bone id (K = 8 bones, K + 2 = 10 classes).
LABEL_COUNT = 10


def _grid_levels_text(c: "VAEConfig", at: str) -> str:
    what = "" if c.resample == 1 else f", and its network grid (grid / resample = {c.network_grid})"
    return f"must be >= 8{what} and divisible by 2**levels = {2**c.levels}"


#: ``VAEConfig.grid``: a whole number of resample blocks, at least 8 network voxels a side ...
RESAMPLED_GRID = relation(lambda v, c: c.resample == 1 or (v % c.resample == 0 and v // c.resample >= 8),
                          "must be divisible by {at}resample = {c.resample} into a network grid of at least 8")
#: ... and a network grid that halves ``levels`` times.
LEVELLED_GRID = relation(lambda v, c: v >= 8 and c.network_grid % 2**c.levels == 0, _grid_levels_text)


@dataclasses.dataclass(frozen=True)
class VAEConfig:
    """Shape of the VAE (the reference: grid 64, latent 512, width 32, 3 levels, bottleneck 8³)."""

    key_prefix: ClassVar[str] = "model."
    """Where a genome config file holds this block (``check_fields`` names keys under it)."""

    grid: int = invariant(16, RESAMPLED_GRID, LEVELLED_GRID)
    """Voxels per side of the label grid G; must be divisible by 2**levels."""
    latent_size: int = invariant(512, AT_LEAST_1)
    """Dimension d of the latent genotype z."""
    width: int = invariant(16, AT_LEAST_1)
    """Channels after the encoder stem; level l has width * 2**l channels (reference: 32)."""
    channels: tuple[int, ...] = invariant((), relation(lambda v, c: not v or (len(v) == c.levels + 1 and min(v) >= 1), lambda c, at: (
        f"must hold levels + 1 = {c.levels + 1} positive counts (level 0 first), or be empty for width * 2**level")))
    """Channels of each level 0..levels when not the doubling rule width * 2**l (empty: the rule;
    ``width`` is then unused). A compact large-grid model keeps few channels at full resolution,
    where the voxels are most numerous, and a model grown from one of half the grid
    (``eco.genome.grow``) has that model's channels at its levels 1..levels."""
    top_blocks: int = invariant(-1, at_least(-1, " (-1: model.blocks)"))
    """Residual blocks at full resolution in the encoder and the decoder (-1: ``blocks``); 0 makes
    the stem's output go straight to the first stride-2 conv (a strided early layer)."""
    levels: int = invariant(2, AT_LEAST_1)
    """Stride-2 down/up-sampling levels; the bottleneck grid is G / 2**levels (reference: 3)."""
    blocks: int = invariant(1, AT_LEAST_1)
    """Residual blocks per level in the encoder and the decoder."""
    pool_channels: int = invariant(256, NON_NEGATIVE)
    """Channels of a 1x1 conv before the global max-pool (reference: 256, the deepest width); it
    widens the pooled code when width * 2**levels is small (0: pool the deepest features as they are)."""
    coordinates: bool = False
    """Append 3 voxel-coordinate channels in [-1, 1] to the encoder input (CoordConv): the global
    max-pool is translation invariant, so without them the encoder sees positions only through
    the zero padding."""
    label_count: int = invariant(LABEL_COUNT, at_least(3, " (empty, soft, one bone)"))
    """Classes per voxel (K + 2); the morphology pipeline's convention is 10."""
    groups: int = invariant(8, AT_LEAST_1)
    """GroupNorm groups (capped at the channel count); GroupNorm keeps outputs batch-independent."""
    resample: int = invariant(1, at_least(1, " (1: the network works at the design's grid)"))
    """Design voxels per network voxel along each axis: the network works on a grid of
    G / resample. Above 1 (a coarse model) the encoder reads the design mode-pooled over
    resample³ blocks and the decoder's logits are trilinearly upsampled back to G³, so a 64³ model
    with resample 2 costs a 32³ network and can start as a trained 32³ model (``--init``); it has
    no learned layer at full resolution, which bounds its IoU (docs/benchmarks.md)."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)

    @property
    def widths(self) -> list[int]:
        """Channels per level 0..levels: ``channels``, or width * 2**level."""
        return list(self.channels) if self.channels else [self.width * 2**level for level in range(self.levels + 1)]

    @property
    def full_res_blocks(self) -> int:
        """Residual blocks at full resolution (``top_blocks``, or ``blocks`` when it is -1)."""
        return self.blocks if self.top_blocks < 0 else self.top_blocks

    @property
    def network_grid(self) -> int:
        """Voxels per side of the grid the network works on (``grid / resample``)."""
        return self.grid // self.resample

    @property
    def bottleneck(self) -> int:
        """Voxels per side of the deepest feature grid."""
        return self.network_grid // 2**self.levels

    def network(self) -> "VAEConfig":
        """This shape with the design grid set to the network's (``resample`` 1): two configs
        with the same ``network()`` have the same parameters, so weights move between them."""
        return dataclasses.replace(self, grid=self.network_grid, resample=1)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run: fresh synthetic body plans every step, AdamW, periodic held-out evaluation."""

    key_prefix: ClassVar[str] = "train."
    """Where a genome config file holds this block (``check_fields`` names keys under it)."""

    steps: int = 20000
    """Optimizer steps in the whole run (a resumed run continues up to this count)."""
    batch_size: int = 32
    """Designs per step."""
    lr: float = 1e-3
    """AdamW learning rate (reference 3e-5 at batch 32 over 12.8M designs; we see far fewer designs)."""
    lr_final_fraction: float = 0.1
    """Cosine decay of the learning rate to this fraction of ``lr`` at ``steps``."""
    warmup_steps: int = 200
    """Linear learning-rate warm-up [steps]."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    beta: float = 1.0
    """Weight of the KL term (KL averaged over latent dimensions, as in the reference)."""
    beta_warmup_steps: int = 1000
    """The KL weight ramps linearly from 0 to ``beta`` over these steps (0: no ramp)."""
    weighted_ce: float = 1.0
    """Weight of the inverse-class-frequency weighted CE term (reference: 1). Its weights give the
    eight rare bone-id classes most of the term, which biases the argmax towards bone."""
    class_weight_floor: float = 1e-4
    """Class frequencies below this are clamped before inversion (absent classes get a finite weight)."""
    grad_clip: float = 1.0
    """Gradient-norm clip (0: none)."""
    seed: int = 0
    """Seeds the weights and the training stream: step t draws designs with seed (seed, t)."""
    heldout_seed: int = 987654321
    """Seed of the held-out synthetic designs (never drawn by training seeds)."""
    eval_every: int = 500
    """Held-out loss and metrics every this many steps."""
    eval_count: int = 256
    """Held-out designs in the periodic evaluation (the final report uses 1000)."""
    checkpoint_every: int = 500
    """Atomic checkpoint every this many steps (and at the end or the wall-time limit)."""
    stats_count: int = 2000
    """Synthetic designs encoded to measure the per-dimension latent mean and std (at every save; the
    final export may measure on more, ``eco.genome.export --stats-count``: a d-dimensional covariance
    from N designs is off by about sqrt(d / N) relative, 0.5 for 512 dims from 2000)."""
    latent_basis: Literal["principal", "identity"] = "principal"
    """Genome coordinates measured with the latent stats: ``principal``, the principal axes of the
    encoded designs' posterior means (largest variance first), so that the per-dimension Gaussian
    N(latent_mean, latent_std) is their full-covariance Gaussian; ``identity``, the network's own
    coordinates (the reference's, whose diagonal Gaussian ignores the correlations)."""
    data_workers: int = 0
    """Background processes generating body plans (0: generate in the training process)."""
    permute_bones: bool = False
    """Randomly re-index bone ids of each training design (the generator's ids are tree order)."""
    valid_only: bool = False
    """Train on, and measure the latent mean and std over, only designs that compile to robots
    (rejection from the generator stream; costs a compile per design and about 1.9 generated
    designs per kept one). The periodic and final held-out metrics stay on the unfiltered
    held-out designs, comparable with runs without it; ``eco.genome.evaluate`` also reports the
    reconstruction metrics on valid held-out designs."""
    reuse: int = invariant(1, relation(lambda v, c: v >= 1 and c.batch_size % v == 0, (
        "must be >= 1 and divide {at}batch_size = {c.batch_size} (each step takes batch_size / reuse fresh designs)")))
    """Presentations per generated design (1: every design once, the plain stream). With R > 1 each
    step takes batch_size / R fresh designs (stream item t, so the data workers need to deliver only
    1/R of the model's rate) and fills the rest of the batch with designs drawn uniformly from a
    pool of the last ``pool_size`` fresh ones (``eco.genome.pool``); a design is presented R times
    on average. batch_size must be divisible by R."""
    pool_size: int = invariant(0, NON_NEGATIVE)
    """Designs kept for reuse (``reuse`` > 1); 0: 256 fresh batches' worth. On the training device."""
    augment: bool = False
    """Apply an independent random symmetry of the cube (one of the 48 axis permutations and flips)
    to every design of a batch. The generator draws isotropic directions and centres the body, and
    the compiler's checks are geometric, so the training distribution and validity are unchanged."""
    channels_last: bool = False
    """Train with channels-last 3D tensors (NDHWC memory layout; a speed option on GPUs)."""
    compile: bool = False
    """Run the training step's encoder and decoder ``torch.compile``d
    (``eco.genome.model.training_forward``; a speed option on GPUs: 1.28x the model step on an H100,
    after about 35 s more start-up for the compilation; the same weights and results up to
    floating-point rounding)."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class GenomeConfig:
    """A VAE training config file: ``model`` and ``train`` sections."""

    model: VAEConfig = dataclasses.field(default_factory=VAEConfig)
    """Shape of the VAE."""
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)
    """The training run."""


def load_genome_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> GenomeConfig:
    """Defaults, overridden by the YAML file at ``path`` and then by ``overrides`` (nested dict)."""
    from eco.config import merge

    data: dict[str, Any] = load_yaml(path) if path is not None else {}
    if overrides:
        data = merge(data, overrides)
    return from_dict(GenomeConfig, data)
