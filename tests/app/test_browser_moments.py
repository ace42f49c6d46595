"""Moment links and exports in a real headless browser (issue 32, items 3-5): Debian's chromium via Playwright.

A page asks a question, pauses and copies a link to the step it shows; a second browser context (another person's
browser: no shared storage, no token) opens the link and shows the same step, the question in the box and the same
top 5 as the first session had at that step.  A link naming no agent, or a malformed seed, says so in the page; the
MP4 button downloads a clip with one frame per kept step.
"""

from __future__ import annotations

import re
import time

import av
import pytest

from tests.app.client import free_port, serving

QUESTION = "How many red objects are there?"
ANSWERS_SHOWN = "#answers li"
SESSION = """async ([path, body]) => {
  const opts = { headers: { "X-Session-Token": state.tokens[state.session], "Content-Type": "application/json" } };
  if (body) { opts.method = "POST"; opts.body = JSON.stringify(body); }
  const r = await fetch(`/api/sessions/${state.session}${path}`, opts);
  return await r.json();
}"""


@pytest.fixture(scope="module")
def server_url():
    import uvicorn

    from app.main import create_app
    from app.settings import ServerSettings

    port = free_port()
    settings = ServerSettings(  # one untrained agent (compare names the main one): a quick start on a loaded machine
        port=port, max_sessions=3, seed=0, idle_timeout_seconds=60, rerun_viewer=False, auto_next=False,
        compare=("lstm",),
    )  # fmt: skip
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
    with serving(server, timeout=180):
        yield f"http://127.0.0.1:{port}/"


def shown_answers(page) -> list[list[str]]:
    return page.eval_on_selector_all(ANSWERS_SHOWN, "els => els.map(li => [li.querySelector('.label').textContent, "
                                     "li.lastChild.textContent])")  # fmt: skip


def as_shown(answers: list[dict]) -> list[list[str]]:
    return [[a["answer"], f"{a['probability'] * 100:.1f}%"] for a in answers]


def test_a_copied_link_reopens_the_moment_in_another_browser(browser, server_url):
    first = browser.new_context(viewport={"width": 1280, "height": 900})
    other = browser.new_context(viewport={"width": 1280, "height": 900})
    try:
        page = first.new_page()
        page.goto(server_url + "?seed=7")
        page.wait_for_function(  # the stream opens once its ticket came back: ws is null until then
            "() => state.session && state.views[0].ws && state.views[0].ws.readyState === 1", timeout=60_000
        )
        page.fill("#question", QUESTION)
        page.wait_for_function("() => state.views[0].timeline.length >= 4", timeout=90_000)
        page.click("#pause")
        deadline, before = time.monotonic() + 30, None
        while True:  # a step under way at the pause still lands: wait until the page shows the one it stopped at
            t = page.evaluate(SESSION, ["", None])["step"]
            if t == before == page.evaluate("state.views[0].last.step"):
                break
            assert time.monotonic() < deadline, "the page never showed the paused step"
            before = t
            time.sleep(0.5)
        page.click("#copy-link")
        page.wait_for_function("() => document.getElementById('moment-link').value.includes('step=')")
        link = page.input_value("#moment-link")
        assert f"step={t}" in link and "seed=7" in link and "policy_seed=7" in link and "token" not in link
        at_t = page.evaluate(SESSION, ["/answer", {"question": QUESTION, "step": t}])

        opened = other.new_page()
        opened.goto(link)
        opened.wait_for_function(f"() => document.querySelectorAll('{ANSWERS_SHOWN}').length === 5", timeout=90_000)
        assert opened.input_value("#question") == QUESTION
        assert re.search(rf"\| step {t}/\d+ \|.*paused", opened.text_content("#counters"))
        assert f"Opened a moment: step {t}" in opened.text_content("#moment-status")
        assert shown_answers(opened) == as_shown(at_t["answers"])
        assert opened.evaluate("state.session") != page.evaluate("state.session")

        with opened.expect_download(timeout=90_000) as download:  # the clip of the replayed steps 0..t
            opened.click("#export-mp4")
        path = download.value.path()
        with av.open(str(path)) as video:
            assert sum(1 for _ in video.decode(video=0)) == t + 1
        assert download.value.suggested_filename.endswith(f"-steps-0-{t}.mp4")
        with opened.expect_download(timeout=60_000) as download:
            opened.click("#timeline-png")
        assert open(download.value.path(), "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    finally:
        first.close()
        other.close()


@pytest.mark.parametrize(
    ("query", "message"),
    [
        ("?agent=nobody&seed=3&step=2", "unknown agent 'nobody'"),
        ("?seed=abc&step=2", 'seed "abc" is not a whole number'),
        ("?seed=3&step=9999", "past the end of agent"),
        ("?seed=3&step=2&actions=2-!", "no action code"),
    ],
)
def test_a_link_to_nothing_says_why_in_the_page(browser, server_url, query, message):
    page = browser.new_page()
    try:
        page.goto(server_url + query)
        page.wait_for_function("() => !document.getElementById('error-banner').hidden", timeout=60_000)
        text = page.text_content("#error-banner")
        assert text.startswith("Could not start a session") and message in text, text
    finally:
        page.close()
