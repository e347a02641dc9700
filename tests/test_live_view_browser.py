"""The live page in a real browser: headless Chromium (Debian's ``chromium``, driven by Playwright) watching
`graphslam sim thesis-1 --serve 127.0.0.1:PORT` from start to finish (all its 2000 steps: on a fast machine
half of them end before the page has seen every map change).

Playwright's own browser download is not used: the test launches the system
Chromium through ``executable_path`` (``$CHROMIUM`` or ``chromium`` on PATH;
``.ci/run`` installs it) and skips, with the reason, only where there is none.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = 5  # thesis-1
STEPS = 2000

#: every robot card's maps drawn into a canvas and hashed, so a test sees what the browser shows
MAP_DIGESTS = """() => [...document.querySelectorAll('section.run .robot')].map(card => {
  let digest = 0;
  for (const img of card.querySelectorAll('img.map')) {
    if (!img.complete || img.naturalWidth === 0) return null;
    const canvas = document.createElement('canvas');
    canvas.width = img.naturalWidth; canvas.height = img.naturalHeight;
    const context = canvas.getContext('2d');
    context.drawImage(img, 0, 0);
    const data = context.getImageData(0, 0, canvas.width, canvas.height).data;
    for (let i = 0; i < data.length; i += 4) digest = (digest * 31 + data[i] + 7 * data[i + 1] + 13 * data[i + 2]) >>> 0;
    digest = (digest * 31 + img.naturalWidth * 7919 + img.naturalHeight) >>> 0;
  }
  return digest;
})"""


def _chromium() -> str:
    path = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.skip("no Chromium: install Debian's chromium package (apt-get install chromium) or set $CHROMIUM")
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_until_served(url: str, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "graphslam sim ended before serving"
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except OSError:
            time.sleep(0.1)
    raise AssertionError(f"nothing served at {url} within {timeout} s")


def _decisions(page) -> int:
    return int(page.text_content("section.run .decisions-total").split()[0])


def test_the_live_page_shows_five_robots_maps_changing_decisions_growing_and_the_run_finishing(tmp_path):
    executable = _chromium()
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is in the test extra")
    port = _free_port()
    url = f"http://127.0.0.1:{port}/"
    command = [sys.executable, "-c", "from cli.app import app; app()", "sim", "thesis-1", "--set", f"steps={STEPS}",
               "--out", str(tmp_path / "out"), "--serve", f"127.0.0.1:{port}", "--no-progress"]
    with open(tmp_path / "sim.err", "w") as err:
        proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err)
    try:
        _wait_until_served(url, proc, 30)
        with sync_api.sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=executable, headless=True)
            page = browser.new_page(viewport={"width": 1700, "height": 1300})
            page.goto(url)
            # every robot's local and global map renders
            first = page.wait_for_function(
                f"() => {{ const d = ({MAP_DIGESTS})(); return d.length === {ROBOTS} && !d.includes(null) && d; }}",
                timeout=30_000,
            ).json_value()
            decisions = _decisions(page)
            assert page.text_content("#status") == "running"
            # ... and changes while the run goes on: each robot's, seen at any poll while the page still says
            # "running" in its status and its progress line (a map reloading reads null); polling stops early
            # if the run finishes first
            changed = page.wait_for_function(
                f"() => {{ const first = {json.dumps(first)}; window.changed = window.changed || new Set();"
                " const running = document.getElementById('status').textContent === 'running'"
                " && document.querySelector('section.run .run-progress').textContent.includes('running');"
                f" if (running) ({MAP_DIGESTS})().forEach((d, i) => {{ if (d !== null && d !== first[i]) window.changed.add(i); }});"
                f" return (window.changed.size === {ROBOTS} || !running) && {{ count: window.changed.size }}; }}",
                timeout=30_000,
            ).json_value()["count"]
            assert changed == ROBOTS, f"only {changed} of {ROBOTS} robots' maps changed while the run went on"
            page.wait_for_function(f"() => parseInt(document.querySelector('section.run .decisions-total').textContent) > {decisions}",
                                   timeout=30_000)
            assert page.locator("section.run table.decisions tbody tr").count() >= 1
            assert "RMSD" in page.text_content("section.run table.decisions thead")
            # the page shows the run finishing
            page.wait_for_function("() => document.getElementById('status').textContent === 'finished'", timeout=60_000)
            assert page.text_content("section.run .run-progress").startswith(f"finished: step {STEPS} of {STEPS}")
            assert page.text_content("#progress") == f"{STEPS} of {STEPS} steps"
            rows = page.locator("section.run table.decisions tbody tr").count()
            assert rows == min(30, _decisions(page)) and _decisions(page) > decisions
            screenshot = tmp_path / "live-view.png"
            page.screenshot(path=str(screenshot), full_page=True)
            browser.close()
        assert screenshot.stat().st_size > 50_000
        assert proc.wait(timeout=60) == 0, (tmp_path / "sim.err").read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (tmp_path / "out" / "thesis-1" / "seed-1" / "measures.json").is_file()
