"""Driving the agent with the keys in a real headless browser (issue 32, item 1): Debian's chromium via Playwright.

"Drive it yourself" hands the page's session to a person: the key map shows, Play and Step are off, and each key
press is one step of the room with that key's action, which the session's kept steps record as the person's.
"""

from __future__ import annotations

import time

import pytest

from tests.app.client import free_port, serving

QUESTION = "How many red objects are there?"
KEYS = [("w", "MOVE_FORWARD"), ("ArrowLeft", "LOOK_LEFT"), ("Shift+d", "GRAB+MOVE_RIGHT"), ("Space", "NOOP")]

# The page's own session state (its top-level `state`), read over REST with its token.
SESSION = """async (path) => {
  const r = await fetch(`/api/sessions/${state.session}${path}`,
    { headers: { "X-Session-Token": state.tokens[state.session] } });
  return await r.json();
}"""


@pytest.fixture(scope="module")
def server_url():
    import uvicorn

    from app.main import create_app
    from app.settings import ServerSettings

    port = free_port()
    settings = ServerSettings(
        port=port, max_sessions=2, seed=0, idle_timeout_seconds=60, rerun_viewer=False, auto_next=False
    )
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
    with serving(server, timeout=60):
        yield f"http://127.0.0.1:{port}/"


def wait_for(page, ok, timeout: float = 30.0) -> dict:
    """The page's session state once ``ok(state)`` holds (polled: Playwright's waits take no async predicate)."""
    deadline = time.monotonic() + timeout
    while not ok(status := page.evaluate(SESSION, "")):
        assert time.monotonic() < deadline, f"the session did not get there: {status}"
        time.sleep(0.1)
    return status


def test_the_keys_drive_the_agent_step_by_step(browser, server_url):
    # bypass_csp: Playwright's wait_for_function evaluates strings (the page's own CSP: test_reliability.py)
    page = browser.new_page(viewport={"width": 1280, "height": 800}, bypass_csp=True)
    try:
        page.goto(server_url + "?seed=3")
        page.wait_for_function("() => state.session && state.actions.size > 0", timeout=60_000)
        assert page.is_hidden("#keymap")
        page.check("#drive")
        page.wait_for_function("() => state.driving", timeout=30_000)
        assert page.is_visible("#keymap") and page.is_disabled("#play") and page.is_disabled("#step")
        page.click("#restart")  # a fresh episode (paused: a person drives), so that the keys' steps fit in it
        wait_for(page, lambda s: s["episode"] >= 1)
        status = page.evaluate(SESSION, "")
        assert status["driver"] == "human" and status["playing"] is False and status["step"] == 0
        start = 0
        for n, (key, _) in enumerate(KEYS, 1):
            page.keyboard.press(key)
            wait_for(page, lambda s, n=n: s["step"] == start + n and not page.evaluate("state.acting"))
        steps = page.evaluate(SESSION, "/steps")["steps"]
        assert page.evaluate(SESSION, "")["episode"] == status["episode"], steps
        taken = [(k["action"], k["driver"]) for k in steps if k["step"] > start]
        assert taken == [(action, "human") for _, action in KEYS]
        page.fill("#question", "what is the color of the")  # keys typed in the question box step nothing
        assert page.evaluate(SESSION, "")["step"] == start + len(KEYS)
        page.uncheck("#drive")
        page.wait_for_function("() => !state.driving", timeout=30_000)
        assert page.is_hidden("#keymap") and page.evaluate(SESSION, "")["driver"] == "agent"
    finally:
        page.close()


def test_the_timeline_scrubs_back_to_a_step_and_shows_what_was_live_there(browser, server_url):
    page = browser.new_page(viewport={"width": 1280, "height": 800}, bypass_csp=True)
    try:
        page.goto(server_url + "?seed=5")
        page.wait_for_function(
            "() => state.session && state.views[0].ws && state.views[0].ws.readyState === 1", timeout=60_000
        )  # the socket opens once its ticket came back
        page.fill("#question", QUESTION)
        # ten answered steps first, then pause: the question may be typed late in an episode, or the load may slow it
        page.wait_for_function("() => state.views[0].timeline.length >= 10", timeout=90_000)
        page.click("#pause")
        points = page.evaluate("state.views[0].timeline.map((p) => p[0])")  # steps since the question was asked
        target, steps = points[len(points) // 2], page.evaluate("state.views[0].last.episode_steps")
        box = page.locator("#timeline").bounding_box()  # probabilityAxes' x axis: 28 px left, 6 px right
        page.mouse.click(box["x"] + 28 + (box["width"] - 34) * target / steps, box["y"] + box["height"] / 2)
        page.wait_for_function("() => !document.getElementById('live').hidden", timeout=30_000)
        page.wait_for_function("() => /Rewound to step \\d+/.test(document.getElementById('rewound').textContent)")
        t = int(page.text_content("#rewound").split("step ")[1].split(" ")[0])
        assert abs(t - target) <= 1 and points[0] <= t
        shown = page.eval_on_selector_all(
            "#answers li", "els => els.map(li => [li.querySelector('.label').textContent, li.lastChild.textContent])"
        )
        kept = page.evaluate(SESSION, f"/steps/{t}")
        assert kept["answer"]["question"] == QUESTION  # the page's question was followed live
        assert shown == [[a["answer"], f"{a['probability'] * 100:.1f}%"] for a in kept["answer"]["answers"]]
        # The kept step's frames, fetched with the token header (no token in an <img> URL) and shown as blob URLs.
        rewound_src = page.get_attribute("#map", "src")
        assert rewound_src.startswith("blob:") and page.evaluate("state.views[0].rewound.step") == t
        assert rewound_src in page.evaluate("state.views[0].rewoundUrls")
        page.click("#live")
        page.wait_for_function("() => document.getElementById('live').hidden && !state.views[0].rewound")
        assert (
            page.get_attribute("#map", "src").startswith("blob:") and page.get_attribute("#map", "src") != rewound_src
        )
    finally:
        page.close()
