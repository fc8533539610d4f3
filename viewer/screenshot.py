"""Screenshot of the viewer page in headless Chromium (for the README and test artifacts).

    eco view RUN_DIR --screenshot OUT.png [--width 1400 --height 860 --settle 6]

Serves RUN_DIR on a free loopback port in this process, loads the page, waits for the population
and the routing chart, lets the software renderer settle, and writes a palette PNG.
"""

from __future__ import annotations

import time
from pathlib import Path

READY = ("(() => { const e = document.querySelector('#eco-population'); "
         "return e && e.dataset.designs !== '0' && document.querySelectorAll('.eco-routing-bar').length > 0; })()")


def screenshot(run_dir: str, out: str | Path, width: int = 1400, height: int = 860, settle: float = 6.0,
               colors: int = 256) -> Path:
    from PIL import Image

    from eco.viewer.app import serve
    from eco.viewer.browser import Chromium

    server, viewer = serve(run_dir, "127.0.0.1", 0, poll_seconds=1.0)
    try:
        with Chromium(width, height, timeout=60) as browser:
            browser.open(f"http://127.0.0.1:{server.get_port()}/")
            browser.wait_for(READY, 120)
            time.sleep(settle)
            browser.evaluate("document.querySelectorAll('.mantine-Notification-root').forEach(n => n.remove()); 1")
            time.sleep(0.5)
            out = Path(out)
            raw = browser.screenshot(out.with_suffix(".raw.png"))
    finally:
        viewer.close()
        server.stop()
    image = Image.open(raw).convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    image.save(out, optimize=True)
    raw.unlink()
    return out

