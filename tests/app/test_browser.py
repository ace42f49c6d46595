"""The page in a real headless browser: Debian's chromium driven by Playwright (no browser download).

One server (uvicorn in a thread on a free localhost port, small settings, untrained agents) and
one browser serve every test of the module.  The single-agent page must load, stream the
egocentric frames and the map, flag an unknown word, show five answers to a question, draw
the top-answer timeline and record a session that can then be downloaded; the compare page
must show one streaming panel per agent, each answering the typed question.

The cpu room's episodes last 100 steps (about 3 s at 30 steps/s), so tests that need the agent
to move press Restart first instead of relying on the episode still running.
"""

from __future__ import annotations

import pytest

from tests.app.client import free_port, serving

COMPARE_AGENTS = ("cpca", "simcore")  # beside the main lstm agent: bare ?compare shows all three
QUESTION = "How many red objects are there?"

# True once a canvas shows the timeline's blue line (#4c7ea8): the grid and labels are grey, so blue pixels
# exist only when at least two points were drawn.
TIMELINE_DRAWN = """(canvas) => {
  if (canvas.hidden || !canvas.width || !canvas.height) return false;
  const d = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height).data;
  let blue = 0;
  for (let i = 0; i < d.length; i += 4) if (d[i + 3] > 0 && d[i + 2] - d[i] > 40) blue++;
  return blue >= 10;
}"""


@pytest.fixture(scope="module")
def recordings_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("recordings")


@pytest.fixture(scope="module")
def server_url(recordings_dir):
    import uvicorn

    from app.main import create_app
    from app.settings import ServerSettings

    port = free_port()
    settings = ServerSettings(
        port=port,
        max_sessions=6,  # the single page (1) and a compare page (3), with room for a closing one
        seed=0,
        idle_timeout_seconds=60,
        compare=COMPARE_AGENTS,
        recordings_dir=str(recordings_dir),
        rerun_viewer=False,  # recording to files needs no viewer; its 43 MB wasm would slow the tests down
    )
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
    with serving(server, timeout=60):
        yield f"http://127.0.0.1:{port}/"


@pytest.fixture(scope="module")
def page(browser, server_url):
    """The single-agent page, shared by the tests that follow its one session."""
    # bypass_csp: Playwright's wait_for_function evaluates strings (the page's own CSP: test_reliability.py)
    page = browser.new_page(viewport={"width": 1280, "height": 800}, bypass_csp=True)
    page.goto(server_url)
    yield page
    page.close()


@pytest.fixture
def fresh_page(browser, server_url):
    """A page of its own (compare mode): closing it closes its sessions."""
    # bypass_csp: Playwright's wait_for_function evaluates strings (the page's own CSP: test_reliability.py)
    page = browser.new_page(viewport={"width": 1400, "height": 900}, bypass_csp=True)
    yield page
    page.close()


# ---------------------------------------------------------------------- the single-agent page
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
    page.fill("#question", QUESTION)
    page.wait_for_function("document.querySelectorAll('#answers li').length === 5", timeout=30_000)
    assert page.locator("#answers li").count() == 5


def test_the_timeline_is_drawn_as_the_agent_plays(page):
    page.fill("#question", QUESTION)
    page.wait_for_function("document.querySelectorAll('#answers li').length === 5", timeout=30_000)
    page.click("#restart")  # a fresh episode: the agent plays and the timeline starts from step 0
    canvas = page.locator("#timeline")
    canvas.wait_for(state="visible", timeout=10_000)
    page.wait_for_function(f"({TIMELINE_DRAWN})(document.getElementById('timeline'))", timeout=30_000)
    page.wait_for_function(
        "/step ([2-9]|[1-9][0-9]+)\\)/.test(document.getElementById('timeline-caption').innerText)", timeout=30_000
    )
    assert page.locator("#timeline-caption").inner_text().startswith("Top answer over the episode: now")
    page.check("#show-truth")
    truth = page.locator("#truth")
    truth.wait_for(state="visible", timeout=10_000)
    assert truth.inner_text().startswith("Ground truth:")
    page.uncheck("#show-truth")
    assert truth.is_hidden()


def test_a_recording_is_listed_and_downloads(page):
    name = "from_the_browser"
    page.wait_for_selector("#recordings:not([hidden])", timeout=30_000)
    page.fill("#recording-name", name)
    page.click("#record")
    page.wait_for_function(f"document.getElementById('recording-status').innerText.includes({name!r})")
    page.click("#restart")  # steps to record: the episode may have ended already
    page.wait_for_function(
        "/: ([3-9]|[1-9][0-9]+) steps/.test(document.getElementById('recording-status').innerText)",
        timeout=30_000,
    )
    page.click("#record")  # now "Stop recording"
    row = page.locator("#recordings-list tbody tr", has_text=name)
    download = row.locator("a", has_text="download")
    download.wait_for(timeout=15_000)
    assert page.locator("#record").inner_text() == "Record"
    assert int(row.locator("td").nth(1).inner_text()) >= 3  # the Steps column
    href = download.get_attribute("href")
    assert href.startswith(f"/api/recordings/{name}.rrd?expires=")  # the owner's signed link
    body = page.request.get(page.url.rstrip("/") + href).body()
    assert body[:4] == b"RRF2" and len(body) > 1_000  # rerun's file header, and frames behind it


# ---------------------------------------------------------------------- compare mode
def _panels_stream_and_answer(page, count: int) -> None:
    columns = page.locator("#compare .column")
    page.wait_for_function(f"document.querySelectorAll('#compare .column').length === {count}", timeout=30_000)
    page.wait_for_function(
        "[...document.querySelectorAll('#compare .column img')].every((img) => img.naturalWidth > 0)",
        timeout=30_000,
    )
    assert page.locator("#answers").is_hidden() and page.locator("#ego").is_hidden()  # single-only parts
    page.fill("#question", QUESTION)
    page.wait_for_function(
        "[...document.querySelectorAll('#compare .column')].every((c) => c.querySelectorAll('.answers li').length"
        " === 5)",
        timeout=30_000,
    )
    for i in range(count):
        assert columns.nth(i).locator(".answers li").count() == 5


def test_compare_page_shows_every_agent_side_by_side(fresh_page, server_url):
    fresh_page.goto(server_url + "?compare")
    _panels_stream_and_answer(fresh_page, 3)
    names = fresh_page.locator("#compare .column .agent-name").all_inner_texts()
    assert names == ["lstm", *COMPARE_AGENTS]
    assert "compare: lstm vs cpca vs simcore" in fresh_page.locator("#agent-info").inner_text()
    fresh_page.click("#restart")  # every panel's agent plays a fresh episode: each draws its own timeline
    fresh_page.wait_for_function(
        f"[...document.querySelectorAll('#compare .column canvas.timeline')].every({TIMELINE_DRAWN})", timeout=30_000
    )


def test_compare_page_with_named_agents(fresh_page, server_url):
    fresh_page.goto(server_url + "?compare=lstm,cpca&seed=5")
    _panels_stream_and_answer(fresh_page, 2)
    assert fresh_page.locator("#compare .column .agent-name").all_inner_texts() == ["lstm", "cpca"]
    assert "room seed 5" in fresh_page.locator("#agent-info").inner_text()
    seeds = fresh_page.locator("#compare .column .counters").all_inner_texts()
    assert len(seeds) == 2 and all("(seed 5)" in s for s in seeds)  # the same room for both agents


# ---------------------------------------------------------------------- a full server (issue 34)
def test_a_full_server_says_so_on_the_page_and_the_page_gets_in_once_a_slot_frees(fresh_page, server_url):
    import httpx

    origin = {"Origin": server_url.rstrip("/")}
    made = []
    try:
        while True:  # take every free slot, as other visitors would
            r = httpx.post(server_url + "api/sessions", json={}, headers=origin, timeout=60)
            if r.status_code == 503:
                assert r.headers["retry-after"] == "10"
                break
            made.append(r.json())
        fresh_page.goto(server_url)
        fresh_page.wait_for_function(
            "document.getElementById('error-banner').textContent.includes('The server is full')", timeout=60_000
        )
        assert "tries again in 10 s" in fresh_page.text_content("#error-banner")
        gone = made.pop()
        httpx.delete(f"{server_url}api/sessions/{gone['id']}", headers={**origin, "X-Session-Token": gone["token"]})
        fresh_page.wait_for_selector("#map[src^='blob:']", state="attached", timeout=60_000)  # in, and streaming
    finally:
        for s in made:
            httpx.delete(f"{server_url}api/sessions/{s['id']}", headers={**origin, "X-Session-Token": s["token"]})
