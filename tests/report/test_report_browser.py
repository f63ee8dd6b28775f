"""The report in a real browser: report.html opened in headless Chromium (Debian's chromium, driven by
Playwright through its executable_path): no console or page errors, nothing fetched but file: and data:
URLs, every image decoded, and screenshots saved (into $BIOTRACK_SCREENSHOTS when set, to look at)."""

import os
import shutil
from pathlib import Path

import pytest

from biotrack.report import SECTIONS, ReportConfig, reproduce
from conftest import require

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def _chromium():
    path = os.environ.get("BIOTRACK_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if path:
        return path
    if os.environ.get("CI"):
        pytest.fail("no chromium on this machine: .ci/run installs it (apt-get install -y chromium)")
    pytest.skip("no chromium (apt-get install chromium, or set BIOTRACK_CHROMIUM)")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    keep = {"table-4.1", "claim-5"}  # the line figures and the ellipse's, with and without the UKF
    out = tmp_path_factory.mktemp("report")
    made = reproduce(out, ReportConfig(runs=2, seed=0), [s for s in SECTIONS if s.key in keep])
    assert made.ok, made.problems
    return made


def test_the_report_opens_in_chromium_without_errors_and_shows_every_figure(report, tmp_path):
    playwright = require("playwright.sync_api")
    executable = _chromium()
    shots = Path(os.environ.get("BIOTRACK_SCREENSHOTS") or tmp_path)
    shots.mkdir(parents=True, exist_ok=True)
    problems, requests = [], []
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS, headless=True, timeout=60_000)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type in ("error", "warning") else None)
            page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            page.on("request", lambda r: requests.append(r.url))
            page.goto((report.out / "report.html").as_uri(), wait_until="load", timeout=60_000)
            images = page.evaluate("Array.from(document.images).map(i => ({alt: i.alt.slice(0, 40), complete: i.complete,"
                                   " width: i.naturalWidth, height: i.naturalHeight, shown: i.getBoundingClientRect().width}))")
            page.screenshot(path=shots / "report-top.png")
            page.locator("#fig-4\\.13").scroll_into_view_if_needed()
            page.screenshot(path=shots / "report-fig-4.13.png")
            overflow = page.evaluate("document.documentElement.scrollWidth - document.documentElement.clientWidth")
        finally:
            browser.close()
    assert problems == []
    assert requests and all(url.startswith(("file:", "data:")) for url in requests), [u[:80] for u in requests]
    assert len(images) == len(report.figure_files) == 7
    for image in images:
        assert image["complete"] and image["width"] > 500 and image["height"] > 300 and image["shown"] > 300, image
    assert overflow <= 0  # nothing wider than the window: wide tables scroll in their own box
    assert (shots / "report-top.png").stat().st_size > 20_000
