"""The insight panels in a real headless browser (issue 33, items 2, 4 and 5): Debian's chromium via Playwright.

On the served SimCore agent: "Imagine" shows the truth, model and error rows and their errors; "Which steps?"
shades the steps the answer rests on in the timeline; "Change it" edits an object picked from the knowledge list,
and the list shows the new colour.  On the same agent without its generative model the imagination panel says so.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from app.settings import default_checkpoint
from tests.app.client import free_port, serving

CHECKPOINT = default_checkpoint()
if CHECKPOINT is None:
    pytest.skip("the shipped checkpoint is not in this checkout", allow_module_level=True)
QUESTION = "What is the color of the plate?"  # seed 3's plate is blue


@pytest.fixture(scope="module")
def server_url():
    import uvicorn

    from app.agent import checkpoint_agent
    from app.main import create_app
    from app.settings import ServerSettings

    served = checkpoint_agent(CHECKPOINT)
    headless = replace(served, name="headless", generative=None)
    port = free_port()
    settings = ServerSettings(
        port=port, max_sessions=2, seed=0, idle_timeout_seconds=120, rerun_viewer=False, viser=False,
        auto_next=False, start_playing=False,
    )  # fmt: skip
    app = create_app(settings, agents={served.name: served, headless.name: headless})
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    with serving(server, timeout=120):
        yield f"http://127.0.0.1:{port}/"


def test_each_insight_panel_works_on_the_served_agent(browser, server_url):
    page = browser.new_page(viewport={"width": 1280, "height": 900}, bypass_csp=True)
    try:
        page.goto(server_url + "?seed=3&level=color")
        page.wait_for_function("() => state.views.length && state.views[0].last", timeout=90_000)
        for _ in range(8):
            page.click("#step")
        page.wait_for_function("() => state.views[0].last.step >= 8", timeout=60_000)
        # Imagination: the rows come back as an image, the errors in the caption.
        page.fill("#imagine-k", "4")
        page.click("#imagine")
        page.wait_for_function("() => $('imagination').complete && $('imagination').naturalWidth > 0", timeout=90_000)
        assert "from its own state" in page.inner_text("#imagination-caption")
        assert page.evaluate("$('imagination').naturalHeight") > 100
        # Attribution: the timeline shades the steps the answer rests on.
        page.fill("#question", QUESTION)
        page.wait_for_function("() => document.querySelectorAll('#answers li').length === 5", timeout=60_000)
        page.click("#attribute")
        page.wait_for_function("() => /at step/.test($('attribution-caption').textContent)", timeout=90_000)
        shaded = page.evaluate("$('timeline').dataset.shaded")
        assert shaded is not None and int(shaded) >= 1, page.inner_text("#attribution-caption")
        # Editing the room from the knowledge list: the plate turns yellow, the list says so.
        page.wait_for_function("() => [...$('objects').children].some((li) => /plate/.test(li.textContent))")
        page.locator("#objects li", has_text="plate").first.click()
        page.select_option("#edit-color", "yellow")
        page.click("#edit-apply")
        page.wait_for_function("() => /now a yellow plate/.test($('edit-status').textContent)", timeout=60_000)
        page.wait_for_function(
            "() => [...$('objects').children].some((li) => /yellow plate/.test(li.textContent))", timeout=60_000
        )
        page.check("#show-truth")
        page.wait_for_function("() => /yellow/.test($('truth').textContent)", timeout=60_000)
    finally:
        page.close()


def test_the_imagination_panel_says_when_an_agent_has_no_generative_model(browser, server_url):
    page = browser.new_page(viewport={"width": 1280, "height": 900}, bypass_csp=True)
    try:
        page.goto(server_url + "?agent=headless&seed=3")
        page.wait_for_function("() => state.views.length && state.views[0].last", timeout=90_000)
        page.wait_for_function("() => $('imagine').disabled", timeout=30_000)
        assert "no generative model" in page.inner_text("#imagination-caption")
    finally:
        page.close()
