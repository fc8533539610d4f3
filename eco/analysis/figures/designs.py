"""Top designs at four points of a trial (voxel renderings, routing insets, genotype bars) and the best rollout as a GIF.

Designs are drawn as the exposed faces of each part (soft tissue, one part per compiled bone):
a face is kept where the neighbouring cell belongs to another part, so bones stay visible through
the translucent soft tissue; the faces form one ``Poly3DCollection`` that matplotlib depth-sorts.
Grids above 32³ are coarsened for drawing (a block is bone when it holds bone, the most frequent
bone id; else soft when it holds soft tissue).
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from eco.analysis.figures.common import BONE_COLORS, DPI, SOFT_ALPHA, SOFT_COLOR, FigureResult, generation_points, save, task_title
from eco.analysis.figures.fitness import field_phrase
from eco.analysis.figures.routing import representative
from eco.analysis.load import Trial
from eco.morph import compile_robot, design_voxel_size

#: Largest grid drawn at full resolution; larger ones are coarsened by an integer factor.
DRAW_GRID = 32
LIGHT = np.array([0.35, -0.55, 0.76]) / np.linalg.norm([0.35, -0.55, 0.76])
GENOTYPE_POSITIVE = "#c2185b"
GENOTYPE_NEGATIVE = "#f8a5c2"
ROUTING_COLOR = "#4a7fc1"


def part_grid(labels: np.ndarray, voxel_size: float) -> np.ndarray:
    """Part id per cell, shape (G, G, G) int32: -2 empty, -1 soft, b >= 0 bone b of the compiled design.

    A design that does not compile is drawn from its labels (bone label - 2 as the bone id).
    """
    grid = np.full(labels.shape, -2, dtype=np.int32)
    spec = compile_robot(labels, voxel_size)
    if spec:
        c = spec.voxel_coords
        grid[c[:, 0], c[:, 1], c[:, 2]] = spec.voxel_bone
        return grid
    grid[labels == 1] = -1
    grid[labels >= 2] = labels[labels >= 2].astype(np.int32) - 2
    return grid


def coarsen(parts: np.ndarray, factor: int) -> np.ndarray:
    """Blocks of ``factor``³ cells to one: the most frequent bone id if any bone, else soft if any soft, else empty."""
    if factor <= 1:
        return parts
    pad = [(0, (-s) % factor) for s in parts.shape]
    p = np.pad(parts, pad, constant_values=-2)
    shape = tuple(s // factor for s in p.shape)
    blocks = p.reshape(shape[0], factor, shape[1], factor, shape[2], factor).transpose(0, 2, 4, 1, 3, 5).reshape(*shape, -1)
    out = np.full(shape, -2, dtype=np.int32)
    out[(blocks == -1).any(axis=-1)] = -1
    bones = int(parts.max()) + 1
    if bones > 0:
        counts = np.stack([(blocks == b).sum(axis=-1) for b in range(bones)], axis=-1)
        has = counts.max(axis=-1) > 0
        out[has] = counts.argmax(axis=-1)[has]
    return out


def exposed_faces(parts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Faces between a cell and a neighbour of another part: quads (F, 4, 3) in cell units, part per face (F,), normals (F, 3)."""
    padded = np.pad(parts, 1, constant_values=-2)
    inner = padded[1:-1, 1:-1, 1:-1]
    quads, owner, normals = [], [], []
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]])
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3
        for sign in (-1, 1):
            index = [slice(1, -1)] * 3
            index[axis] = slice(1 + sign, padded.shape[axis] - 1 + sign)
            neighbour = padded[tuple(index)]
            mask = (inner != -2) & (neighbour != inner)
            cells = np.argwhere(mask)
            if cells.size == 0:
                continue
            corners = np.repeat(cells[:, None, :], 4, axis=1).astype(np.float64)
            corners[:, :, axis] += 1.0 if sign > 0 else 0.0
            corners[:, :, u] += square[:, 0]
            corners[:, :, v] += square[:, 1]
            quads.append(corners)
            owner.append(inner[mask])
            n = np.zeros(3)
            n[axis] = sign
            normals.append(np.repeat(n[None], len(cells), axis=0))
    if not quads:
        return np.zeros((0, 4, 3)), np.zeros(0, np.int32), np.zeros((0, 3))
    return np.concatenate(quads), np.concatenate(owner), np.concatenate(normals)


def part_colors(owner: np.ndarray, normals: np.ndarray | None = None) -> np.ndarray:
    """RGBA per face or voxel: bones coloured per bone id (opaque), soft tissue translucent; lit by ``normals``."""
    rgb = np.where(owner[:, None] < 0, SOFT_COLOR[None], BONE_COLORS[np.maximum(owner, 0) % len(BONE_COLORS)])
    if normals is not None:
        shade = 0.55 + 0.45 * np.clip(normals @ LIGHT, 0.0, 1.0)
        rgb = rgb * shade[:, None]
    alpha = np.where(owner < 0, SOFT_ALPHA, 1.0)
    return np.concatenate([np.clip(rgb, 0, 1), alpha[:, None]], axis=1)


def draw_design(ax, parts: np.ndarray) -> None:
    """Render a part grid on a 3D axes (cropped to the body, equal aspect, no axes)."""
    occupied = np.argwhere(parts != -2)
    ax.set_axis_off()
    if occupied.size == 0:
        return
    lo, hi = occupied.min(axis=0), occupied.max(axis=0) + 1
    crop = parts[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
    factor = max(1, math.ceil(max(crop.shape) / DRAW_GRID))
    crop = coarsen(crop, factor)
    quads, owner, normals = exposed_faces(crop)
    colors = part_colors(owner, normals)
    edge = colors.copy()
    edge[:, :3] *= 0.6
    edge[owner < 0, 3] = 0.0
    ax.add_collection3d(Poly3DCollection(quads, facecolors=colors, edgecolors=edge, linewidths=0.15))
    extent = np.array(crop.shape, dtype=float)
    half = extent.max() / 2
    centre = extent / 2
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1), zoom=1.3)
    ax.view_init(elev=22, azim=-58)


def pick_trial(panel_conditions, length: int):
    """The best condition by mean final cumulative-max fitness, and its representative trial.

    Conditions with a mixture (K >= 2) are preferred, so that the routing insets have something to show.
    """
    from eco.analysis.stats import cumulative_max

    mixtures = [c for c in panel_conditions if c.expert_count >= 2]
    best, best_value = None, -np.inf
    for c in mixtures or panel_conditions:
        finals = [cumulative_max(t.series("mean_fitness", length))[-1] for t in c.trials]
        finals = [f for f in finals if np.isfinite(f)]
        value = float(np.mean(finals)) if finals else -np.inf
        if best is None or value > best_value:
            best, best_value = c, value
    return best, representative(best, length)


def plot_top_designs(trial: Trial, condition_text: str, out: Path, name: str, top: int = 5) -> FigureResult | str:
    """The top ``top`` designs at four generations of ``trial``; returns the reason when nothing can be drawn."""
    points = generation_points(trial.length)
    voxel = trial.voxel_size
    cols, rows = top, len(points)
    cell_w, cell_h, left, head = 2.05, 2.35, 0.55, 0.75
    width, height = left + cols * cell_w + 0.1, head + rows * cell_h + 0.1
    fig = Figure(figsize=(width, height), dpi=DPI)
    drawn = 0
    letter = iter("ABCDEFGHIJKLMNOPQRSTUVWXYZ" * 4)
    for r, g in enumerate(points):
        gen = trial.generations.get(g)
        labels = trial.labels(g) if gen is not None else None
        latents = trial.latents(g) if gen is not None else None
        y0 = (height - head - (r + 1) * cell_h) / height
        fig.text(0.1 / width, y0 + 0.5 * cell_h / height, f"generation {g}", rotation=90, va="center", ha="left",
                 fontsize=9, fontweight="bold")
        ranking = gen.ranking()[:top] if gen is not None else []
        for j in range(cols):
            x0 = (left + j * cell_w) / width
            w, h = cell_w / width, cell_h / height
            tag = next(letter)
            if j >= len(ranking) or labels is None:
                fig.text(x0 + w / 2, y0 + h / 2, "no further valid design" if labels is not None else "label grids unreadable",
                         ha="center", va="center", fontsize=8, color="0.5")
                continue
            i = ranking[j]
            grid = labels.shape[1]
            if i >= labels.shape[0] or not labels[i].any():
                # a compact copy (eco.analysis.compact) keeps the grids of the designs the figures showed
                # when it was made; an empty grid is one it left out
                fig.text(x0 + w / 2, y0 + h / 2, f"#{j + 1}: grid not in\nthe compact copy", ha="center", va="center",
                         fontsize=8, color="0.5")
                continue
            ax = fig.add_axes((x0, y0 + 0.17 * h, w, 0.72 * h), projection="3d")
            draw_design(ax, part_grid(labels[i], voxel or design_voxel_size(grid)))
            ax.set_rasterized(True)
            fig.text(x0 + 0.03 * w, y0 + 0.93 * h, f"{tag}", fontsize=9, fontweight="bold", va="center")
            fig.text(x0 + 0.16 * w, y0 + 0.93 * h, f"#{j + 1}  fitness {gen.fitness[i]:.3f}", fontsize=7, va="center")
            if gen.routing is not None:
                inset = fig.add_axes((x0 + 0.70 * w, y0 + 0.72 * h, 0.26 * w, 0.14 * h))
                k = gen.routing.shape[1]
                inset.bar(np.arange(k), gen.routing[i], color=ROUTING_COLOR, width=0.8)
                inset.set_ylim(0, 1)
                inset.set_xticks([])
                inset.set_yticks([])
                for spine in inset.spines.values():
                    spine.set_linewidth(0.4)
                    spine.set_color("0.5")
            if latents is not None and latents.shape[0] == labels.shape[0]:  # not a compact copy's mean latent
                z = latents[i]
                stride = max(1, z.shape[0] // 32)
                part = z[::stride]
                geno = fig.add_axes((x0 + 0.06 * w, y0 + 0.03 * h, 0.88 * w, 0.13 * h))
                geno.bar(np.arange(part.size), part, color=np.where(part >= 0, GENOTYPE_POSITIVE, GENOTYPE_NEGATIVE),
                         width=0.8)
                geno.axhline(0, color="0.6", lw=0.4)
                lim = max(1e-9, float(np.abs(part).max()))
                geno.set_ylim(-lim, lim)
                geno.set_axis_off()
            drawn += 1
    if drawn == 0:
        return f"top designs of {trial.name}: no valid design with readable label grids"
    stride_text = ""
    z0 = trial.latents(points[0]) if points else None
    if z0 is not None:
        stride = max(1, z0.shape[1] // 32)
        stride_text = f"every {stride}th latent element" if stride > 1 else "every latent element"
    fig.text(0.5, 1 - 0.22 / height, f"Top {top} designs of {trial.name} ({task_title(trial.task)}) at generations "
             f"{', '.join(map(str, points))}", ha="center", va="center", fontsize=11)
    legend = (f"{condition_text}. Bones coloured per bone, soft tissue translucent; inset: routing weights "
              f"(experts A, B, ...); below: genotype ({stride_text}; dark up = positive, light down = negative)")
    fig.text(0.5, 1 - 0.52 / height, "\n".join(textwrap.wrap(legend, int(width * 15))), ha="center", va="center",
             fontsize=7.5, color="0.3")
    files = save(fig, out, name)
    fields = trial.fitness_fields
    caption = (f"The {top} best valid designs (by {field_phrase(fields)}) of trial {trial.name} at generations "
               f"{', '.join(map(str, points))} (0, 1/3, 2/3 and the last of its {trial.length} generations); {condition_text}. "
               f"Insets: the design's routing weights; bars below: the genotype ({stride_text}). One trial: no CI.")
    return FigureResult(name, f"Top designs: {task_title(trial.task)} (paper: top-five designs figure)", files, caption)


def rollout_colors(trial: Trial, generation: int, rollout: dict[str, np.ndarray]) -> np.ndarray:
    """RGBA per rollout voxel: per compiled bone when the design's label grid is readable, else per bone label."""
    labels = rollout["labels"].astype(np.int32)
    owner = np.where(labels >= 2, labels - 2, -1)
    index = int(rollout["index"]) if "index" in rollout else None
    if index is not None and "voxel_coords" in rollout:
        grids = trial.labels(generation)
        if grids is not None and 0 <= index < grids.shape[0]:
            spec = compile_robot(grids[index], trial.voxel_size or design_voxel_size(grids.shape[1]))
            if spec and np.array_equal(spec.voxel_coords, rollout["voxel_coords"]):
                owner = spec.voxel_bone
    return part_colors(np.asarray(owner))


def write_rollout_gif(trial: Trial, out: Path, name: str, max_frames: int = 150) -> tuple[str, str] | str:
    """An animated GIF of the best design's recorded rollout of the trial's last generation that has one.

    Returns (file name, caption), or the reason none was written.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    candidates = [g for g in trial.rollout_generations() if g < trial.length or not trial.generations]
    rollout, generation = None, None
    for g in reversed(candidates):
        rollout = trial.rollout(g)
        if rollout is not None:
            generation = g
            break
    if rollout is None:
        return f"rollout GIF of {trial.name}: no readable rollouts/gen_*.npz"
    com = rollout["com"].astype(np.float64)
    offset = rollout["offset"].astype(np.float64)
    frames = offset.shape[0]
    step = max(1, math.ceil(frames / max_frames))
    chosen = list(range(0, frames, step))
    dt = float(rollout.get("frame_dt", 0.1)) * step
    colors = rollout_colors(trial, generation, rollout)
    order = np.argsort(colors[:, 3])  # translucent soft first, bones drawn over it
    radius = float(np.linalg.norm(offset[0], axis=1).max()) * 1.25 + 1e-3
    voxel = trial.voxel_size or 0.04
    fig = Figure(figsize=(4.2, 4.2), dpi=100)
    ax = fig.add_axes((0, 0, 1, 0.9), projection="3d")
    title = fig.text(0.5, 0.95, "", ha="center", va="center", fontsize=9)
    fig_pts = 4.2 * 72 * 0.62 * 1.35
    size = (fig_pts * voxel / (2 * radius)) ** 2

    def draw(f):
        ax.cla()
        ax.set_axis_off()
        c = com[f]
        x = c + offset[f]
        lo = c - radius
        ground = np.arange(math.floor(lo[0] / 0.1) * 0.1, c[0] + radius + 0.1, 0.1)
        for gx in ground:
            ax.plot([gx, gx], [c[1] - radius, c[1] + radius], [0, 0], color="0.8", lw=0.6)
        ground_y = np.arange(math.floor((c[1] - radius) / 0.1) * 0.1, c[1] + radius + 0.1, 0.1)
        for gy in ground_y:
            ax.plot([c[0] - radius, c[0] + radius], [gy, gy], [0, 0], color="0.8", lw=0.6)
        trail = com[: f + 1]
        ax.plot(trail[:, 0], trail[:, 1], np.zeros(len(trail)), color="#d62728", lw=1.2)
        ax.scatter(x[order, 0], x[order, 1], x[order, 2], c=colors[order], s=size, marker="s", depthshade=False,
                   linewidths=0)
        ax.set_xlim(c[0] - radius, c[0] + radius)
        ax.set_ylim(c[1] - radius, c[1] + radius)
        ax.set_zlim(0, 1.2 * radius)
        ax.set_box_aspect((1, 1, 0.6), zoom=1.35)
        ax.view_init(elev=20, azim=-60)
        moved = np.linalg.norm(com[f, :2] - com[0, :2])
        title.set_text(f"{trial.name}, generation {generation}\nt = {f * float(rollout.get('frame_dt', 0.1)):.1f} s, "
                       f"COM moved {moved:.2f} m")
        return []

    animation = FuncAnimation(fig, draw, frames=chosen, blit=False)
    out.mkdir(parents=True, exist_ok=True)
    file = f"{name}.gif"
    animation.save(out / file, writer=PillowWriter(fps=max(1, round(1.0 / dt))), dpi=100)
    index = int(rollout["index"]) if "index" in rollout else None
    caption = (f"The recorded rollout of the best design{'' if index is None else f' (design {index})'} of trial "
               f"{trial.name}, generation {generation} ({frames} frames, {len(chosen)} drawn, "
               f"{float(rollout.get('frame_dt', 0.1)):.2f} s apart); the camera follows the centre of mass, red: its path "
               f"on the ground (grid 0.1 m).")
    return file, caption
