"""Progress display of ``eco run`` and ``eco pretrain``: ``eco.progress.Progress`` (shared with the
VAE trainer), and Warp kept quiet so that its module-load lines do not drown it."""

from __future__ import annotations

from eco.progress import Progress  # noqa: F401


def quiet_warp() -> None:
    """Keep Warp to warnings: it logs a line per kernel module it loads, which drowns the progress."""
    import warp

    warp.config.quiet = True
    warp.config.log_level = warp.LOG_WARNING
