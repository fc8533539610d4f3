"""Small inline SVG charts for the viewer's panel (routing weights, genotype bars, expert usage).

Plain strings: no plotting library. Each chart carries an ``id`` and its bars a ``class`` so that
a browser test can find them in the page's DOM.
"""

from __future__ import annotations

import html

import numpy as np

#: Expert colours: blue first (the paper's routing bars are blue).
EXPERT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                 "#bcbd22", "#17becf")


def expert_color(k: int) -> str:
    return EXPERT_COLORS[k % len(EXPERT_COLORS)]


def _svg(body: str, width: int, height: int, ident: str, title: str, attrs: str = "") -> str:
    return (f'<div id="{ident}" {attrs} style="font-size:11px;font-family:sans-serif">'
            f'<div style="margin:2px 0">{html.escape(title)}</div>'
            f'<svg width="100%" viewBox="0 0 {width} {height}" preserveAspectRatio="none" '
            f'style="background:#f7f7f7;border-radius:4px">{body}</svg></div>')


def routing_chart(weights: np.ndarray | None, ident: str = "eco-routing", title: str = "Expert routing weights") -> str:
    """Bars of one design's routing weights w_k (softmax gate), one per expert, labelled."""
    if weights is None:
        return f'<div id="{ident}" data-experts="0"><i>No routing weights in this run.</i></div>'
    w = np.asarray(weights, dtype=np.float64)
    k = len(w)
    width, height, pad = 240, 80, 14
    bar = (width - 2 * pad) / k
    body = []
    for i, v in enumerate(w):
        h = max(0.0, min(1.0, v if np.isfinite(v) else 0.0)) * (height - 2 * pad)
        x = pad + i * bar
        body.append(f'<rect class="eco-routing-bar" data-expert="{i}" data-weight="{v:.4f}" x="{x + bar * 0.15:.1f}" '
                    f'y="{height - pad - h:.1f}" width="{bar * 0.7:.1f}" height="{h:.1f}" fill="#1f77b4"/>')
        body.append(f'<text x="{x + bar / 2:.1f}" y="{height - 3}" font-size="9" text-anchor="middle">E{i}</text>')
        body.append(f'<text x="{x + bar / 2:.1f}" y="{max(height - pad - h - 2, 9):.1f}" font-size="8" '
                    f'text-anchor="middle">{v:.2f}</text>')
    return _svg("".join(body), width, height, ident, title, f'data-experts="{k}"')


def genotype_chart(latent: np.ndarray | None, every: int = 16, ident: str = "eco-genotype") -> str:
    """Bars of every ``every``-th latent element (as the paper's Fig. 3), up (positive) and down."""
    if latent is None:
        return f'<div id="{ident}" data-elements="0"><i>No latents in this run.</i></div>'
    z = np.asarray(latent, dtype=np.float64)[::every]
    n = len(z)
    width, height = 240, 60
    finite = np.abs(z[np.isfinite(z)])
    scale = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    bar = width / max(n, 1)
    mid = height / 2
    body = [f'<line x1="0" y1="{mid}" x2="{width}" y2="{mid}" stroke="#999" stroke-width="0.5"/>']
    for i, v in enumerate(z):
        h = abs(v) / scale * (mid - 2)
        y = mid - h if v >= 0 else mid
        color = "#555" if v >= 0 else "#aaa"
        body.append(f'<rect class="eco-genotype-bar" x="{i * bar + bar * 0.1:.1f}" y="{y:.1f}" width="{bar * 0.8:.1f}" '
                    f'height="{h:.1f}" fill="{color}"/>')
    title = f"Genotype: every {every}th of {len(latent)} latent elements (full height ±{scale:.3g})"
    return _svg("".join(body), width, height, ident, title, f'data-elements="{n}"')


def usage_chart(generations: list[int], usage: list[list[float]], ident: str = "eco-usage") -> str:
    """Per-expert usage (mean routing weight over the population) per generation, stacked bars (Fig. 5)."""
    rows = [(g, u) for g, u in zip(generations, usage) if u]
    if not rows:
        return f'<div id="{ident}" data-generations="0"><i>No expert usage recorded yet.</i></div>'
    k = max(len(u) for _, u in rows)
    width, height, pad = 240, 90, 12
    bar = (width - pad) / len(rows)
    body = []
    for n, (g, u) in enumerate(rows):
        y = height - pad
        total = sum(u) or 1.0
        for e, v in enumerate(u):
            h = v / total * (height - 2 * pad)
            y -= h
            body.append(f'<rect class="eco-usage-bar" data-generation="{g}" data-expert="{e}" x="{pad + n * bar + bar * 0.1:.1f}" '
                        f'y="{y:.1f}" width="{max(bar * 0.8, 0.5):.1f}" height="{h:.1f}" fill="{expert_color(e)}"/>')
    body.append(f'<text x="{pad}" y="{height - 2}" font-size="8">gen {rows[0][0]}</text>')
    body.append(f'<text x="{width - 2}" y="{height - 2}" font-size="8" text-anchor="end">gen {rows[-1][0]}</text>')
    legend = " ".join(f'<span style="color:{expert_color(e)}">&#9632;</span>E{e}' for e in range(k))
    return _svg("".join(body), width, height, ident, "Expert usage per generation", f'data-generations="{len(rows)}"') + \
        f'<div style="font-size:10px">{legend}</div>'
