"""The trust views (issue 33) in a real headless browser: the reliability diagram beside the bars, the memory plot,
and the gallery of failures, whose moments open in the page, on a copy of the shipped agent audited by the tool on
a few rooms (tests/app/audited.py)."""

from __future__ import annotations

import json

import pytest

from tests.app.audited import audited_checkpoint
from tests.app.client import LIT_PIXELS, free_port, serving


@pytest.fixture(scope="module")
def audited(tmp_path_factory):
    return audited_checkpoint(tmp_path_factory.mktemp("trust-browser"))


@pytest.fixture(scope="module")
def server_url(audited):
    import uvicorn

    from app.main import create_app
    from app.settings import ServerSettings

    port = free_port()
    settings = ServerSettings(
        port=port,
        checkpoint=str(audited[0]),
        compare=("lstm",),
        max_sessions=4,
        seed=0,
        idle_timeout_seconds=60,
        steps_per_second=20,
        auto_next=False,
        viser=False,
        rerun_viewer=False,
    )
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
    with serving(server, timeout=120):
        yield f"http://127.0.0.1:{port}/"


@pytest.fixture
def page(browser):
    page = browser.new_page(viewport={"width": 1400, "height": 1000}, bypass_csp=True)
    yield page
    page.close()


def _ask_the_suggested_question(page) -> str:
    page.wait_for_function("state.views[0] && state.views[0].last", timeout=60_000)
    question = page.evaluate("state.views[0].last.suggested_question")
    page.fill("#question", question)
    page.wait_for_function(f"state.views[0].last.question === {json.dumps(question)}", timeout=30_000)
    return question


def test_the_reliability_diagram_and_the_memory_plot_are_drawn(page, server_url):
    page.goto(server_url + "?seed=21&level=color")
    _ask_the_suggested_question(page)
    page.wait_for_function(f"({LIT_PIXELS})(document.getElementById('reliability')) > 300", timeout=30_000)
    caption = page.locator("#reliability-caption").inner_text()
    assert "Reliability on 4 held-out questions of this level" in caption and "ECE" in caption
    assert "guessing from the question alone" in caption
    box, bars = page.locator("#reliability").bounding_box(), page.locator("#answers").bounding_box()
    assert box["x"] > bars["x"] + bars["width"] - 1 and abs(box["y"] - bars["y"]) < 40  # beside the bars
    page.wait_for_function("state.views[0].last.step >= 5", timeout=60_000)
    page.wait_for_function(f"({LIT_PIXELS})(document.getElementById('memory')) > 300", timeout=30_000)
    assert page.locator("#memory-caption").inner_text().startswith("P(right answer) at each step of this episode")


def test_the_failures_gallery_opens_a_moment_at_its_step_with_its_answer(page, server_url, audited):
    report = audited[1]
    page.goto(server_url + "?seed=21&level=color")
    _ask_the_suggested_question(page)
    link = page.locator("#failures-link")
    link.wait_for(state="visible", timeout=30_000)
    link.click()
    items = page.locator("#failures a.failure")
    items.first.wait_for(state="visible", timeout=10_000)
    failure = report["probes"]["posthoc"]["failures"][0]
    assert items.count() == len(report["probes"]["posthoc"]["failures"])
    assert f"room seed {failure['seed']}, step {failure['step']}" in items.first.inner_text()
    items.first.click()  # the moment's URL: a session on its seed and level, stepped to its step, asked
    page.wait_for_function(
        f"state.views[0] && state.views[0].last && state.views[0].last.step === {failure['step']} && "
        f"state.views[0].last.question === {json.dumps(failure['question'])} && state.views[0].last.answers",
        timeout=120_000,
    )
    top = page.evaluate("state.views[0].last.answers[0]")
    assert top["answer"] == failure["answer"] and top["probability"] == pytest.approx(failure["confidence"], abs=2e-3)
    assert f"step {failure['step']} of room seed {failure['seed']}" in page.locator("#moment-status").inner_text()
    assert not page.evaluate("state.views[0].last.playing")  # it stays at the moment
