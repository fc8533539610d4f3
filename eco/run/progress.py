"""Warp kept quiet for ``eco run`` and ``eco pretrain``, so that its module-load lines do not drown
their progress display (``eco.progress.Progress``, shared with the VAE trainer)."""

from __future__ import annotations


def quiet_warp() -> None:
    """Keep Warp to warnings: it logs a line per kernel module it loads, which drowns the progress."""
    import warp

    warp.config.quiet = True
    warp.config.log_level = warp.LOG_WARNING
