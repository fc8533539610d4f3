"""USD export of evolved designs: ``python -m eco.export RUN_DIR --generation N --rank R --out FILE.usd [--animate]``.

``design_to_usd(spec, path, rollout=None)`` writes a ``RobotSpec`` as a USD stage (see
``eco.viewer.usd``). pxr is imported only when a stage is written.
"""

from __future__ import annotations

import sys

from eco.viewer.export_cli import export_design, main
from eco.viewer.usd import check_compliance, design_to_usd

__all__ = ["check_compliance", "design_to_usd", "export_design", "main"]

if __name__ == "__main__":
    sys.exit(main())
