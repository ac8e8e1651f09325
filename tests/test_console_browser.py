"""The console in a real browser: Playwright driving Debian's Chromium
(installed by .ci/run). Locally without Chromium these tests skip with the
reason; under CI (CI set) a missing browser is a failure."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.console_fixture import Console, console

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARTIFACTS = Path(__file__).resolve().parent.parent / "artifacts"
LAUNCH_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

if CHROMIUM is None:
    if os.environ.get("CI"):
        raise RuntimeError("CI: Debian's chromium must be installed (.ci/run does it)")
    pytest.skip(
        "no Chromium here: apt install chromium to run the browser tests", allow_module_level=True
    )

from playwright.sync_api import Page, expect, sync_playwright  # noqa: E402


@pytest.fixture
def page_and_console(tmp_path: Path) -> Iterator[tuple[Page, Console]]:
    with console(tmp_path) as c, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=LAUNCH_ARGS)
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        page.goto(c.url)
        page.wait_for_function("window.__fes && window.__fes.telemetry > 3", timeout=30_000)
        try:
            yield page, c
        finally:
            browser.close()


def test_stand_step_ceiling_and_emergency_stop(page_and_console) -> None:  # type: ignore[no-untyped-def]
    page, _c = page_and_console
    page.get_by_role("button", name="Arm", exact=True).click()
    expect(page.locator("#action-error")).to_have_text("")
    expect(page.locator("#device")).to_have_text("ARMED")
    page.get_by_role("button", name="Stand / sit").click()
    expect(page.locator("#walker")).to_have_text("STANCE", timeout=10_000)
    # the charts move: new samples drawn, and the quadriceps' trace is up
    before = page.evaluate("window.__fes.telemetry")
    page.wait_for_function(f"window.__fes.telemetry > {before + 20}")
    assert page.evaluate("window.__fes.last.commanded_ma['1']") > 100
    pixels = page.evaluate(
        "() => { const c = document.getElementById('chart-ma');"
        " const d = c.getContext('2d').getImageData(c.width - 60, 0, 50, c.height).data;"
        " let lit = 0;"
        " for (let i = 0; i < d.length; i += 4) if (d[i] + d[i+1] + d[i+2] > 200) lit++;"
        " return lit; }"
    )
    assert pixels > 20, "the intensity chart shows the stance current"
    page.wait_for_function("window.__fes.mwave > 5", timeout=10_000)  # M-wave trace too
    page.get_by_role("button", name="Step left").click()
    expect(page.locator("#steps")).to_have_text("1", timeout=10_000)
    # an invalid ceiling is refused on screen, and nothing is saved
    field = page.get_by_label("ceiling channel 1")
    field.fill("500")
    page.get_by_role("button", name="Save profile").click()
    expect(page.locator("#profile-error")).to_contain_text("refused")
    expect(page.locator("#profile-error")).to_contain_text("ceiling channel 1: 500")
    # the keyboard's emergency stop: every output to 0
    page.keyboard.press("Escape")
    expect(page.locator("#walker")).to_have_text("STOPPED", timeout=5_000)
    expect(page.locator("#device")).to_have_text("ESTOP", timeout=5_000)
    page.wait_for_function(
        "Object.values(window.__fes.last.reported_ma).every(v => v === 0)"
        " && Object.values(window.__fes.last.commanded_ma).every(v => v === 0)",
        timeout=5_000,
    )
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "console-after-estop.png"), full_page=True)


def test_the_stop_button_and_the_server_refusing_a_bad_ceiling(page_and_console) -> None:  # type: ignore[no-untyped-def]
    """The page's own check can be bypassed; the server's cannot."""
    page, _c = page_and_console
    status = page.evaluate(
        "async () => { const p = await api('/api/profiles/demo-patient.yaml');"
        " p.channels[0].ceiling_ma = 999;"
        " try { await api('/api/profiles/demo-patient.yaml', p, 'PUT'); return 'saved'; }"
        " catch (e) { return e.message; } }"
    )
    assert "ceiling_ma" in status
    page.get_by_role("button", name="Stand / sit").click()
    expect(page.locator("#walker")).to_have_text("STANCE", timeout=10_000)
    page.get_by_role("button", name="STOP", exact=True).click()
    expect(page.locator("#device")).to_have_text("ESTOP", timeout=5_000)
