"""``eco view RUN_DIR [--port 8080] [--host 127.0.0.1]``: serve the viewer page of a run directory;
``eco view RUN_DIR --screenshot OUT.png``: write a PNG of that page (headless Chromium) instead."""

from __future__ import annotations

import argparse  # noqa: F401 (argparse.SUPPRESS)
import signal
import sys
import threading

from eco.viewer.rundata import RunDirectoryError

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("view", (
        "Serve a web page (viser) showing a run directory: populations with routing and genotype bars, "
        "the best rollout of each generation, curves across generations; follows a run being written. "
        "Damaged files are named in the page's notes; the rest is shown."))
    parser.add_argument("run_dir", help="run directory written by eco run")
    parser.add_argument("--port", type=int, default=8080, help="port (0: any free port; the URL is printed)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default loopback only; the page has no authentication)")
    parser.add_argument("--generation", type=int, default=None, help="generation shown first (None: the last)")
    parser.add_argument("--poll", type=float, default=1.0, help="seconds between checks of the run directory (live mode)")
    parser.add_argument("--max-designs", type=int, default=256, help="most designs drawn per generation")
    parser.add_argument("--screenshot", metavar="OUT.png", default=None,
                        help="write a PNG of the page (headless Chromium, eco.viewer.screenshot) and exit instead of serving")
    parser.add_argument("--width", type=int, default=1400, help="--screenshot: page width [px]")
    parser.add_argument("--height", type=int, default=860, help="--screenshot: page height [px]")
    parser.add_argument("--settle", type=float, default=6.0, help="--screenshot: seconds to let the page render")
    parser.add_argument("--exit-after", type=float, default=None, help=argparse.SUPPRESS)  # tests: stop by itself
    args = parser.parse_args(argv)
    if args.screenshot:
        from eco.viewer.screenshot import screenshot

        try:
            path = screenshot(args.run_dir, args.screenshot, args.width, args.height, args.settle)
        except (RunDirectoryError, OSError, RuntimeError) as err:
            return cli.fail("view", err)
        print(f"wrote {path} ({path.stat().st_size // 1024} KB)")
        return 0
    if args.host not in LOOPBACK:
        print(f"eco view: note: binding to {args.host}: the page needs the token in the URL printed below; anyone "
              "with that URL who can reach this address can see the run (the connection is not encrypted). The "
              "default --host 127.0.0.1 (and an SSH tunnel) is safer.", file=sys.stderr, flush=True)
    try:
        from eco.viewer.app import serve

        server, viewer = serve(args.run_dir, args.host, args.port, poll_seconds=args.poll,
                               generation=args.generation, max_designs=args.max_designs)
    except (RunDirectoryError, OSError) as err:
        return cli.fail("view", err)
    host = server.get_host()
    shown = f"[{host}]" if ":" in host else host
    query = f"?token={viewer.token}" if getattr(viewer, "token", None) else ""
    print(f"eco view: serving {viewer.view.path} at http://{shown}:{server.get_port()}/{query} (Ctrl-C to stop)", flush=True)
    for note in viewer.view.notes():
        print(f"eco view: note: {note}", flush=True)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        done.wait(args.exit_after)
    except KeyboardInterrupt:
        pass
    viewer.close()
    server.stop()
    return 0
