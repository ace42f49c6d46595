"""rerun recordings (issue 5, "rerun"): files that read back, the CLI, the API, names that cannot escape the folder.

Tiny episodes of the cpu room (a few steps); the ``.rrd`` files are read back with rerun's own
reader (``rerun.chunk.RrdReader``, through :func:`app.recording.read_recording`).
"""

from __future__ import annotations

import json
import os
import socket
import time
import warnings
from pathlib import Path
from urllib.parse import unquote

import pytest

with warnings.catch_warnings():  # starlette's TestClient asks for httpx2; httpx still works
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from app.agent import load_inspected_agent  # noqa: E402
from app.main import create_app  # noqa: E402
from app.paths import UnsafeNameError, safe_child  # noqa: E402
from app.record import cli  # noqa: E402
from app.recording import ENTITIES, read_recording  # noqa: E402
from app.recording_service import RecordingService  # noqa: E402
from app.sessions import Session  # noqa: E402
from app.settings import ServerSettings  # noqa: E402

QUESTION = "what is the color of the chair"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update", "--no-first-run"]


def _settings(folder: Path, **overrides) -> ServerSettings:
    base = dict(
        max_sessions=3, start_playing=False, seed=0, display_scale=1, idle_timeout_seconds=60,
        recordings_dir=str(folder), rerun_grpc_port=0,
    )  # fmt: skip
    return ServerSettings(**{**base, **overrides})


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("recordings")


@pytest.fixture(scope="module")
def client(folder):
    with TestClient(create_app(_settings(folder))) as c:
        yield c


@pytest.fixture
def c(client):
    yield client
    for s in client.get("/api/sessions").json()["sessions"]:
        client.delete(f"/api/sessions/{s['id']}")


def new_session(c, **body) -> str:
    r = c.post("/api/sessions", json={"seed": 3, "level": "color", **body})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def step(c, session_id: str, n: int) -> None:
    for _ in range(n):
        assert c.post(f"/api/sessions/{session_id}/control", json={"action": "step"}).status_code == 200


# ---------------------------------------------------------------------- the recorder and its file
def test_a_recorded_session_reads_back_with_every_entity_and_step(tmp_path):
    settings = _settings(tmp_path)
    agent = load_inspected_agent(settings)
    session = Session("rec", agent, settings, seed=3, level="color")
    session.start()
    service = RecordingService(settings)
    try:
        service.start(session, "ten")
        for _ in range(10):
            session.control("step")
            session.wait_idle()
        done = service.stop("rec")
    finally:
        session.close()
    assert done["steps"] == 11 and done["name"] == "ten" and not done["recording"]
    contents = read_recording(tmp_path / "ten.rrd")
    assert contents.application_id == "probing-emergent-semantics" and contents.has_blueprint
    assert set(ENTITIES) <= set(contents.steps), set(ENTITIES) - set(contents.steps)
    assert contents.steps["ego"] == 11 and contents.steps["answers/distribution"] == 11
    # the episode's series names, then 10 steps: the first is logged from the request thread, which
    # cannot render the segmentation that visibility needs
    assert contents.rows["objects/visible_pixels"] == 1 + 10
    assert contents.rows["answers/labels"] == 1 and "answers/labels" not in contents.steps  # static
    summary = json.loads((tmp_path / "ten.json").read_text())
    assert summary["steps"] == 11 and summary["question"].startswith("What is the color of")


def test_answers_follow_the_question_the_session_follows(tmp_path):
    settings = _settings(tmp_path)
    agent = load_inspected_agent(settings)
    session = Session("q", agent, settings, seed=3, level="color")
    session.start()
    service = RecordingService(settings)
    try:
        service.start(session, "questions")
        session.control("step")
        session.wait_idle()
        for text in ("what is the", "what is the color of the chair", "is there a chair"):
            session.follow_question(text, agent.vocab.encode(text))
            session.wait_idle()
        done = service.stop("q")
    finally:
        session.close()
    contents = read_recording(tmp_path / "questions.rrd")
    assert done["steps"] == 2  # questions re-log the answers at the same step, they add no step
    assert contents.rows["answers/question"] == 4  # the suggested question, then the three typed ones
    assert contents.rows["answers/distribution"] == 5


def test_a_recording_stops_by_itself_after_max_steps(tmp_path):
    settings = _settings(tmp_path, max_recording_steps=3)
    agent = load_inspected_agent(settings)
    session = Session("max", agent, settings, seed=1, level=None)
    session.start()
    service = RecordingService(settings)
    try:
        service.start(session, "short")
        for _ in range(5):
            session.control("step")
            session.wait_idle()
        assert service.status("max")["recording"] is None
    finally:
        session.close()
    assert read_recording(tmp_path / "short.rrd").steps["ego"] == 3


# ---------------------------------------------------------------------- the CLI
def test_cli_records_an_episode_without_the_server(tmp_path, capsys):
    out = tmp_path / "episode_1.rrd"
    assert cli(["--seed", "2", "--question", QUESTION, "--out", str(out), "--steps", "4", "--level", "color"]) == 0
    assert "untrained" in capsys.readouterr().out
    contents = read_recording(out)
    assert contents.steps["ego"] == 5 and contents.steps["answers/top"] == 5
    assert json.loads(out.with_suffix(".json").read_text())["question"] == QUESTION
    assert cli(["--question", QUESTION, "--out", str(out), "--steps", "1"]) == 2  # exists, no --overwrite
    assert "--overwrite" in capsys.readouterr().err


def test_cli_refuses_a_bad_question_with_the_apis_message(tmp_path, capsys):
    out = tmp_path / "bad.rrd"
    assert cli(["--question", "what is the colr of the chiar", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "colr" in err and "did you mean 'chair'" in err and not out.exists()


@pytest.mark.parametrize("out", ["x.txt", "a.b.rrd", "-x.rrd"])
def test_cli_refuses_a_bad_out_name(tmp_path, out):
    with pytest.raises(SystemExit):
        cli(["--question", QUESTION, "--out", str(tmp_path / out)])


# ---------------------------------------------------------------------- names
@pytest.mark.parametrize("name", ["..", "../x", "/etc/passwd", "a/b", "x.rrd", "", ".hidden", "a" * 65, "x\x00"])
def test_safe_child_refuses_names_that_are_not_plain_files(tmp_path, name):
    with pytest.raises(UnsafeNameError):
        safe_child(tmp_path, name, ".rrd")


def test_safe_child_refuses_a_link_out_of_the_folder(tmp_path):
    (tmp_path / "inside").mkdir()
    os.symlink(tmp_path / "outside.rrd", tmp_path / "inside" / "link.rrd")
    with pytest.raises(UnsafeNameError, match="outside"):
        safe_child(tmp_path / "inside", "link", ".rrd")
    assert safe_child(tmp_path / "inside", "ok_1-2", ".rrd") == (tmp_path / "inside" / "ok_1-2.rrd").resolve()


@pytest.mark.parametrize("path", ["..%2F..%2Fetc%2Fpasswd", "%2Fetc%2Fpasswd", "a%2Fb.rrd", "%2E%2E", "x.y.rrd"])
def test_api_refuses_names_outside_the_folder(c, path):
    for method in (c.get, c.delete):
        r = method(f"/api/recordings/{path}")
        assert r.status_code == 422, (path, r.status_code, r.text)
        assert "letters, digits" in r.json()["detail"] or "outside" in r.json()["detail"]


@pytest.mark.parametrize("name", ["../x", "a/b", "x.rrd", "/abs"])
def test_api_refuses_a_bad_recording_name(c, name):
    sid = new_session(c)
    r = c.post(f"/api/sessions/{sid}/recording", json={"name": name})
    assert r.status_code == 422 and "invalid recording name" in r.json()["detail"]


def test_unknown_recording_is_404(c):
    assert c.get("/api/recordings/nothing_here.rrd").status_code == 404
    assert "GET /api/recordings" in c.delete("/api/recordings/nothing_here").json()["detail"]


# ---------------------------------------------------------------------- the API
def test_record_list_download_delete(c, folder):
    sid = new_session(c)
    r = c.post(f"/api/sessions/{sid}/recording", json={"name": "api_1", "question": QUESTION})
    assert r.status_code == 201, r.text
    assert r.json()["recording"]["name"] == "api_1"
    assert c.post(f"/api/sessions/{sid}/recording", json={"name": "api_2"}).status_code == 409
    step(c, sid, 3)
    assert c.get(f"/api/sessions/{sid}/recording").json()["recording"]["steps"] == 4
    assert c.get("/api/recordings/api_1.rrd").status_code == 409  # still being written
    assert c.delete("/api/recordings/api_1").status_code == 409
    done = c.delete(f"/api/sessions/{sid}/recording").json()
    assert done["steps"] == 4 and done["recording"] is False and done["question"] == QUESTION
    assert c.delete(f"/api/sessions/{sid}/recording").status_code == 404
    listed = {r["name"]: r for r in c.get("/api/recordings").json()["recordings"]}
    entry = listed["api_1"]
    assert entry["steps"] == 4 and entry["size"] == (folder / "api_1.rrd").stat().st_size and entry["created"]
    assert unquote(entry["viewer"]).endswith("/api/recordings/api_1.rrd") and entry["viewer"].startswith("/rerun/?url=")
    download = c.get(entry["url"])
    assert download.status_code == 200 and download.content == (folder / "api_1.rrd").read_bytes()
    assert c.post(f"/api/sessions/{sid}/recording", json={"name": "api_1"}).status_code == 409  # name taken
    assert c.delete("/api/recordings/api_1.rrd").status_code == 204
    assert not (folder / "api_1.rrd").exists() and not (folder / "api_1.json").exists()
    assert "api_1" not in {r["name"] for r in c.get("/api/recordings").json()["recordings"]}


def test_a_bad_question_is_refused_before_recording(c):
    sid = new_session(c)
    r = c.post(f"/api/sessions/{sid}/recording", json={"question": "what is the colr"})
    assert r.status_code == 422 and r.json()["detail"]["unknown_words"] == ["colr"]
    assert c.get(f"/api/sessions/{sid}/recording").json()["recording"] is None


def _wait_listed(c, name: str) -> dict:
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        found = {r["name"]: r for r in c.get("/api/recordings").json()["recordings"]}.get(name)
        if found is not None and not found["recording"]:
            return found
        time.sleep(0.05)
    raise AssertionError(f"{name} did not finish")


def test_deleting_the_session_finishes_its_recording(c, folder):
    sid = new_session(c)
    c.post(f"/api/sessions/{sid}/recording", json={"name": "deleted_session"})
    step(c, sid, 2)
    assert c.delete(f"/api/sessions/{sid}").status_code == 204
    assert _wait_listed(c, "deleted_session")["steps"] == 3
    assert read_recording(folder / "deleted_session.rrd").steps["ego"] == 3


def test_a_disconnected_stream_client_finishes_the_recording(c, folder):
    sid = new_session(c)
    c.post(f"/api/sessions/{sid}/recording", json={"name": "disconnected"})
    with c.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        ws.receive()
        step(c, sid, 1)
    assert _wait_listed(c, "disconnected")["steps"] == 2  # the last client gone closes the session
    assert read_recording(folder / "disconnected.rrd").steps["ego"] == 2


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_live_following_starts_and_stops_the_grpc_server(folder):
    with TestClient(create_app(_settings(folder))) as c:
        sid = new_session(c)
        r = c.post(f"/api/sessions/{sid}/live", json={})
        assert r.status_code == 200, r.text
        port = r.json()["grpc_port"]
        assert r.json()["live"] and unquote(r.json()["live_viewer"]).endswith(f":{port}/proxy")
        assert _listening(port)
        step(c, sid, 2)
        assert c.delete(f"/api/sessions/{sid}/live").status_code == 204
        assert c.delete(f"/api/sessions/{sid}/live").status_code == 404
    deadline = time.monotonic() + 5
    while _listening(port) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _listening(port)


def test_the_bundled_web_viewer_is_served_offline(c):
    page = c.get("/rerun/")
    assert page.status_code == 200 and "re_viewer.js" in page.text and "text/html" in page.headers["content-type"]
    js = c.get("/rerun/re_viewer.js")
    assert js.status_code == 200 and "javascript" in js.headers["content-type"] and len(js.content) > 10_000
    assert c.get("/rerun/nope.js").status_code == 404
    assert c.get("/rerun/..%2Fapi%2Fhealth").status_code == 404
    assert c.get("/rerun?url=x", follow_redirects=False).headers["location"] == "/rerun/?url=x"


def test_without_the_viewer_there_is_no_live_following(tmp_path):
    with TestClient(create_app(_settings(tmp_path, rerun_viewer=False))) as c:
        sid = new_session(c)
        r = c.post(f"/api/sessions/{sid}/live", json={})
        assert r.status_code == 503 and "--no-rerun-viewer" in r.json()["detail"]
        assert c.get("/rerun/").status_code == 404
        assert c.post(f"/api/sessions/{sid}/recording", json={}).status_code == 201  # files still work


# ---------------------------------------------------------------------- the page, in a real browser
def test_the_page_records_and_lists_a_recording(tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    import shutil
    import threading

    import uvicorn

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (scripts/install.sh --dev)")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = create_app(_settings(tmp_path, port=port, start_playing=True))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 60
        while not server.started:
            assert time.monotonic() < deadline and thread.is_alive(), "the app server did not start"
            time.sleep(0.1)
        with playwright.sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=chromium,
                args=[
                    "--no-sandbox",
                    "--disable-background-networking",
                    "--disable-component-update",
                    "--no-first-run",
                ],
            )
            page = browser.new_page()
            page.goto(f"http://127.0.0.1:{port}/")
            page.wait_for_selector("#recordings:not([hidden])", timeout=30_000)
            page.fill("#recording-name", "from_the_page")
            page.click("#record")
            page.wait_for_function("document.getElementById('recording-status').innerText.includes('from_the_page')")
            page.click("#record")
            row = page.locator("#recordings-list tbody tr", has_text="from_the_page")
            row.locator("a", has_text="open in viewer").wait_for(timeout=15_000)
            assert row.locator("a", has_text="download").get_attribute("href") == "/api/recordings/from_the_page.rrd"
            browser.close()
    finally:
        server.should_exit = True
        thread.join(timeout=30)
    assert read_recording(tmp_path / "from_the_page.rrd").steps["ego"] >= 1
