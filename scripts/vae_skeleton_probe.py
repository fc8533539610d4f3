"""Where the skeletons of a VAE's decoded designs are lost: bones and contacts through the compiler's merges.

The compiler (``eco.morph.compiler``) peels the soft shell, splits each bone label into regions,
merges regions that are small or thin (steps 4-5), then merges every cycle of the contact graph
(step 6: bones sharing at least ``min_contact_faces`` faces; 1.25 at 32³, so 2 faces) into one
bone, and asks for at least ``min_joints`` (2) joints. For each compiler outcome of a set of
designs this prints the means of: bone labels; regions before and after steps 4-5; contact edges
after them (a tree of n bones has n - 1) and the median faces an edge shares; bones after step 6,
with how many designs step 6 left with each number of bones.

The sets: ``--random`` decodes of random latents (seed 0: the draws ``eco.genome.evaluate``
reports), and the generator's own held-out designs (``--data``, the first designs of
``train.heldout_seed``) with their reconstructions (the posterior means decoded).
``--merge-fragments`` also reports the random decodes after ``merge_fragments``, a decode rule
that gives each bone label one region. docs/benchmarks.md "Why random decodes have too few
joints" has its figures.

    python scripts/vae_skeleton_probe.py eco/assets/vae/grid32.pt --random 300 --data 300 --merge-fragments

At 32³ on the 2-core VM: about a minute per 300 designs.
"""

from __future__ import annotations

import argparse
import collections

import numpy as np
import torch
from scipy import ndimage

from eco.genome.checkpoint import load_vae
from eco.genome.data import heldout_designs
from eco.genome.metrics import compile_outcomes, random_latents
from eco.morph.compiler import (
    _CUBE_STRUCTURE,
    _FACE_STRUCTURE,
    CompilerThresholds,
    _merge_contact_cycles,
    _merge_small_and_thin,
    _Regions,
    peeled_body,
)
from eco.morph.spec import EMPTY, FIRST_BONE


def skeleton_counts(design: np.ndarray) -> dict[str, float]:
    """Bone labels, regions before / after the small and thin merges, contact edges and the median faces
    they share, and bones after the cycle merges, of one design (G, G, G); {} for an empty one."""
    th = CompilerThresholds.for_grid(design.shape[0])
    occupied = design != EMPTY
    if not np.any(occupied):
        return {}
    _, work, _ = peeled_body(design, occupied, th)
    labels = len(np.unique(work[work >= FIRST_BONE]))
    regions = _Regions(work)
    before = len(regions.size)
    _merge_small_and_thin(regions, th)
    after = len(regions.size)
    faces = [f for f in regions.contacts.values() if f >= th.min_contact_faces]
    _merge_contact_cycles(regions, th)
    return {"labels": labels, "regions": before, "after_small_thin": after, "contact_edges": len(faces),
            "faces_per_edge": float(np.median(faces)) if faces else 0.0, "after_cycles": len(regions.size)}


def merge_fragments(design: np.ndarray, rounds: int = 3) -> np.ndarray:
    """A decode rule tried and not adopted: every region of a bone label but its largest takes the label
    of the bone it shares most faces with (a region touching no other bone keeps its label)."""
    out = design.copy()
    for _ in range(rounds):
        changed = False
        for label in np.unique(out[out >= FIRST_BONE]):
            regions, count = ndimage.label(out == label, structure=_CUBE_STRUCTURE)
            if count < 2:
                continue
            largest = 1 + int(np.argmax(np.bincount(regions.ravel())[1:]))
            for region in range(1, count + 1):
                if region == largest:
                    continue
                mask = regions == region
                touching = out[ndimage.binary_dilation(mask, _FACE_STRUCTURE) & ~mask]
                touching = touching[(touching >= FIRST_BONE) & (touching != label)]
                if len(touching):
                    out[mask] = np.bincount(touching).argmax()
                    changed = True
        if not changed:
            break
    return out


def report(name: str, designs: np.ndarray) -> None:
    """Print the skeleton counts of ``designs`` (N, G, G, G) grouped by compiler outcome."""
    groups: dict[str, list[dict[str, float]]] = collections.defaultdict(list)
    for design, outcome in zip(designs, compile_outcomes(designs)):
        groups["valid" if outcome is None else outcome.value].append(skeleton_counts(design))
    print(f"{name}: {len(designs)} designs")
    for outcome, rows in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        rows = [r for r in rows if r]
        if not rows:
            print(f"  {outcome:22s} {len(groups[outcome]):5d}")
            continue
        means = "  ".join(f"{k} {np.mean([r[k] for r in rows]):5.2f}" for k in rows[0])
        left = collections.Counter(int(r["after_cycles"]) for r in rows)
        print(f"  {outcome:22s} {len(rows):5d} ({len(rows) / len(designs):.3f})  {means}  bones left {sorted(left.items())}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--random", type=int, default=300, help="random latents to decode (seed 0)")
    parser.add_argument("--data", type=int, default=300, help="held-out generator designs (0: none)")
    parser.add_argument("--merge-fragments", action="store_true",
                        help="also report the random decodes under merge_fragments (a decode rule not adopted)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    if args.random < 0 or args.data < 0:
        parser.error("--random and --data count designs: give 0 or more")
    torch.set_num_threads(args.threads)
    vae = load_vae(args.checkpoint)
    if args.random:
        designs = vae.decode(random_latents(vae, args.random, 0))
        report("random latents", designs)
        if args.merge_fragments:
            report("random latents, fragments merged", np.stack([merge_fragments(d) for d in designs]))
    if args.data:
        designs = heldout_designs(vae.config.grid, args.data, vae.genome_config.train.heldout_seed)
        report("held-out designs", designs)
        report("their reconstructions", vae.decode(vae.encode(designs)[0]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
