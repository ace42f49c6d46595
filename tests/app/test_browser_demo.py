"""The inspector as a demo in a real headless browser (Debian's chromium driven by Playwright), on the shipped agent.

One server (uvicorn in a thread on a free localhost port) serves the shipped checkpoint with two room-mates of
its small room for compare mode, the viser view and live rerun following, all through the app's one port.
The page must roll on to a new room after an episode, switch between the camera at display resolution and the
agent's own input, ask a suggested question and answer it, show the probe's measured accuracy beside the bars,
draw the knowledge rings on the map and follow an object in the timeline; viser's page and socket must work
through the app's port; compare mode must fit 1400x900 with every panel's answers in view.
"""

from __future__ import annotations

import base64
import json
import time
from pathlib import Path
from urllib.parse import unquote

import httpx
import pytest

from app.settings import default_checkpoint
from tests.app.client import LIT_PIXELS, free_port, serving

CHECKPOINT = default_checkpoint()
ROOM_MATES = [Path(CHECKPOINT or ".").parent / name for name in ("cpca_cpu_distinct", "lstm_cpu_distinct")]
assert CHECKPOINT is not None and all(p.is_dir() for p in ROOM_MATES), "the shipped checkpoints are committed"
HD_WIDTH, DISPLAY_SCALE = 384, 2  # the camera 384 px wide; the agent's own 48x36 input upscaled twice


@pytest.fixture(scope="module")
def server_url(tmp_path_factory):
    import uvicorn

    from app.main import create_app
    from app.settings import ServerSettings

    port = free_port()
    settings = ServerSettings(
        port=port,
        checkpoint=CHECKPOINT,
        compare=tuple(str(p) for p in ROOM_MATES),
        max_sessions=6,
        seed=0,
        idle_timeout_seconds=60,
        steps_per_second=40,  # episodes of 50 steps end within seconds
        auto_next_pause_seconds=1.0,
        display_scale=DISPLAY_SCALE,
        hd_width=HD_WIDTH,
        viser=True,
        viser_port=0,
        rerun_grpc_port=0,
        recordings_dir=str(tmp_path_factory.mktemp("recordings")),
    )
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
    with serving(server, timeout=600):  # its start took 235 s on these 2 cores beside a training and an audit
        yield f"http://127.0.0.1:{port}/"


@pytest.fixture(scope="module")
def page(browser, server_url):
    """The single-agent page of the room of seed 11, shared by the tests that follow its one session."""
    # bypass_csp: Playwright's wait_for_function evaluates strings, which the page's own CSP refuses.
    page = browser.new_page(viewport={"width": 1400, "height": 900}, bypass_csp=True)
    page.goto(server_url + "?seed=11")
    page.wait_for_function("document.getElementById('ego').naturalWidth > 0", timeout=60_000)
    yield page
    page.close()


def _episode(page) -> int:
    return int(page.evaluate("state.views[0].last ? state.views[0].last.episode : -1"))


# ---------------------------------------------------------------------- the single-agent page
def test_episodes_roll_on_to_a_new_room(page):
    page.wait_for_function("state.views[0].last && state.views[0].last.done", timeout=60_000)
    assert "next room in" in page.locator("#counters").inner_text() or _episode(page) >= 1
    page.wait_for_function("state.views[0].last.episode >= 1 && !state.views[0].last.done", timeout=60_000)
    assert "(seed 11)" not in page.locator("#counters").inner_text()  # a new room, drawn by the session itself


def test_the_hd_toggle_switches_between_the_camera_and_the_agents_input(page):
    page.wait_for_function(f"document.getElementById('ego').naturalWidth === {HD_WIDTH}", timeout=30_000)
    page.uncheck("#hd")
    page.wait_for_function(f"document.getElementById('ego').naturalWidth === {48 * DISPLAY_SCALE}", timeout=30_000)
    assert "agent-input" in page.locator("#ego").get_attribute("class")  # drawn with sharp pixels
    assert "own input" in page.locator("#ego-caption").inner_text()
    page.check("#hd")
    page.wait_for_function(f"document.getElementById('ego').naturalWidth === {HD_WIDTH}", timeout=30_000)


def test_a_suggestion_chip_is_asked_and_answered(page):
    chips = page.locator("#suggestions .chip")
    page.wait_for_function("document.querySelectorAll('#suggestions .chip').length >= 5", timeout=30_000)
    question = chips.first.inner_text()
    chips.first.click()
    assert page.locator("#question").input_value() == question
    page.wait_for_function("document.querySelectorAll('#answers li').length === 5", timeout=30_000)
    page.wait_for_function(f"state.views[0].last.question === {json.dumps(question)}", timeout=30_000)
    page.check("#show-truth")
    truth = page.locator("#truth")
    truth.wait_for(state="visible", timeout=10_000)
    assert truth.inner_text().startswith("Ground truth: ") and "none" not in truth.inner_text()
    assert page.locator("#no-answer").is_hidden()
    page.uncheck("#show-truth")


def test_the_measured_accuracy_is_shown_beside_the_bars(page, server_url):
    page.fill("#question", "What is the color of the bed?")
    page.wait_for_function("document.querySelectorAll('#answers li').length === 5", timeout=30_000)
    posthoc = Path(CHECKPOINT) / "posthoc" / "eval.json"  # the post-hoc probe answers where the agent ships one
    report = json.loads((posthoc if posthoc.is_file() else Path(CHECKPOINT) / "eval.json").read_text())
    expected = f"right {round(report['color']['accuracy'] * 100)}% of the time"
    accuracy = page.locator("#accuracy")
    page.wait_for_function(f"document.getElementById('accuracy').innerText.includes({json.dumps(expected)})")
    assert "colour questions" in accuracy.inner_text() and "guessing from the question alone, 10%" in (
        accuracy.inner_text()
    )
    box, bars = accuracy.bounding_box(), page.locator("#answers").bounding_box()
    assert 0 <= box["y"] - (bars["y"] + bars["height"]) < 40  # right under the bars


def test_knowledge_rings_are_drawn_and_an_object_can_be_followed(page):
    page.wait_for_function("document.querySelectorAll('#objects li').length >= 1", timeout=30_000)
    page.wait_for_function(f"({LIT_PIXELS})(document.getElementById('map-rings')) > 200", timeout=30_000)
    n = page.locator("#objects li").count()
    assert n == len(page.evaluate("state.views[0].knowledgeHistory.at(-1).objects"))
    page.locator("#objects li").first.click()
    caption = page.locator("#timeline-caption")
    page.wait_for_function("document.getElementById('timeline-caption').innerText.startsWith('Following the')")
    assert "right colour" in caption.inner_text() and page.locator("#timeline").is_visible()
    page.locator("#objects li").first.click()  # again: the timeline goes back to the question's top answer
    page.wait_for_function("!document.getElementById('timeline-caption').innerText.startsWith('Following the')")


def test_a_question_about_an_absent_object_says_so(page):
    present = set(page.evaluate("state.views[0].knowledgeHistory.at(-1).objects.map((o) => o.shape)"))
    absent = next(s for s in ("rubber duck", "chair", "bed", "wardrobe") if s not in present)
    page.fill("#question", f"What is the color of the {absent}?")
    expected = f"there is no {absent} in this room"
    page.wait_for_function(f"document.getElementById('no-answer').innerText.includes({json.dumps(expected)})")
    assert page.locator("#no-answer").is_visible() and page.locator("#answers li").count() == 5


# ---------------------------------------------------------------------- one port
def test_viser_works_through_the_apps_port_with_the_pages_ticket(browser, server_url):
    r = httpx.post(server_url + "api/sessions", json={}, headers={"Origin": server_url.rstrip("/")})
    sid, headers = r.json()["id"], {"X-Session-Token": r.json()["token"], "Origin": server_url.rstrip("/")}
    viser_page = browser.new_page(viewport={"width": 1000, "height": 700})
    try:
        url = httpx.post(server_url + "api/viser/ticket", headers=headers).json()["url"]  # what the page embeds
        viser_page.goto(server_url.rstrip("/") + url)
        deadline = time.monotonic() + 60
        while httpx.get(server_url + "api/viser", headers=headers).json()["shown"][sid] < 1:  # counted once it talks
            assert time.monotonic() < deadline, "viser's page never connected through the relay"
            time.sleep(0.2)
        assert httpx.get(server_url + "api/viser", headers=headers).json()["url"] == "/viser/"
    finally:
        viser_page.close()
        httpx.delete(f"{server_url}api/sessions/{sid}", headers=headers)


def test_live_rerun_following_goes_through_the_apps_port(page, server_url):
    sid, token = page.evaluate("[state.views[0].id, state.tokens[state.views[0].id]]")
    headers = {"X-Session-Token": token, "Origin": server_url.rstrip("/")}
    r = httpx.post(f"{server_url}api/sessions/{sid}/live", json={}, headers=headers)
    assert r.status_code == 200, r.text
    assert (
        f"rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{server_url.rsplit(':', 1)[1].strip('/')}%2Fproxy" in r.json()["live_viewer"]
    )
    url = server_url + "rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages"
    grpc = {"content-type": "application/grpc-web+proto", "x-grpc-web": "1", "Origin": server_url.rstrip("/")}
    assert httpx.post(url, content=b"\x00" * 5, headers=grpc, timeout=30).status_code == 401  # no pass, no token
    live_pass = {k: v for k, v in r.cookies.items()}  # what the browser keeps from POST .../live
    with httpx.stream("POST", url, content=b"\x00" * 5, headers=grpc, cookies=live_pass, timeout=30) as stream:
        assert stream.status_code == 200 and stream.headers["content-type"].startswith("application/grpc-web")
        assert next(stream.iter_raw())  # the followed session's log messages, relayed from the gRPC server
    httpx.delete(f"{server_url}api/sessions/{sid}/live", headers=headers)


# ---------------------------------------------------------------------- compare mode
def test_compare_mode_fits_1400x900_with_the_answers_in_view(browser, server_url):
    page = browser.new_page(viewport={"width": 1400, "height": 900}, bypass_csp=True)
    try:
        page.goto(server_url + "?compare&seed=11")
        columns = 1 + len(ROOM_MATES)  # the served agent and its room-mates
        page.wait_for_function(f"document.querySelectorAll('#compare .column').length === {columns}", timeout=60_000)
        page.fill("#question", "What is the color of the bed?")
        page.wait_for_function(
            "[...document.querySelectorAll('#compare .column')].every((c) => c.querySelectorAll('.answers li')"
            ".length === 5)",
            timeout=60_000,
        )
        # In one evaluation: the bars are redrawn after every step, so element handles go stale.
        bottoms = page.evaluate(
            "[...document.querySelectorAll('#compare .answers li')].map((li) => li.getBoundingClientRect())"
            ".map((r) => [r.top, r.bottom])"
        )
        assert len(bottoms) == 5 * columns
        assert all(0 <= top and bottom <= 900 for top, bottom in bottoms)  # none below the fold
        for accuracy in page.locator("#compare .accuracy").all():
            assert "guessing from the question alone" in accuracy.inner_text()
        assert page.evaluate("document.documentElement.scrollWidth") <= 1400  # no sideways scrolling either
    finally:
        page.close()


# ---------------------------------------------------------------------- live following in rerun's own viewer
RELAY_PATH = "/rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages"


class ViewerStream:
    """What a browser context's rerun viewers got from the relay: each ``ReadMessages`` answer's status and whether
    its request carried the live pass cookie (Playwright's ``request.headers`` leaves cookies out:
    ``all_headers()`` has them), and the bytes one viewer tab received, read through Chrome's DevTools protocol
    (``Network.streamResourceContent``: a streamed answer never finishes, so Playwright cannot give its body)."""

    def __init__(self, context) -> None:
        self.answers: list[tuple[int, bool]] = []
        self.data = bytearray()
        self._streams: list[str] = []
        self._streaming: set[str] = set()
        self._cdp = None
        context.on("response", self._on_response)

    def _on_response(self, r) -> None:
        if r.url.endswith(RELAY_PATH):
            cookie = r.request.all_headers().get("cookie", "")
            self.answers.append((r.status, "probing_live_" in cookie))

    def watch(self, viewer) -> None:
        """Read what ``viewer`` (a tab not yet at the relay) receives from the relay from now on."""
        self._cdp = viewer.context.new_cdp_session(viewer)
        self._cdp.on("Network.responseReceived", self._on_received)
        self._cdp.on("Network.dataReceived", self._on_data)
        self._cdp.send("Network.enable")

    def _on_received(self, e) -> None:
        if e["response"]["url"].endswith(RELAY_PATH) and e["response"]["status"] == 200:
            self._streams.append(e["requestId"])

    def _on_data(self, e) -> None:
        if e["requestId"] in self._streaming and e.get("data"):
            self.data += base64.b64decode(e["data"])

    def wait_for(self, page, done, seconds: float = 240) -> None:
        """Poll until ``done()`` (streaming every relayed answer's bytes into ``data`` as they come), or time out."""
        deadline = time.monotonic() + seconds
        while not done() and time.monotonic() < deadline:
            for request_id in [i for i in self._streams if i not in self._streaming]:
                self._streaming.add(request_id)
                buffered = self._cdp.send("Network.streamResourceContent", {"requestId": request_id})
                self.data += base64.b64decode(buffered["bufferedData"])
            page.wait_for_timeout(500)


def _open_the_page(context, server_url: str, seed: int):
    """A visitor's page on the room of ``seed``, its first frame shown; the page and its session's id."""
    app = context.new_page()
    app.goto(f"{server_url}?seed={seed}")
    app.wait_for_function("document.getElementById('ego').naturalWidth > 0", timeout=120_000)
    return app, app.evaluate("state.views[0].id")


def test_rerun_s_own_viewer_follows_live_with_the_browser_s_live_pass(browser, server_url):
    """The page's "Follow live in rerun" opens rerun's web viewer in a new tab; the wasm viewer's gRPC-web request
    carries the live pass cookie POST .../live set, the relay answers 200 and the followed session's log messages
    (their recording id names the session) arrive in the viewer while the page stays open."""
    context = browser.new_context(viewport={"width": 1000, "height": 700}, bypass_csp=True)  # evals: see `page`
    stream = ViewerStream(context)
    try:
        app, sid = _open_the_page(context, server_url, seed=12)
        app.wait_for_selector("#follow-live:not([hidden])", timeout=30_000)
        with context.expect_page(timeout=60_000) as opened:
            app.click("#follow-live")
        viewer = opened.value
        stream.watch(viewer)
        viewer.wait_for_load_state("domcontentloaded")
        assert unquote(viewer.url).endswith(f"/rerun/?url=rerun+http://{server_url.removeprefix('http://')}proxy")
        stream.wait_for(viewer, lambda: f"{sid}-live".encode() in stream.data)
        assert stream.answers and stream.answers[0] == (200, True), stream.answers
        assert f"{sid}-live".encode() in stream.data, f"{len(stream.data)} bytes, none of session {sid}'s stream"
        assert app.inner_text("#follow-live") == "Stop following live"
    finally:
        context.close()


def test_the_live_pass_reads_only_its_own_session_in_another_visitor_s_viewer(browser, server_url):
    """A second visitor opening the same viewer link gets 401 from the relay and nothing of the first visitor's
    stream; once it follows its own session live, its pass reads that session and never the first one's."""
    first = browser.new_context(bypass_csp=True)
    second = browser.new_context(viewport={"width": 1000, "height": 700}, bypass_csp=True)
    follow = (
        "async () => { const id = state.views[0].id; const r = await fetch(`/api/sessions/${id}/live`, {method:"
        " 'POST', headers: {'X-Session-Token': state.tokens[id], 'Content-Type': 'application/json'}, body: '{}'});"
        " return (await r.json()).live_viewer; }"
    )
    try:
        app, followed = _open_the_page(first, server_url, seed=13)
        link = app.evaluate(follow)  # the same link for every session: the URL cannot name one
        stream = ViewerStream(second)
        other_app, own = _open_the_page(second, server_url, seed=14)
        viewer = second.new_page()
        stream.watch(viewer)
        viewer.goto(server_url.rstrip("/") + link)
        stream.wait_for(viewer, lambda: bool(stream.answers))
        assert stream.answers and stream.answers[0] == (401, False), stream.answers  # no pass in this browser
        assert other_app.evaluate(follow) == link  # the second visitor follows its own session: its own pass
        viewer.close()
        viewer = second.new_page()  # a fresh tab: rerun's viewer reloaded after a refusal was not seen to reconnect
        stream.watch(viewer)
        viewer.goto(server_url.rstrip("/") + link)
        stream.wait_for(viewer, lambda: f"{own}-live".encode() in stream.data)
        assert (200, True) in stream.answers, stream.answers
        assert f"{own}-live".encode() in stream.data and f"{followed}-live".encode() not in stream.data
    finally:
        first.close()
        second.close()
