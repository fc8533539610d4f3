"""Publish the reduced-scale reproduction's evidence from a sweep directory, in one command:

    python scripts/publish_reproduction.py runs/repro-16        (and runs/repro-16-demo: claims 6-6d)

1. ``eco analysis compact SWEEP --out docs/reproduction/NAME --finished-only``, NAME the
   sweep directory's name (the compact copy: finished trials only, merged into what is committed);
2. ``eco analysis claims docs/reproduction --update docs/reproduction.md`` (the claims block);
3. ``python -m eco.analysis docs/reproduction --out runs/report --no-gif`` (every figure, report.md,
   claims.md), then every PNG copied to ``docs/reproduction/figures/`` as a 128-colour palette image
   (about a third of the size; the README's results section shows them) with report.md and claims.md.

Then commit docs/reproduction/ and docs/reproduction.md. The figures regenerate from the committed
copy alone with step 3 (``runs/report`` holds the full-colour PNG and SVG originals).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EVIDENCE = ROOT / "docs" / "reproduction"
FIGURES = EVIDENCE / "figures"


def _run(*args: str) -> None:
    print("+", " ".join(args), flush=True)
    subprocess.run([sys.executable, *args], check=True, cwd=ROOT)


def palette_png(source: Path, target: Path, colours: int = 128) -> None:
    """``source`` re-encoded as a ``colours``-colour palette PNG at ``target`` (no dithering: flat
    plot colours stay flat)."""
    from PIL import Image

    with Image.open(source) as image:
        image.convert("RGB").quantize(colors=colours, method=Image.Quantize.MEDIANCUT,
                                      dither=Image.Dither.NONE).save(target, optimize=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", nargs="?", help="the sweep directory (omit to only redo steps 2-3 from the committed copy)")
    parser.add_argument("--report", default=str(ROOT / "runs" / "report"), help="where step 3 writes the originals")
    args = parser.parse_args(argv)
    if args.sweep:
        if not Path(args.sweep).is_dir():
            print(f"publish_reproduction: error: {args.sweep} is not a directory; give the sweep's --out folder",
                  file=sys.stderr)
            return 2
        copy = EVIDENCE / Path(args.sweep).resolve().name
        _run("-m", "eco.analysis", "compact", args.sweep, "--out", str(copy), "--finished-only")
    _run("-m", "eco.analysis", "claims", "docs/reproduction", "--update", "docs/reproduction.md")
    report = Path(args.report)
    if report.exists():
        shutil.rmtree(report)
    _run("-m", "eco.analysis", "docs/reproduction", "--out", str(report), "--no-gif")
    if FIGURES.exists():
        shutil.rmtree(FIGURES)
    FIGURES.mkdir(parents=True)
    for png in sorted(report.glob("*.png")):
        palette_png(png, FIGURES / png.name)
    for name in ("report.md", "claims.md"):
        if (report / name).is_file():
            shutil.copy2(report / name, FIGURES / name)
    size = sum(f.stat().st_size for f in FIGURES.iterdir())
    print(f"publish_reproduction: {len(list(FIGURES.glob('*.png')))} figures into {FIGURES} ({size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
