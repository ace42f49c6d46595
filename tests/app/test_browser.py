"""The page in a real headless browser: Debian's chromium driven by Playwright (no browser download).

The server runs in a thread on a free localhost port; the page must load, show the
egocentric frames and the map, flag an unknown word and show five answers to a question.
"""

from __future__ import annotations

import shutil
import socket
import threading
import time

import pytest

playwright = pytest.importorskip("playwright.sync_api")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="Debian's chromium is not installed (scripts/install.sh --dev)"
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server_url():
    import uvicorn

    from app.main import create_app
    from app.settings import ServerSettings

    port = _free_port()
    app = create_app(ServerSettings(port=port, max_sessions=2, seed=0, idle_timeout_seconds=60))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("the app server did not start")
        time.sleep(0.1)
    yield f"http://127.0.0.1:{port}/"
    server.should_exit = True
    thread.join(timeout=30)


@pytest.fixture(scope="module")
def page(server_url):
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--disable-background-networking", "--disable-component-update", "--no-first-run"],
        )
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(server_url)
        yield page
        browser.close()


def test_page_streams_frames_and_the_map(page):
    page.wait_for_function("document.getElementById('ego').naturalWidth > 0", timeout=30_000)
    page.wait_for_function("document.getElementById('map').naturalWidth > 0", timeout=30_000)
    assert page.locator("#untrained-banner").is_visible()
    first = page.locator("#counters").inner_text()
    page.wait_for_function(f"document.getElementById('counters').innerText !== {first!r}", timeout=30_000)


def test_unknown_word_is_flagged(page):
    page.fill("#question", "What is the color of the chiar?")
    bad = page.locator("#question-marks .unknown, #question-marks [class*=unknown]")
    bad.first.wait_for(timeout=10_000)
    assert "chiar" in bad.first.inner_text()


def test_a_valid_question_gets_five_answers(page):
    page.fill("#question", "How many red objects are there?")
    page.wait_for_function("document.querySelectorAll('#answers li').length === 5", timeout=30_000)
    assert page.locator("#answers li").count() == 5
