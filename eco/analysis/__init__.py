"""Analysis: sweep run directories -> the paper's figures (PNG, SVG, GIF) and report.md with the statistics.

``python -m eco.analysis SWEEP_DIR... [--out REPORT_DIR]``. Reads run directories only (layout in
eco/run/rundir.py); imports neither eco.rl nor eco.evo (nor torch or warp): numpy, scipy,
matplotlib, PyYAML, eco.morph (demo metrics, compiling designs to draw them) and eco.run.rundir.

- ``load``: trials and conditions of a sweep, tolerant of damaged files and runs in progress;
- ``stats``: cumulative max, bootstrap CIs over trials, differences with permutation tests, PCA;
- ``figures``: fitness (paper's task-environments D-F), latent paths, routing, evo by demo, top designs;
- ``report``: all of it into a report folder; ``synthetic``: run directories with known answers.
"""

from eco.analysis.load import Condition, Sweep, Trial, load_sweeps
from eco.analysis.stats import BootstrapSettings

__all__ = ["BootstrapSettings", "Condition", "Sweep", "Trial", "load_sweeps", "write_report"]


def write_report(*args, **kwargs):
    """See :func:`eco.analysis.report.write_report` (imported lazily: matplotlib loads only when drawing)."""
    from eco.analysis.report import write_report as write

    return write(*args, **kwargs)
