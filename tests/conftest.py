"""Suite-wide pytest hooks: ``cuda``-marked tests are skipped where no CUDA GPU is available; the
fault-injection recorder (``tests/faults.py``): the ``faults`` fixture, the ``fault`` marker and
``--fault-report PATH``, which writes what the fault tests tried and handled as JSON."""

import pytest

import faults as fault_recorder


def pytest_addoption(parser):
    parser.addoption("--fault-report", metavar="PATH", default=None,
                     help="write what the fault-injection tests tried and handled (per row of tests/faults.py ROWS) "
                          "as JSON to PATH; scripts/fault_table.py renders docs/reliability.md's table from it")


def pytest_collection_modifyitems(config, items):
    """Skip the tests marked ``@pytest.mark.cuda`` when ``torch.cuda.is_available()`` is false."""
    for item in items:
        marker = item.get_closest_marker("fault")
        if marker is not None and marker.args[0] not in fault_recorder.ROWS:
            raise pytest.UsageError(f"{item.nodeid}: fault row {marker.args[0]!r} is not in tests/faults.py ROWS")
    marked = [item for item in items if item.get_closest_marker("cuda") is not None]
    if not marked:
        return
    import torch

    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs a CUDA GPU (scripts/gpu/check.sh runs these on a GPU machine)")
    for item in marked:
        item.add_marker(skip)


@pytest.fixture
def faults(request):
    """The cases this test tries (``with faults.case(ROW, label): ...``); fails the test at its end
    if any case was not handled."""
    cases = fault_recorder.Cases(request.node.nodeid)
    yield cases
    cases.finish()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    marker = item.get_closest_marker("fault")
    if marker is None or call.when != "call":
        return
    report = outcome.get_result()
    if report.skipped:
        return
    failure = "" if report.passed else (report.longreprtext.strip().splitlines() or ["failed"])[-1]
    fault_recorder.RECORDER.add(marker.args[0], item.nodeid, report.passed, failure)


def pytest_sessionfinish(session, exitstatus):
    path = session.config.getoption("--fault-report")
    if not path:
        return
    import json
    from pathlib import Path

    meta = _session_facts(session, int(exitstatus))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(fault_recorder.RECORDER.summary(meta), indent=1) + "\n")


def _session_facts(session, exitstatus: int) -> dict:
    """When, at which commit, on which machine and by which command the report was made."""
    import os
    import platform
    import subprocess
    import time

    root = str(session.config.rootpath)

    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=30).stdout
        except (OSError, subprocess.SubprocessError):
            return ""

    try:
        import torch

        torch_version = torch.__version__
    except ImportError:
        torch_version = None
    model, virtual = "", False
    try:
        with open("/proc/cpuinfo") as f:
            info = f.read().splitlines()
        model = next((line.split(":", 1)[1].strip() for line in info if line.startswith("model name")), "")
        virtual = any(line.startswith("flags") and " hypervisor" in line for line in info)
    except OSError:
        pass
    args = session.config.invocation_params.args
    return {
        "date": time.strftime("%Y-%m-%d %H:%M %Z"),
        "commit": git("rev-parse", "--short=12", "HEAD").strip(),
        "modified": [line[3:] for line in git("status", "--porcelain", "--untracked-files=no").splitlines()],
        "python": platform.python_version(),
        "torch": torch_version,
        "machine": f"{'a virtual machine of ' if virtual else ''}{os.cpu_count()} CPU cores{f' ({model})' if model else ''}, "
                   f"{platform.system()} {platform.machine()}",
        "command": "python -m pytest " + " ".join(str(a) for a in args),
        "exit_status": exitstatus,
        "tests_failed": session.testsfailed,
    }
