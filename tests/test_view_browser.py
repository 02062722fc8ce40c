"""The viewer page in a real browser: headless Chromium (Debian's package) loads a page of a real chain-world
search, a click on a node (the page's own ``#node=N`` link, which dispatches a click on that circle) fills the
side panel with that node's numbers, and a screenshot is taken.

Chromium is installed with apt-get when it is missing and this runs as root; elsewhere the test is skipped with
the reason in one line.
"""

from __future__ import annotations

import html
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from fakes.bandit import ChainPolicy, ChainValue, ChainWorld, chain_library, run_search
from vvlaps.search.config import get_preset
from vvlaps.search.record import build_record
from vvlaps.viewer.page import render_page

pytestmark = pytest.mark.slow  # a browser start (and maybe an apt-get install): seconds to minutes


def _install_chromium() -> str | None:
    """A path to chromium, installing Debian's package when possible; None with the reason printed otherwise."""
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found:
        return found
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        pytest.skip("no chromium, and apt-get cannot install it here (not root, or not Debian)")
    env = os.environ | {"DEBIAN_FRONTEND": "noninteractive"}
    install = ["apt-get", "install", "-y", "-q", "chromium"]
    if subprocess.run(install, capture_output=True, timeout=900, env=env).returncode != 0:  # stale package lists
        subprocess.run(["apt-get", "update", "-q"], capture_output=True, timeout=900, env=env)
        subprocess.run(install, capture_output=True, timeout=900, env=env)
    return shutil.which("chromium") or pytest.skip("apt-get could not install chromium (no package source?)")


def _chromium(exe: str, *args: str) -> subprocess.CompletedProcess:
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--hide-scrollbars"]
    return subprocess.run([exe, *flags, *args], capture_output=True, text=True, timeout=120)


def test_a_click_on_a_node_shows_its_numbers_in_a_real_browser(tmp_path):
    exe = _install_chromium()
    res = run_search(ChainWorld(), ChainPolicy(), chain_library(), get_preset("paper"), value_fn=ChainValue(), seed=1)
    rec = build_record(res, 0, get_preset("paper"))
    page = tmp_path / "tree.html"
    page.write_text(render_page(rec), encoding="utf-8")
    node = max(range(1, len(rec["nodes"])), key=lambda i: rec["nodes"][i]["visits"])  # not the root (shown on load)
    url = f"{page.as_uri()}#node={node}"

    dom = _chromium(exe, "--virtual-time-budget=3000", "--dump-dom", url)
    assert dom.returncode == 0, dom.stderr[-2000:]
    panel = re.search(r'<aside id="panel"[^>]*data-node="(\d+)"[^>]*>(.*?)</aside>', dom.stdout, re.S)
    assert panel, "the side panel is in the rendered DOM"
    shown, body = int(panel.group(1)), html.unescape(panel.group(2))
    assert shown == node, "the panel shows the clicked node"
    n = rec["nodes"][node]
    assert f"node {node}" in body and f"{n['prior']:.4f}" in body and f"{n['visits']:g}" in body
    assert re.search(rf'<circle id="node-{node}" class="[^"]*selected', dom.stdout), "the circle is marked"

    shot = tmp_path / "tree.png"
    snap = _chromium(exe, "--virtual-time-budget=3000", f"--screenshot={shot}", "--window-size=1400,900", url)
    assert snap.returncode == 0 and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000
    keep = os.environ.get("VVLAPS_SCREENSHOT_DIR")  # to look at the page: set it to a folder
    if keep:
        shutil.copy(shot, Path(keep) / "viewer_node_selected.png")
