"""Where trials run: a local pool of worker threads (one subprocess each), or Ray Core tasks.

Both run ``eco.sweep.trials.run_trial_process`` per trial and report its exit status; the driver
(``eco.sweep.__main__``) decides what each trial runs and watches the trial directories.
"""

from __future__ import annotations

import concurrent.futures
import os
import queue
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable

from eco.sweep.spec import Resources, SweepError
from eco.sweep.trials import run_trial_process

RAY_INSTALL = "pip install 'eco[ray]' (or: pip install 'ray>=2.9')"


def visible_gpus() -> list[str]:
    """The GPUs this process may use, as CUDA_VISIBLE_DEVICES spells them (its own list when set)."""
    listed = os.environ.get("CUDA_VISIBLE_DEVICES")
    if listed is not None:
        return [d.strip() for d in listed.split(",") if d.strip() and d.strip() != "-1"]
    try:
        import torch

        return [str(i) for i in range(torch.cuda.device_count())]
    except Exception:  # noqa: BLE001 (no torch, no driver: no GPU)
        return []


def default_workers(resources: Resources, gpus: list[str] | None) -> int:
    """Trials at once on this machine: one per GPU on cuda, else the cores over each trial's CPU threads."""
    if gpus is not None:
        return max(1, len(gpus))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, int(cores // max(1.0, resources.num_cpus or 1.0)))


class LocalExecutor:
    """``workers`` trials at once, each a subprocess watched by one thread of a pool.

    With ``gpus`` each trial gets one of them as its CUDA_VISIBLE_DEVICES (round robin when there
    are more workers than GPUs), held for the trial's whole run.
    """

    name = "local"

    def __init__(self, workers: int, gpus: list[str] | None = None):
        self.workers = workers
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="eco-sweep")
        self._gpus: queue.Queue[str] | None = None
        if gpus:
            self._gpus = queue.Queue()
            for i in range(workers):
                self._gpus.put(gpus[i % len(gpus)])

    def describe(self) -> str:
        gpus = f", GPUs {sorted(set(self._gpus.queue))}" if self._gpus is not None else ""
        return f"local pool of {self.workers} worker(s){gpus}"

    def _run(self, argv: list[str], cwd: str, log: str, attempt: str) -> int:
        if self._gpus is None:
            return run_trial_process(argv, cwd, log, attempt)
        gpu = self._gpus.get()
        try:
            return run_trial_process(argv, cwd, log, attempt, env={"CUDA_VISIBLE_DEVICES": gpu})
        finally:
            self._gpus.put(gpu)

    def submit(self, argv: list[str], cwd: str, log: str, attempt: str) -> concurrent.futures.Future:
        return self._pool.submit(self._run, argv, cwd, log, attempt)

    def wait(self, handles: list[Any], timeout: float) -> list[tuple[Any, int | None, str | None]]:
        """The handles done within ``timeout`` s, each with (exit status, None) or (None, error)."""
        done, _ = concurrent.futures.wait(handles, timeout=timeout, return_when=concurrent.futures.FIRST_COMPLETED)
        out = []
        for handle in done:
            err = handle.exception()
            out.append((handle, None, f"{type(err).__name__}: {err}") if err else (handle, handle.result(), None))
        return out

    def shutdown(self, kill: Callable[[], None] | None = None) -> None:
        if kill is not None:
            kill()
        self._pool.shutdown(wait=True, cancel_futures=True)


def import_ray():
    """Ray, imported on demand (an optional extra); a SweepError that says how to install it."""
    try:
        import ray
    except ImportError:
        raise SweepError(f"--ray needs Ray, which is not installed: {RAY_INSTALL}") from None
    return ray


def _check_reachable(address: str) -> None:
    """Refuse a cluster address where nothing listens (``ray.init`` would wait on it for minutes, deaf to SIGTERM)."""
    import socket

    given = address
    if address == "local":
        return
    if address == "auto":  # what ray.init(address="auto") connects to: $RAY_ADDRESS, else the latest local head's
        recorded = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"
        address = os.environ.get("RAY_ADDRESS") or (recorded.read_text().split()[0] if recorded.is_file() and recorded.read_text().split() else "")
        if not address or address == "auto":
            return  # no cluster recorded: ray.init says so at once
    client = address.startswith("ray://")
    hostport = address[len("ray://"):] if client else address
    host, _, port = hostport.rpartition(":") if ":" in hostport else (hostport, "", "")
    try:
        port_number = int(port) if port else (10001 if client else 6379)
    except ValueError:
        raise SweepError(f"--ray {given}: not an address (HOST:PORT, ray://HOST:PORT or auto)") from None
    try:
        socket.create_connection((host or "127.0.0.1", port_number), timeout=10).close()
    except OSError as err:
        raise SweepError(f"--ray {given}: nothing answers at {host}:{port_number} ({err.strerror or err}); "
                         "start the cluster (ray start --head) or check the address") from None


class RayExecutor:
    """Trials as Ray Core tasks (``num_cpus``/``num_gpus`` from the sweep's resources).

    ``address`` None starts a local cluster (``ray.init()``, ``num_cpus`` = ``workers`` trials'
    worth when given); otherwise it joins the cluster there (``ray.init(address=...)``; "auto"
    finds the local node's). Every node needs eco installed and the sweep directory at the same
    path (a shared file system); Ray gives each task its GPUs as CUDA_VISIBLE_DEVICES, which the
    trial's subprocess inherits.
    """

    name = "ray"

    def __init__(self, address: str | None, resources: Resources, workers: int | None = None, quiet: bool = True):
        ray = import_ray()
        self.ray = ray
        self.resources = resources
        import logging

        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": not quiet,
                                   "logging_level": logging.ERROR if quiet else logging.INFO}
        if address is None:
            if workers is not None:
                options["num_cpus"] = max(1, int(round(workers * (resources.num_cpus or 1.0))))
            self.where = "a local Ray cluster"
        else:
            _check_reachable(address)
            options["address"] = address
            self.where = f"the Ray cluster at {address}"
        # the driver's own directory on each worker's path, so that eco imports from a source checkout
        options["runtime_env"] = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in [os.getcwd(), os.environ.get("PYTHONPATH", "")] if p)}}
        try:
            ray.init(**options)
        except Exception as err:  # noqa: BLE001 (Ray raises many kinds: connection, version, resources)
            raise SweepError(f"--ray: could not start or join {self.where}: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}") from None
        self._task = ray.remote(num_cpus=resources.num_cpus, num_gpus=resources.num_gpus, max_retries=0)(run_trial_process)
        self._refs: dict[Any, Any] = {}

    def describe(self) -> str:
        total = self.ray.cluster_resources()
        return (f"{self.where} ({total.get('CPU', 0):g} CPUs, {total.get('GPU', 0):g} GPUs; each trial "
                f"{self.resources.num_cpus:g} CPU, {self.resources.num_gpus:g} GPU)")

    def submit(self, argv: list[str], cwd: str, log: str, attempt: str):
        return self._task.remote(argv, cwd, log, attempt)

    def wait(self, handles: list[Any], timeout: float) -> list[tuple[Any, int | None, str | None]]:
        if not handles:
            return []
        ready, _ = self.ray.wait(handles, num_returns=len(handles), timeout=timeout)
        out = []
        for ref in ready:
            try:
                out.append((ref, int(self.ray.get(ref)), None))
            except Exception as err:  # noqa: BLE001 (task or worker failure, node loss)
                out.append((ref, None, f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"))
        return out

    def shutdown(self, kill: Callable[[], None] | None = None, handles: list[Any] | None = None) -> None:
        for ref in handles or []:
            try:
                self.ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001
                pass
        try:
            self.ray.shutdown()
        except Exception:  # noqa: BLE001
            print("eco.sweep: ray.shutdown failed", file=sys.stderr)
