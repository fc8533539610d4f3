"""The web viewer: ``python -m eco.view RUN_DIR [--port 8080] [--host 127.0.0.1]`` (see ``eco.viewer.app``)."""

from __future__ import annotations

import sys

from eco.viewer.view_cli import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
