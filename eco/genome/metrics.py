"""Quality of a VAE on held-out synthetic designs: reconstruction, validity, random-latent validity."""

from __future__ import annotations

import numpy as np
import torch

from eco.genome.loss import vae_loss
from eco.genome.model import VAE
from eco.morph import FIRST_BONE, compile_robot
from eco.morph.spec import InvalidReason


def compile_outcomes(designs: np.ndarray) -> list[InvalidReason | None]:
    """For each label grid (N, G, G, G): None if ``compile_robot`` accepts it, else the rule that
    rejected it."""
    outcomes = []
    for design in designs:
        spec = compile_robot(design)
        outcomes.append(None if spec else spec.reason)
    return outcomes


def valid_fraction(designs: np.ndarray) -> float:
    """Fraction of label grids (N, G, G, G) that ``compile_robot`` accepts (NaN for none)."""
    return outcome_fractions(compile_outcomes(designs), "")["valid"]


def outcome_fractions(outcomes: list[InvalidReason | None], prefix: str) -> dict[str, float]:
    """``{prefix}valid`` and ``{prefix}invalid_{reason}`` for every InvalidReason: fractions of
    ``outcomes`` (``compile_outcomes``) that sum to 1 (NaN when there are none)."""
    n = len(outcomes)
    fractions = {f"{prefix}valid": sum(o is None for o in outcomes) / n if n else float("nan")}
    for reason in InvalidReason:
        fractions[f"{prefix}invalid_{reason.value}"] = sum(o is reason for o in outcomes) / n if n else float("nan")
    return fractions


def _iou(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Pooled IoU over all designs and mean per-design IoU of boolean sets (N, G, G, G)."""
    inter = np.logical_and(a, b).reshape(len(a), -1).sum(1).astype(np.float64)
    union = np.logical_or(a, b).reshape(len(a), -1).sum(1).astype(np.float64)
    pooled = inter.sum() / max(union.sum(), 1.0)
    per = np.where(union > 0, inter / np.maximum(union, 1.0), 1.0)
    return float(pooled), float(per.mean())


def reconstruction_metrics(originals: np.ndarray, decoded: np.ndarray) -> dict[str, float]:
    """Voxel accuracy, occupied-set IoU, bone-set IoU (pooled and per-design mean), bone-id accuracy."""
    occ_pooled, occ_mean = _iou(originals > 0, decoded > 0)
    bone_pooled, bone_mean = _iou(originals >= FIRST_BONE, decoded >= FIRST_BONE)
    bone = originals >= FIRST_BONE
    return {
        "voxel_accuracy": float((originals == decoded).mean()),
        "occupied_iou": occ_pooled,
        "occupied_iou_per_design": occ_mean,
        "bone_iou": bone_pooled,
        "bone_iou_per_design": bone_mean,
        "bone_id_accuracy": float((originals[bone] == decoded[bone]).mean()) if bone.any() else float("nan"),
    }


@torch.no_grad()
def heldout_loss(vae: VAE, designs: np.ndarray, beta: float, batch_size: int = 64, weighted: float = 1.0) -> dict[str, float]:
    """Loss terms on ``designs`` with z = mean (no sampling noise), averaged over batches."""
    was = vae.training
    vae.eval()
    sums: dict[str, float] = {}
    n = 0
    for start in range(0, len(designs), batch_size):
        labels = torch.from_numpy(designs[start : start + batch_size]).to(vae.device)
        logits, mean, logvar = vae(labels, sample=False)
        terms = vae_loss(logits.float(), labels, mean.float(), logvar.float(), beta, weighted=weighted)
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + float(v) * len(labels)
        n += len(labels)
    vae.train(was)
    return {f"heldout_{k}": v / max(n, 1) for k, v in sums.items()}


#: Floor of a measured latent std: CMA-ES needs every dimension's std positive, and principal axes
#: beyond the number of designs measured have (numerically) none.
MIN_LATENT_STD = 1e-6


@torch.no_grad()
def latent_stats(vae: VAE, designs: np.ndarray, basis: str = "identity") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Genome coordinates of ``vae`` measured on the posterior means of ``designs`` (N, G, G, G).

    Returns ``(mean, std, basis)``: the per-dimension mean and std (d,) float32 of the posterior
    means in the basis (d, d) float32 returned, an orthonormal matrix whose columns are the genome
    axes in the network's coordinates (z = u @ basis). ``basis="identity"`` keeps the network's
    coordinates; ``"principal"`` takes the eigenvectors of the means' covariance, largest
    eigenvalue first, each signed so that its largest-magnitude entry is positive (deterministic),
    which makes the means uncorrelated across genome dimensions.
    """
    raw, _ = vae.encode(designs, raw=True)
    return stats_of_means(raw, basis)


def stats_of_means(raw: np.ndarray, basis: str = "identity") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``latent_stats`` of posterior means ``raw`` (N, d) in the network's coordinates, already encoded."""
    raw = np.asarray(raw, np.float64)
    d = raw.shape[1]
    if basis == "identity":
        axes = np.eye(d)
    elif basis == "principal":
        centred = raw - raw.mean(0)
        eigenvalues, vectors = np.linalg.eigh(centred.T @ centred)
        axes = vectors[:, np.argsort(eigenvalues)[::-1]]
        biggest = np.abs(axes).argmax(0)
        axes = axes * np.sign(axes[biggest, np.arange(d)])
    else:
        raise ValueError(f"latent basis must be 'principal' or 'identity', got {basis!r}")
    z = raw @ axes
    std = np.maximum(z.std(0), MIN_LATENT_STD)
    return z.mean(0).astype(np.float32), std.astype(np.float32), axes.astype(np.float32)


def random_latents(vae: VAE, count: int, seed: int) -> np.ndarray:
    """``count`` genomes (count, d) float32 drawn from N(vae.latent_mean, vae.latent_std**2) per dimension with ``seed``."""
    rng = np.random.default_rng(seed)
    mu, std = vae.latent_mean.cpu().numpy(), vae.latent_std.cpu().numpy()
    return (mu + std * rng.standard_normal((count, mu.shape[0]))).astype(np.float32)


@torch.no_grad()
def evaluate_vae(
    vae: VAE,
    designs: np.ndarray,
    random_count: int = 1000,
    seed: int = 0,
    beta: float = 1.0,
    compile_designs: bool = True,
    weighted: float = 1.0,
) -> dict[str, float]:
    """All quality metrics of ``vae`` on held-out ``designs`` (N, G, G, G).

    Reconstructions decode the posterior mean. Random latents are drawn from
    N(vae.latent_mean, vae.latent_std**2) per dimension with ``seed``. ``valid_fraction_data`` is the
    base rate: the fraction of the held-out designs themselves that compile. ``rejected_*`` say
    which compiler rule turned the invalid ones down (``outcome_fractions``: ``rejected_data_``,
    ``rejected_reconstructed_`` and ``rejected_random_`` then ``invalid_<reason>``), as fractions of
    all the set's designs.
    """
    mean, _ = vae.encode(designs)
    decoded = vae.decode(mean)
    out: dict[str, float] = {"heldout_count": float(len(designs))}
    out.update(reconstruction_metrics(designs, decoded))
    out.update(heldout_loss(vae, designs, beta, weighted=weighted))
    if compile_designs:
        random_designs = vae.decode(random_latents(vae, random_count, seed))
        for name, grids in (("data", designs), ("reconstructed", decoded), ("random", random_designs)):
            fractions = outcome_fractions(compile_outcomes(grids), f"rejected_{name}_")
            out[f"valid_fraction_{name}"] = fractions.pop(f"rejected_{name}_valid")
            out.update(fractions)
        out["random_count"] = float(random_count)
        out["random_occupied_fraction"] = float((random_designs > 0).mean())
        out["random_bone_fraction"] = float((random_designs >= FIRST_BONE).mean())
    return out
