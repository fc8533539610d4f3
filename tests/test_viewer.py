"""The web viewer in real headless Chromium: ``python -m eco.view`` on synthetic run directories.

The server runs as a subprocess on a free loopback port; Chromium (Debian's package: ``.ci/run``
installs it with ``.ci/setup-browser``; the tests never install anything) loads the page and the
test reads the page's DOM over the DevTools protocol. The screenshot is written to the test's
``tmp_path`` (pytest keeps the last three runs' folders under its base temporary directory).
Without chromium the browser tests are skipped, unless ``ECO_REQUIRE_CHROMIUM`` is set (CI sets
it, so that there a missing browser fails instead).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from eco.run.rundir import RunDirectory
from eco.viewer.browser import BrowserError, Chromium, find_chromium
from eco.viewer.demo_run import write_demo_run

ROOT = Path(__file__).resolve().parents[1]

POPULATION = "(() => { const e = document.querySelector('#eco-population'); return e ? Object.assign({}, e.dataset) : null; })()"


@pytest.fixture(scope="session")
def chromium() -> str:
    """Debian's chromium, found on this machine (never installed by a test)."""
    found = find_chromium()
    if found:
        return found
    hint = "install it first, as root: bash .ci/setup-browser (apt-get install -y chromium)"
    if os.environ.get("ECO_REQUIRE_CHROMIUM"):
        pytest.fail(f"chromium is not installed and ECO_REQUIRE_CHROMIUM is set: {hint}")
    pytest.skip(f"chromium is not installed: {hint}")


class Server:
    """``python -m eco.view`` as a subprocess; stops by itself (--exit-after) and on close."""

    def __init__(self, run_dir: Path, *args: str, timeout: float = 60.0):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "eco.view", str(run_dir), "--port", "0", "--poll", "0.3", "--exit-after", "240", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        self.lines: list[str] = []
        deadline = time.monotonic() + timeout
        while True:
            line = self.proc.stdout.readline()
            if not line:
                raise AssertionError(f"eco.view exited: {self.proc.wait(10)} {self.proc.stderr.read()}")
            self.lines.append(line)
            m = re.search(r"serving .* at (http://\S+/)", line)
            if m:
                self.url = m.group(1)
                self.port = int(self.url.rsplit(":", 1)[1].strip("/"))
                break
            if time.monotonic() > deadline:
                self.close()
                raise AssertionError("eco.view did not print its URL")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


def _listening(port: int) -> list[str]:
    """Local addresses of the sockets listening on ``port`` (from /proc/net/tcp{,6})."""
    out = []
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(name).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            address, hexport = local.split(":")
            if state == "0A" and int(hexport, 16) == port:
                out.append(address)
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("viewer") / "run"
    write_demo_run(path, grid=16, generations=3, population=10, experts=4, latent_dim=64)
    return path


def scene_drawn(image: np.ndarray) -> bool:
    """Whether the 3D view (left of the panel) of a screenshot shows a drawn scene, not a blank one."""
    scene = image[:, : int(image.shape[1] * 0.6)]
    return bool(scene.std() > 10 and len(np.unique(scene.reshape(-1, 3).astype(np.uint8), axis=0)) > 50)


@pytest.mark.slow
def test_page_shows_population_routing_and_curves(chromium, run_dir, tmp_path):
    server = Server(run_dir)
    try:
        addresses = _listening(server.port)
        assert addresses and all(a == "0100007F" for a in addresses), f"not loopback only: {addresses}"
        assert server.url.startswith("http://127.0.0.1:")
        with Chromium(1280, 820, executable=chromium, timeout=60) as browser:
            browser.open(server.url)
            data = browser.wait_for(f"(() => {{ const d = {POPULATION}; return d && d.designs !== '0' ? d : null; }})()", 90)
            assert data["designs"] == "10" and data["generation"] == "2"
            valid = int(data["valid"])
            assert 0 < valid <= 10
            # one routing bar per expert, with the weights of the selected design
            bars = browser.wait_for("document.querySelectorAll('#eco-routing .eco-routing-bar').length", 30)
            assert bars == 4
            weights = browser.evaluate("[...document.querySelectorAll('#eco-routing .eco-routing-bar')].map(b => +b.dataset.weight)")
            assert sum(weights) == pytest.approx(1.0, abs=1e-3)
            assert browser.evaluate("document.querySelectorAll('#eco-genotype .eco-genotype-bar').length") == 64 // 16
            assert browser.evaluate("document.querySelectorAll('#eco-usage .eco-usage-bar').length") == 3 * 4
            assert browser.evaluate("document.querySelector('#eco-rollout').dataset.frames") == "24"
            assert int(browser.evaluate("document.querySelector('#eco-rollout').dataset.meshes")) >= 2
            assert browser.evaluate("[...document.querySelectorAll('button')].some(b => b.innerText.includes('Download USD'))")
            assert browser.evaluate("document.querySelector('#eco-status').dataset.status") == "finished"
            text = browser.evaluate("document.body.innerText")
            assert "Fitness" in text and "Effective limb count" in text and "10 designs" in text
            assert browser.evaluate("document.querySelectorAll('canvas').length") >= 1
            # the software renderer draws (and fades in) the meshes: screenshots until the 3D view
            # shows them, for at most 120 s
            from PIL import Image

            deadline = time.monotonic() + 120
            while True:
                browser.evaluate("document.querySelectorAll('.mantine-Notification-root').forEach(n => n.remove()); 1")
                shot = browser.screenshot(tmp_path / "viewer.png")
                image = np.asarray(Image.open(shot).convert("RGB"), dtype=np.float64)
                if scene_drawn(image) or time.monotonic() > deadline:
                    break
                time.sleep(0.5)
        assert image.shape[:2] == (820, 1280)
        assert scene_drawn(image), f"the 3D view is blank after 120 s (screenshot: {shot})"
    finally:
        server.close()
    assert server.proc.returncode == 0, server.proc.stderr.read()


@pytest.mark.slow
def test_live_mode_follows_a_run_being_written(chromium, run_dir, tmp_path):
    live = tmp_path / "live"
    (live / "generations").mkdir(parents=True)
    (live / "rollouts").mkdir()
    shutil.copy(run_dir / "config.yaml", live / "config.yaml")
    shutil.copy(run_dir / "run.json", live / "run.json")
    RunDirectory(live).write_status(status="running")  # as the run's writer does (run.json carries a digest)
    history = (run_dir / "history.jsonl").read_text().splitlines()
    shutil.copy(run_dir / "generations" / "gen_00000.npz", live / "generations")
    (live / "history.jsonl").write_text(history[0] + "\n" + history[1][:20])  # a half-written line
    server = Server(live)
    try:
        with Chromium(1024, 700, executable=chromium, timeout=60) as browser:
            browser.open(server.url)
            data = browser.wait_for(f"(() => {{ const d = {POPULATION}; return d && d.designs !== '0' ? d : null; }})()", 90)
            assert data["generation"] == "0"
            assert browser.evaluate("document.querySelector('#eco-status').dataset.status") == "running"
            assert "Run in progress" in browser.evaluate("document.querySelector('#eco-status').innerText")
            assert "No recorded rollout" in browser.evaluate("document.querySelector('#eco-rollout').innerText")
            # the run writes generation 1 (arrays, rollout, history line): the page follows
            shutil.copy(run_dir / "rollouts" / "gen_00001.npz", live / "rollouts")
            shutil.copy(run_dir / "generations" / "gen_00001.npz", live / "generations")
            (live / "history.jsonl").write_text(history[0] + "\n" + history[1] + "\n")
            browser.wait_for(f"{POPULATION}.generation === '1'", 60)
            browser.wait_for("document.querySelector('#eco-rollout').dataset.frames === '24'", 30)
            # a broken generation file: a note in the page, no crash
            (live / "generations" / "gen_00002.npz").write_bytes(b"not an npz file")
            browser.wait_for("document.querySelector('#eco-status').innerText.includes('cannot be read')", 60)
            RunDirectory(live).write_status(status="finished")
            browser.wait_for("document.querySelector('#eco-status').dataset.status === 'finished'", 30)
    finally:
        server.close()
    assert server.proc.returncode == 0


@pytest.mark.slow
def test_empty_run_directory_gets_a_note(chromium, tmp_path):
    run = tmp_path / "new"
    run.mkdir()
    (run / "config.yaml").write_text("grid: 32\ngenerations: 5\n")
    server = Server(run)
    try:
        with Chromium(800, 600, executable=chromium, timeout=60) as browser:
            browser.open(server.url)
            browser.wait_for("document.querySelector('#eco-status') && "
                             "document.querySelector('#eco-status').innerText.includes('No generation')", 90)
    finally:
        server.close()
    assert server.proc.returncode == 0


def test_non_run_directory_is_refused(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "eco.view", str(tmp_path), "--port", "0"],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2
    assert "not a run directory" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "eco.view", str(tmp_path / "missing"), "--port", "0"],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2 and "not a directory" in proc.stderr


def test_other_host_warns_about_authentication(tmp_path):
    # the warning comes before anything else; a non-run directory then ends the command at once
    proc = subprocess.run([sys.executable, "-m", "eco.view", str(tmp_path), "--host", "0.0.0.0", "--port", "0"],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert "needs the token" in proc.stderr and proc.returncode == 2


def test_browser_helper_reports_timeouts(chromium):
    with Chromium(400, 300, executable=chromium, timeout=20) as browser:
        browser.open("about:blank")
        with pytest.raises(BrowserError):
            browser.wait_for("false", timeout=0.5)
