"""The web viewer in a real headless Chromium (Debian's /usr/bin/chromium) driven by Playwright."""

from __future__ import annotations

from pathlib import Path

import pytest

from hide.server.testing import ServerProcess, make_tiny_registry

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run", "--disable-sync"]

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="/usr/bin/chromium is not installed "
                                "(apt-get install chromium) — the viewer test needs a real browser")


@pytest.mark.slow
def test_viewer_draws_subgoal_path(tmp_path: Path) -> None:
    from playwright.sync_api import sync_playwright

    make_tiny_registry(tmp_path / "registry")
    with ServerProcess(tmp_path / "registry") as srv, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1100, "height": 800})
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            outside: list[str] = []
            page.on("request", lambda req: None if req.url.startswith(srv.url) else outside.append(req.url))
            page.goto(srv.url + "/")
            page.wait_for_selector("body[data-state=ready]", timeout=20_000)
            assert page.locator("#planner option").first.get_attribute("value") == "planner/ball@1"

            # a preset with S and G plans at once
            page.select_option("#preset", label="complex / training")
            page.wait_for_selector("body[data-state=planned]", timeout=20_000)
            steps = int(page.text_content("#path-steps"))
            assert steps >= 1
            assert page.locator("#steps li").count() == steps
            assert page.text_content("#model").startswith("planner/ball@1")
            assert page.text_content("#start-xy") == "(-6.00, 6.00)"

            # place start and goal by clicking cells of an empty 8×8 maze (canvas 560 px → 70 px per cell)
            page.click("#empty")
            page.check("input[name=mode][value=start]")
            page.click("#maze", position={"x": 1.5 * 70, "y": 6.5 * 70})   # row 6, col 1
            page.check("input[name=mode][value=goal]")
            page.click("#maze", position={"x": 6.5 * 70, "y": 1.5 * 70})   # row 1, col 6
            page.wait_for_selector("body[data-state=planned]", timeout=20_000)
            assert page.text_content("#start-xy") == "(-10.00, -10.00)"
            assert page.text_content("#goal-xy") == "(10.00, 10.00)"
            assert int(page.text_content("#path-steps")) >= 1
            # the canvas really has the path colour (orange) and the value map drawn
            has_orange = page.evaluate("""() => {
                const c = document.getElementById('maze');
                const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
                let n = 0;
                for (let i = 0; i < d.length; i += 4) {
                    if (d[i] > 240 && d[i+1] > 100 && d[i+1] < 140 && d[i+2] < 20) n++;
                }
                return n; }""")
            assert has_orange > 50
            shot = tmp_path / "viewer.png"
            page.screenshot(path=str(shot))
            assert shot.stat().st_size > 5_000

            # toggling a wall re-plans
            page.check("input[name=mode][value=wall]")
            page.click("#maze", position={"x": 3.5 * 70, "y": 3.5 * 70})
            page.wait_for_selector("body[data-state=planned]", timeout=20_000)
            # a request the server refuses (cell size 0) shows its message instead of breaking the page
            page.fill("#cell", "0")
            page.dispatch_event("#cell", "change")
            page.wait_for_selector("body[data-state=error]", timeout=20_000)
            assert "cell_size" in page.text_content("#status")
            assert not errors, errors
            assert not outside, outside  # self-contained: nothing fetched from elsewhere
        finally:
            browser.close()
