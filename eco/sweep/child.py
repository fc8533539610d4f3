"""``python -m eco.sweep.child [--module M] ARGS``: ``python -m eco.run ARGS`` (or ``-m M``) that dies with the process that started it.

On Linux the trial asks the kernel for SIGTERM when its parent (a thread of the sweep's pool, or
a Ray worker) goes away (``prctl(PR_SET_PDEATHSIG)``, kept across ``exec``), so that a sweep
killed outright leaves no trial running on to race a rerun. Then it becomes ``python -m eco.run``
(same pid, same interpreter). Elsewhere it only execs.
"""

from __future__ import annotations

import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def main() -> None:
    parent = int(os.environ.pop("ECO_SWEEP_PARENT", "0") or 0)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        except (OSError, AttributeError):
            pass
        if parent and os.getppid() != parent:  # the parent died before the request took effect
            sys.exit("eco.sweep.child: the sweep that started this trial is gone")
    args = sys.argv[1:]
    module = "eco.run"
    if args[:1] == ["--module"]:  # a pretraining sweep: python -m eco.run.pretrain
        module, args = args[1], args[2:]
    os.execv(sys.executable, [sys.executable, "-m", module, *args])


if __name__ == "__main__":
    main()
