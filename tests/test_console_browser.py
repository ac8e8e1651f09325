"""The console in a real browser: Playwright driving Debian's Chromium
(installed by .ci/run). Locally without Chromium these tests skip with the
reason; under CI (CI set) a missing browser is a failure.

Screenshots go to artifacts/; ``FES_FIGURES=docs/figures`` writes the
ones the docs show (docs/console.md) there instead."""

from __future__ import annotations

import datetime as dt
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from stimulator.record.progress import anchored, load_seed
from tests.console_fixture import Console, console
from tests.session_records import post
from tests.waiting import eventually

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ROOT = Path(__file__).resolve().parent.parent
FIGURES = ROOT / os.environ.get("FES_FIGURES", "artifacts")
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

from playwright.sync_api import Browser, Page, expect, sync_playwright  # noqa: E402

# Multi-second: a console process and Chromium.
pytestmark = pytest.mark.slow


def shot(page: Page, name: str, full_page: bool = True) -> None:
    FIGURES.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(FIGURES / name), full_page=full_page)


PageAndConsole = tuple[Page, Console]


@pytest.fixture(scope="module")
def chromium() -> Iterator[Browser]:
    """One Chromium for the module: its launch is seconds of CPU a test. Each
    test's page has a browser context of its own (``new_page``: no storage,
    cookies or cache from an earlier test), and a console of its own."""
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=LAUNCH_ARGS)
        try:
            yield browser
        finally:
            browser.close()


@contextmanager
def console_page(chromium: Browser, c: Console) -> Iterator[Page]:
    """A page of its own (a fresh browser context) on console ``c``, once it
    shows telemetry; no script error on it by the end."""
    page = chromium.new_page(viewport={"width": 1700, "height": 1150})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(c.url)
        page.wait_for_function("window.__fes && window.__fes.telemetry > 3", timeout=30_000)
        yield page
    finally:
        page.context.close()
    assert errors == [], f"the page's script failed: {errors}"


@pytest.fixture
def page_and_calibrated_console(tmp_path: Path, chromium: Browser) -> Iterator[PageAndConsole]:
    """A console of its own, the demo patient calibrated (the standing
    controller stands him): for the test that counts the log's lines (a new
    page replays the console's last 100 events) and leaves the console in a
    state a reset does not undo (a margin stepped, a progress test recorded,
    a device lost while standing), beside the shared console's tests that
    count the same refusals. The checks that need this are grouped in one
    such test, in an order where none disturbs the next (a console start is
    about 13 s of CPU)."""
    with console(tmp_path, calibrated=True) as c, console_page(chromium, c) as page:
        yield page, c


@pytest.fixture(scope="class")
def shared_console(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Console]:
    """One console for the tests that leave it seated, disarmed and
    connected (``page_on_the_shared_console`` checks that after each): a
    console start is 5-8 s of a test's setup."""
    with console(tmp_path_factory.mktemp("shared-console")) as c:
        yield c


@pytest.fixture
def page_on_the_shared_console(
    shared_console: Console, chromium: Browser
) -> Iterator[tuple[Page, Console]]:
    """A page of its own on the module's console; after the test, the patient
    sat down by the run button and the stimulator disarmed, and the console
    checked to be as the next test expects it (a fresh one's state)."""
    with console_page(chromium, shared_console) as page:
        yield page, shared_console
    seat_and_disarm(shared_console)


def _state(c: Console) -> dict[str, Any]:
    req = urllib.request.Request(
        c.base + "/api/state", headers={"Authorization": f"Bearer {c.token}"}
    )
    with urllib.request.urlopen(req, timeout=10) as r:
        data: dict[str, Any] = json.loads(r.read())
    return data


def _seen(c: Console) -> tuple[str | None, str | None, bool]:
    """The walker's state, the device's, and whether the device is heard now."""
    snap = _state(c)
    telemetry = snap.get("telemetry") or {}
    heard = snap["device_heard"]["lost_wall_s"] is None
    return telemetry.get("state"), telemetry.get("device_state"), heard


def seat_and_disarm(c: Console) -> None:
    """Back to a fresh console's state: seated (the run button's sit-down,
    not a stop), disarmed, the device answering."""
    walker, _device, _heard = _seen(c)
    if walker not in (None, "STANDBY"):
        # A swing refuses the run button ("not while SWING_L", hal/walker_core.py):
        # a test that ends with a step is pressed for once the step is over.
        step_over = eventually(lambda: not str(_seen(c)[0]).startswith("SWING_"), 15.0)
        assert step_over, _seen(c)
        if _seen(c)[0] not in ("STANDBY", "SIT_DOWN"):
            assert post(c, "/api/press", {"handle": "right", "control": "run"}) == 200
        assert eventually(lambda: _seen(c)[0] == "STANDBY", 15.0), _seen(c)
    assert post(c, "/api/disarm", {}) == 200
    assert eventually(lambda: _seen(c) == ("STANDBY", "DISARMED", True), 15.0), _seen(c)


def row(page: Page, channel: int, field: str) -> float:
    text = page.locator(f"#ch-row-{channel} [data-field='{field}']").inner_text()
    return float(text)


def lit_fraction(page: Page, canvas: str, y: float, x_from: float, x_to: float) -> float:
    """Share of canvas pixels on row y (±1) between x_from and x_to that are not background."""
    return float(
        page.evaluate(
            """([id, y, x0, x1]) => {
                 const c = document.getElementById(id), ctx = c.getContext('2d');
                 const d = ctx.getImageData(Math.round(x0), Math.round(y) - 1,
                                            Math.round(x1 - x0), 3).data;
                 let cols = 0, lit = 0;
                 const w = Math.round(x1 - x0);
                 for (let x = 0; x < w; x++) {
                   cols++;
                   for (let r = 0; r < 3; r++) {
                     const i = 4 * (r * w + x);
                     if (d[i] + d[i + 1] + d[i + 2] > 150) { lit++; break; }
                   }
                 }
                 return lit / cols; }""",
            [canvas, y, x_from, x_to],
        )
    )


def arm_and_stand(page: Page) -> None:
    page.get_by_role("button", name="Arm", exact=True).click()
    expect(page.locator("#device")).to_have_attribute("data-state", "ARMED")
    page.keyboard.press("u")  # the run button, from the keyboard map
    expect(page.locator("#walker")).to_have_text("STANCE", timeout=10_000)


def _the_page_never_arms_and_states_the_link_in_words(page: Page) -> None:
    expect(page.locator("#link")).to_contain_text("connected: the stimulator answers")
    expect(page.locator("#device")).to_have_attribute("data-state", "DISARMED")
    expect(page.locator("#device")).to_contain_text("press Arm")
    expect(page.locator("#battery")).to_have_attribute("data-level", "ok")
    expect(page.locator("#battery")).to_contain_text("min at this load")
    # standing is refused until an explicit Arm, and the refusal is a warning
    page.get_by_role("button", name="Stand / sit").click()
    refusal = page.locator("#log .warning", has_text="not armed (arm it first)")
    try:
        expect(refusal).to_have_count(1, timeout=10_000)
    except AssertionError as exc:  # say what the log showed instead (seen once in a full run)
        raise AssertionError(f"{exc}\nthe log: {page.locator('#log').inner_text()}") from None
    expect(refusal.locator(".tag")).to_have_text("warning")
    expect(page.locator("#walker")).to_have_text("STANDBY")
    shot(page, "console-disarmed.png", full_page=False)
    arm_and_stand(page)


def _at_stance_level(page: Page) -> bool:
    """Both quadriceps delivering their 160 mA stance level, the bench force up."""
    try:
        return all(
            abs(row(page, ch, "reported") - 160.0) < 1.0 and row(page, ch, "force") > 100
            for ch in (1, 2)
        )
    except ValueError:  # not a number yet
        return False


def pixel_near_line(page: Page, canvas: str, y: float, x: float = 300) -> list[int]:
    """The brightest pixel within ±2 rows of y (a thin line may fall between
    rows), x to x + 11: the first brightest, rows then columns, as the
    pixel-by-pixel reads found it, in one read instead of 60 round trips to
    the browser (seconds on a loaded machine)."""
    return list(
        page.evaluate(
            """([id, x, y]) => {
                 const d = document.getElementById(id).getContext('2d')
                   .getImageData(Math.round(x), Math.round(y) - 2, 12, 5).data;
                 let best = [0, 0, 0];
                 for (let dy = 0; dy < 5; dy++)
                   for (let dx = 0; dx < 12; dx++) {
                     const i = 4 * (dy * 12 + dx), p = [d[i], d[i + 1], d[i + 2]];
                     if (p[0] + p[1] + p[2] > best[0] + best[1] + best[2]) best = p;
                   }
                 return best; }""",
            [canvas, x, y],
        )
    )


class TestOnOneConsole:
    """The tests whose console the fixture brings back to a fresh one's
    state after each (seated, disarmed, connected), on one console
    (``shared_console``, class-scoped: it ends with the class, so no other
    test's console runs beside it); the one that counts refusals and
    adjusts levels last."""

    def test_each_muscle_by_name_with_numbers_ceilings_sides_and_time_axis(
        self,
        page_on_the_shared_console: PageAndConsole,
    ) -> None:
        page, _c = page_on_the_shared_console
        arm_and_stand(page)
        # settle at the stance level, the bench force up (was a fixed 1.5 s)
        eventually(lambda: _at_stance_level(page), 15.0, poll_s=0.1)
        names = page.locator("#chan-table tbody tr td:first-child").all_inner_texts()
        assert [n.strip() for n in names] == [
            "quad L", "quad R", "peroneal L", "peroneal R", "gluteal L", "gluteal R",
        ]  # fmt: skip
        for ch in (1, 2):
            assert row(page, ch, "commanded") == 160.0
            assert abs(row(page, ch, "reported") - 160.0) < 1.0  # what the device says it delivers
            assert row(page, ch, "ceiling") == 220.0
            assert row(page, ch, "force") > 100, "the bench transducer"
        assert row(page, 3, "commanded") == 0.0 and row(page, 3, "ceiling") == 120.0
        # Issue 29, item 8: per channel its pulse width, frequency and dose; the
        # session and standing timers; the M-wave heading in mV as shown.
        assert row(page, 1, "pulse_width") == 300.0 and row(page, 1, "frequency") == 20.0
        dose = page.locator("#ch-row-1 [data-field='dose']").inner_text()
        assert dose == "48.0 / 12.4", dose  # 160 mA × 300 µs; 160 mA × sqrt(300 µs × 20 Hz)
        expect(page.locator("#session-timer")).to_have_text(re.compile(r"^\d+:\d\d$"))
        expect(page.locator("#standing-timer")).to_have_text(re.compile(r"^\d+:\d\d$"))
        expect(page.locator("h2", has_text="M-wave")).to_contain_text("(mV)", use_inner_text=True)
        assert page.locator("#battery-box").is_visible()
        expect(page.locator("#device-banner")).to_be_hidden()
        legend = page.locator("#legend-ma-left").inner_text()
        for text in ("quad L commanded", "quad L device-reported", "quad L ceiling 220 mA"):
            assert text in legend
        assert "quad R commanded" in page.locator("#legend-ma-right").inner_text()
        assert "quad L force (bench)" in page.locator("#legend-force").inner_text()
        assert "quad R force (bench)" in page.locator("#legend-force").inner_text()
        geo = page.evaluate("JSON.parse(JSON.stringify(window.__fes.geometry))")
        left, right = geo["ma_left"], geo["ma_right"]
        assert left["ticks"] == ["−30", "−25", "−20", "−15", "−10", "−5", "now"]
        # the ceilings are drawn: quad L's dotted line in quad L's colour, at 220 mA
        (quad_l,) = [d for d in left["drawn"] if d["role"] == "quad_l"]
        assert 0.3 < lit_fraction(page, "chart-ma-left", quad_l["ceiling_y"], 80, 600) < 0.9
        r, _g, b = pixel_near_line(page, "chart-ma-left", quad_l["ceiling_y"])
        assert b > 200 and r < 150, "quad L's colour (light blue)"
        # left solid, right dashed: the stance level of each quadriceps over the last 0.5 s...
        y160 = left["y0"] - (left["y0"] - left["y1"]) * 160 / left["ymax"]
        x_from, x_to = left["x1"] - 60, left["x1"] - 2
        # Measured again until both traces have reached the right edge: on a loaded
        # machine the latest telemetry can arrive a few hundred ms after "now"
        # (a full run saw the solid line 88 % lit), the lines' style does not change.
        for _ in range(20):
            solid = lit_fraction(page, "chart-ma-left", y160, x_from, x_to)
            dashed = lit_fraction(page, "chart-ma-right", y160, x_from, x_to)
            if solid > 0.95 and 0.4 < dashed < 0.85:
                break
            page.wait_for_timeout(250)
        assert solid > 0.95 and 0.4 < dashed < 0.85, (solid, dashed)
        # ...and in two colours
        rl, _gl, bl = pixel_near_line(page, "chart-ma-left", y160, x=left["x1"] - 30)
        rr, _gr, br = pixel_near_line(page, "chart-ma-right", y160, x=right["x1"] - 30)
        assert bl > rl and rr > br, "quad L blue, quad R orange"
        # the time axis has its labels drawn under the plot
        assert (
            lit_fraction(page, "chart-ma-left", left["y0"] + 20, left["x0"] - 20, left["x1"]) > 0.05
        )
        shot(page, "console-standing.png")

    def test_an_invalid_ceiling_is_refused_on_screen_and_by_the_server(
        self,
        page_on_the_shared_console: PageAndConsole,
    ) -> None:
        page, _c = page_on_the_shared_console
        field = page.get_by_label("ceiling channel 1")
        field.fill("500")
        page.get_by_role("button", name="Save profile").click()
        expect(page.locator("#profile-error")).to_contain_text("refused")
        expect(page.locator("#profile-error")).to_contain_text("ceiling channel 1: 500")
        # the page's own check bypassed, the server's is not
        status = page.evaluate(
            "async () => { const p = await api('/api/profiles/demo-patient.yaml');"
            " p.channels[0].ceiling_ma = 999;"
            " try { await api('/api/profiles/demo-patient.yaml', p, 'PUT'); return 'saved'; }"
            " catch (e) { return e.message; } }"
        )
        assert "ceiling_ma" in status

    def test_the_link_words_follow_the_device(
        self, page_on_the_shared_console: PageAndConsole
    ) -> None:
        """The device stops answering (its process paused): the header says so in words."""
        page, c = page_on_the_shared_console
        out = subprocess.run(
            ["pgrep", "-f", f"stimulator.commands.cli device.*{c.db.parent}"],
            capture_output=True,
            text=True,
        )
        (pid,) = [int(p) for p in out.stdout.split()]
        os.kill(pid, signal.SIGSTOP)
        try:
            expect(page.locator("#link")).to_contain_text("DEVICE LOST", timeout=5_000)
            expect(page.locator("#link")).to_contain_text("its own fallback")
        finally:
            os.kill(pid, signal.SIGCONT)
        expect(page.locator("#link")).to_contain_text("connected", timeout=10_000)

    def test_a_stale_save_then_stop_esc_reset_and_styles_then_the_keyboard_map(
        self, page_on_the_shared_console: PageAndConsole
    ) -> None:
        """The class's last test, on its console (a console start is about
        13 s of CPU; the tests before make none of the refusals, stops or
        steps this one counts, and adjust no level): a stale profile save
        refused and one after a reload landing (it makes no refusal); the
        emergency stop from Esc, its latch, reset and the log's styles (it
        counts its own refusals); then, after a reset of the last stop, the
        walker's keyboard map, selection and level adjustment, last because
        it leaves a level adjusted and a step counted (the fixture then sits
        the patient down and disarms)."""
        page, c = page_on_the_shared_console
        _a_stale_save_shows_the_other_edit_and_one_after_a_reload_lands(page, c)
        _stop_esc_reset_and_styles(page)
        page.get_by_role("button", name="Reset stop").click()
        expect(page.locator("#device")).to_have_attribute("data-state", "DISARMED", timeout=5_000)
        expect(page.locator("#walker")).to_have_text("STANDBY")
        _walker_keyboard_map_selection_and_adjustment(page)


def _walker_keyboard_map_selection_and_adjustment(page: Page) -> None:
    keymap = page.locator("#keymap").inner_text()
    for key in ("Esc", "U", "Q / O", "A / D", "W / S", "L / J", "I / K"):
        assert key in keymap
    arm_and_stand(page)
    page.keyboard.press("a")  # left joystick lateral: quad L
    expect(page.locator("#ch-row-1")).to_have_class("selected")
    expect(page.locator("#ch-row-1 [data-field='selected']")).to_have_text("left handle")
    page.keyboard.press("j")  # right joystick medial: peroneal R
    expect(page.locator("#ch-row-4 [data-field='selected']")).to_have_text("right handle")
    page.keyboard.press("l")  # right joystick lateral: quad R
    expect(page.locator("#ch-row-2 [data-field='selected']")).to_have_text("right handle")
    expect(page.locator("#ch-row-4")).not_to_have_class("selected")
    page.keyboard.press("k")  # right joystick back: quad R 160 -> 155 mA
    expect(page.locator("#ch-row-2 [data-field='commanded']")).to_have_text("155.0", timeout=5000)
    expect(page.locator("#ch-row-1 [data-field='commanded']")).to_have_text("160.0")
    page.keyboard.press("w")  # left joystick forward: quad L 160 -> 165 mA
    expect(page.locator("#ch-row-1 [data-field='commanded']")).to_have_text("165.0", timeout=5000)
    # typing into a field is not a walker press
    page.get_by_label("ceiling channel 3").focus()
    page.keyboard.press("q")
    page.wait_for_timeout(500)
    expect(page.locator("#steps")).to_have_text("0")
    page.evaluate("document.activeElement.blur()")
    page.keyboard.press("q")  # left swing
    expect(page.locator("#steps")).to_have_text("1", timeout=5000)


def _stop_esc_reset_and_styles(page: Page) -> None:
    arm_and_stand(page)
    # a supervisor's correction is a note, not a fault
    page.evaluate(
        "onEvent({t_s: 1.0, kind: 'supervisor',"
        " detail: 'quad_l (ch 1): rise to 160 mA limited to 24.0 mA'})"
    )
    page.keyboard.press("Escape")  # the keyboard's emergency stop
    expect(page.locator("#walker")).to_have_text("STOPPED", timeout=5_000)
    expect(page.locator("#device")).to_have_attribute("data-state", "ESTOP", timeout=5_000)
    page.wait_for_function(
        "Object.values(window.__fes.last.reported_ma).every(v => v === 0)"
        " && Object.values(window.__fes.last.commanded_ma).every(v => v === 0)",
        timeout=5_000,
    )
    note = page.locator("#log .note", has_text="rise to 160 mA limited")
    fault = page.locator("#log .fault", has_text="estop:").first
    expect(note.locator(".tag")).to_have_text("note")
    expect(fault.locator(".tag")).to_have_text("FAULT")
    note_color = note.evaluate("e => getComputedStyle(e).color")
    fault_bg = fault.evaluate("e => getComputedStyle(e).backgroundColor")
    note_bg = note.evaluate("e => getComputedStyle(e).backgroundColor")
    assert fault_bg != note_bg, "a fault stands out from a note"
    assert note_color != fault.evaluate("e => getComputedStyle(e).color")
    r, g, _b = (int(v) for v in note_color[note_color.index("(") + 1 : -1].split(",")[:3])
    assert not (r > 200 and g < 120), f"a note is not red: {note_color}"
    shot(page, "console-after-estop.png")
    # Issue 29, item 8: he was standing at the STOP: check him; the run
    # button says what to do during the latch, not "not armed".
    expect(page.locator("#log .fault", has_text="at the STOP: check him now")).to_have_count(1)
    expect(page.locator("#arm-hint")).to_contain_text("e-stop latched: reset first")
    run = page.locator("[data-press='right:run']")
    expect(run).to_contain_text("e-stop latched: reset first", timeout=5_000)
    page.keyboard.press("u")
    expect(page.locator("#action-error")).to_contain_text("e-stop latched: reset first")
    expect(page.locator("#log .warning", has_text="e-stop latched: reset first")).to_have_count(1)
    # event times are clock times
    expect(page.locator("#log div", has_text="check him now").first).to_contain_text(
        re.compile(r"^\S*\s*\d\d:\d\d:\d\d ")
    )
    shot(page, "console-estop-latched.png")
    # reset leaves the device disarmed: standing is refused until Arm
    page.get_by_role("button", name="Reset stop").click()
    expect(page.locator("#device")).to_have_attribute("data-state", "DISARMED", timeout=5_000)
    expect(run).to_contain_text("Stand / sit")
    page.wait_for_timeout(500)
    # The device's status sent before the reset still says ESTOP: the loop
    # takes it for old news, not a new stop (it once latched again here).
    stale = page.locator("#log .fault", has_text="emergency stop on the device (console)")
    expect(stale).to_have_count(0)
    expect(page.locator("#walker")).to_have_text("STANDBY")
    page.keyboard.press("u")
    expect(page.locator("#log .warning", has_text="not armed")).to_have_count(1)
    page.wait_for_timeout(500)
    expect(page.locator("#walker")).to_have_text("STANDBY")
    arm_and_stand(page)
    page.get_by_role("button", name="STOP", exact=True).click()
    expect(page.locator("#device")).to_have_attribute("data-state", "ESTOP", timeout=5_000)


def _a_stale_save_shows_the_other_edit_and_one_after_a_reload_lands(page: Page, c: Console) -> None:
    # Another clinician saves first, on the version this page loaded.
    other = page.evaluate(
        "async () => { const got = await apiTagged('/api/profiles/demo-patient.yaml');"
        " got.data.channels[2].frequency_hz = 25;"
        " const saved = await apiTagged('/api/profiles/demo-patient.yaml', got.data, 'PUT',"
        " { 'If-Match': got.etag }); return saved.data.version; }"
    )
    page.get_by_label("frequency channel 1").fill("25")
    page.get_by_role("button", name="Save profile").click()
    error = page.locator("#profile-error")
    expect(error).to_contain_text("refused:")
    laptop = (c.db.parent / "laptop-id").read_text().strip()
    for words in (laptop, f"saved version {other}", "channels", "reload the profile"):
        expect(error).to_contain_text(words)
    page.reload()
    page.wait_for_function("window.__fes && window.__fes.telemetry > 3", timeout=30_000)
    page.get_by_label("frequency channel 1").fill("25")
    page.get_by_role("button", name="Save profile").click()
    expect(page.locator("#log")).to_contain_text("profile saved")
    expect(error).to_have_text("")
    saved = page.evaluate("async () => (await api('/api/profiles/demo-patient.yaml')).channels")
    assert [saved[0]["frequency_hz"], saved[2]["frequency_hz"]] == [25, 25]  # both edits kept


def _a_lost_devices_values_turn_stale_and_the_charts_stop(page: Page, c: Console) -> None:
    """Issue 29, item 3: the device stops answering while the patient stands.
    Nothing it reported stays live: the device pill, the battery, the walker
    state, device-reported mA and force are greyed with "last heard
    HH:MM:SS"; "ARMED: may stimulate" is gone; the traces end where it was
    lost, marked on the chart, instead of running on as flat lines."""
    arm_and_stand(page)
    expect(page.locator("#device")).to_have_text("ARMED: may stimulate")
    out = subprocess.run(
        ["pgrep", "-f", f"stimulator.commands.cli device.*{c.db.parent}"],
        capture_output=True,
        text=True,
    )
    (pid,) = [int(p) for p in out.stdout.split()]
    os.kill(pid, signal.SIGSTOP)
    try:
        expect(page.locator("#link")).to_contain_text("DEVICE LOST at ", timeout=5_000)
        device = page.locator("#device")
        expect(device).to_have_attribute("data-live", "no", timeout=2_000)
        expect(device).to_have_class(re.compile(r"\bstale\b"))
        expect(device).to_contain_text(re.compile(r"last heard \d\d:\d\d:\d\d: was ARMED"))
        expect(device).not_to_contain_text("may stimulate")
        expect(page.locator("#battery")).to_have_class(re.compile(r"\bstale\b"))
        expect(page.locator("#walker")).to_contain_text("device not heard since")
        expect(page.locator("#walker")).to_have_class(re.compile(r"\bstale\b"))
        expect(page.locator("#device-age")).to_contain_text("are not live")
        expect(page.locator("#ch-row-1 [data-field='reported']")).to_have_class(
            re.compile(r"\bstale\b")
        )
        expect(page.locator("#ch-row-1 [data-field='force']")).to_have_class(
            re.compile(r"\bstale\b")
        )
        last_t = page.evaluate("window.__fes.series.ma.at(-1).t")
        page.wait_for_timeout(1_500)
        assert page.evaluate("window.__fes.series.ma.at(-1).t") == last_t, "the traces stopped"
        assert page.evaluate("window.__fes.lostT") is not None
        shot(page, "console-device-lost.png")
    finally:
        os.kill(pid, signal.SIGCONT)
    expect(page.locator("#link")).to_contain_text("connected", timeout=10_000)
    expect(page.locator("#device")).to_have_attribute("data-live", "yes", timeout=5_000)


def _the_progress_page_plots_the_history_and_a_new_test_joins_it(page: Page, c: Console) -> None:
    page.get_by_role("link", name="training progress").click()
    page.wait_for_function("window.__progress && window.__progress.data", timeout=10_000)
    expect(page.locator("#patient")).to_have_text("demo-001")
    # the simulated history, moved to end in the week before today (no real test yet)
    stored = load_seed(c.patients / "demo-patient.yaml")
    assert stored is not None
    seed = anchored(stored, dt.date.today())
    first, last = seed.tests[0].date, seed.tests[-1].date
    expect(page.locator("#span")).to_contain_text(f"37 sessions, {first} to {last}")
    for key in (
        "max_torque_nm",
        "residual_torque_nm",
        "force_impulse_n_s",
        "max_ptp_mv",
        "fatigue_index",
        "force_per_area_n_per_cm2",
    ):
        geo = page.evaluate(f"window.__progress.geometry['{key}']")
        assert geo["points"] == 74, key
        # points and trend lines drawn in colour, not an empty frame
        drawn = page.evaluate(
            """(id) => { const c = document.getElementById(id), g = c.getContext('2d');
                 const d = g.getImageData(0, 0, c.width, c.height).data; let n = 0;
                 for (let i = 0; i < d.length; i += 4)
                   if (Math.max(d[i], d[i+1], d[i+2]) - Math.min(d[i], d[i+1], d[i+2]) > 80) n++;
                 return n; }""",
            f"chart-{key}",
        )
        assert drawn > 500, f"{key}: the coloured points and trends"
    expect(page.locator("#weekly tbody tr")).to_have_count(26)  # weeks 0-12, two legs
    expect(page.locator(".trend").first).to_contain_text("/week")
    text = page.locator("#charts").inner_text()
    assert "maximal knee torque (N·m)" in text and "force per unit area (N/cm²)" in text
    shot(page, "console-progress.png")
    csv_text = page.evaluate(
        "async () => (await fetch(document.getElementById('csv').href)).text()"
    )
    assert csv_text.splitlines()[0].startswith("session,date,week,channel,role,max_torque_nm")
    assert len(csv_text.splitlines()) == 75
    # a progress test on the bench from the console joins the history
    page.get_by_role("link", name="back to the console").click()
    page.wait_for_function("window.__fes && window.__fes.telemetry > 3", timeout=30_000)
    page.get_by_role("button", name="Progress test").click()
    expect(page.locator("#cal-result")).to_contain_text("session 38", timeout=30_000)
    page.get_by_role("link", name="training progress").click()
    expect(page.locator("#span")).to_contain_text("38 sessions", timeout=10_000)
    # written to the console's data folder; the seed beside the profile is untouched
    records = c.patients.parent / "fes-data" / "progress" / "demo-001.progress.yaml"
    assert records.read_text().count("session: 38") == 1
    assert "session: 38" not in (c.patients / "demo-patient.progress.yaml").read_text()


def _the_standing_controller_panel_shows_target_capacity_margin_and_time_left(page: Page) -> None:
    """Issue 26: a calibrated patient stands on the controller; the page
    shows per quadriceps what it aims at and estimates, and the joystick
    moves the margin, not the current. The patient is standing (armed, the
    run button pressed) when it starts."""
    expect(page.locator("#stance-summary")).to_contain_text(
        "standing controller feedforward_feedback on emg", timeout=15_000
    )
    expect(page.locator("#walker")).to_have_text("STANCE")
    left = page.locator("#stance-table tr[data-channel='1']")
    expect(left.locator("[data-field='mode']")).to_contain_text("feedforward", timeout=5000)
    expect(left.locator("[data-field='target']")).to_have_text("226")
    expect(left.locator("[data-field='margin']")).to_have_text("20 %")
    capacity = float(left.locator("[data-field='capacity']").inner_text())
    assert 100 < capacity < 600
    expect(left.locator("[data-field='left']")).to_contain_text("s")
    page.keyboard.press("a")  # left joystick lateral: quad L
    page.keyboard.press("w")  # forward: one margin step
    expect(left.locator("[data-field='margin']")).to_have_text("25 %", timeout=5000)
    expect(left.locator("[data-field='target']")).to_have_text("236")
    right = page.locator("#stance-table tr[data-channel='2']")
    expect(right.locator("[data-field='margin']")).to_have_text("20 %")
    commanded = row(page, 1, "commanded")
    assert commanded < 150, "the controller, not the programme's 160 mA"
    viewport = page.viewport_size
    page.set_viewport_size({"width": 1400, "height": 1000})  # the docs' figure, as it was
    shot(page, "console-standing-controller.png")
    if viewport is not None:
        page.set_viewport_size(viewport)


def test_never_armed_then_the_standing_controller_then_the_progress_history_then_a_lost_device(
    page_and_calibrated_console: PageAndConsole,
) -> None:
    """Four checks that each need a fresh console's log and history, on one
    console (a console start is about 13 s of CPU up to its first telemetry,
    in its console, loop and device processes), the demo patient calibrated:
    standing refused until Arm and the link in words (the page's first
    refusal), which ends with him standing; the standing controller's panel
    and a margin step (issue 26); the progress page's simulated history and
    a progress test joining it (a seated patient does not change it); then,
    last because the console is left with a device lost while standing, the
    lost device's values going stale."""
    page, c = page_and_calibrated_console
    _the_page_never_arms_and_states_the_link_in_words(page)
    _the_standing_controller_panel_shows_target_capacity_margin_and_time_left(page)
    seat_and_disarm(c)
    _the_progress_page_plots_the_history_and_a_new_test_joins_it(page, c)
    page.get_by_role("link", name="back to the console").click()  # it ends on the progress page
    page.wait_for_function("window.__fes && window.__fes.telemetry > 3", timeout=30_000)
    _a_lost_devices_values_turn_stale_and_the_charts_stop(page, c)


def test_a_rehastim2_says_it_has_no_fallback_and_shows_no_battery(
    tmp_path: Path, chromium: Browser
) -> None:
    """Issue 29, item 8: on a RehaStim 2 (its emulator) the page says, above
    everything, that the device has no fallback on link loss, and shows no
    battery (the device reports none)."""
    configs = ROOT / "configs"
    emulator = subprocess.Popen(
        [sys.executable, "-m", "stimulator.commands.cli", "device", "--rehastim2", "pty"],
        stdout=subprocess.PIPE, text=True, cwd=tmp_path, start_new_session=True,
    )  # fmt: skip
    try:
        assert emulator.stdout is not None
        address = emulator.stdout.readline().split()[1]
        with console(
            tmp_path,
            "--link",
            address,
            "--hardware",
            str(configs / "hardware" / "rehastim2.yaml"),
            "--patient",
            str(configs / "patients" / "demo-patient-rehastim2.yaml"),
            "--allow-no-fallback",
            "--emg",
            "",
        ) as c:  # fmt: skip
            page = chromium.new_page(viewport={"width": 1700, "height": 1150})
            try:
                page.goto(c.url)
                page.wait_for_function("window.__fes && window.__fes.telemetry > 3", timeout=30_000)
                banner = page.locator("#device-banner")
                expect(banner).to_be_visible()
                expect(banner).to_contain_text("RehaStim 2: no device fallback on link loss")
                expect(banner).to_contain_text("no authentication")
                expect(page.locator("#battery-box")).to_be_hidden()
                assert page.evaluate("FALLBACK_WORDS()").startswith("a RehaStim 2 has NO fallback")
            finally:
                page.context.close()
    finally:
        emulator.send_signal(signal.SIGTERM)
        try:
            emulator.wait(timeout=10)
        except subprocess.TimeoutExpired:
            emulator.kill()
            emulator.wait()
