"""rerun recordings (issue 5, "rerun"): files that read back, the CLI, the API, names that cannot escape the folder.

Tiny episodes of the cpu room (a few steps); the ``.rrd`` files are read back with rerun's own
reader (``rerun.chunk.RrdReader``, through :func:`app.recording.read_recording`).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote

import pytest
import rerun as rr
import rerun_bindings

from app.agent import load_inspected_agent  # noqa: E402
from app.main import create_app  # noqa: E402
from app.paths import UnsafeNameError, safe_child  # noqa: E402
from app.record import main  # noqa: E402
from app.recording import ENTITIES, read_recording  # noqa: E402
from app.recording_service import RecordingService  # noqa: E402
from app.rerun_viewer import (  # noqa: E402
    MANIFEST,
    ViewerFetchError,
    default_cache_dir,
    download_viewer,
    read_manifest,
    references,
)
from app.sessions import Session  # noqa: E402
from app.settings import ServerSettings  # noqa: E402
from tests.app.client import AppClient as TestClient  # sends each session's token, as the page does

QUESTION = "what is the color of the chair"


def _settings(folder: Path, **overrides) -> ServerSettings:
    base = dict(
        max_sessions=3, start_playing=False, seed=0, display_scale=1, idle_timeout_seconds=60,
        recordings_dir=str(folder), rerun_grpc_port=0,
        rerun_viewer_cache=str(folder.with_name(folder.name + "-viewer")),  # never the user's ~/.cache
    )  # fmt: skip
    return ServerSettings(**{**base, **overrides})


@pytest.fixture(autouse=True)
def _no_web_viewer_server_in_this_process(monkeypatch):
    """rerun's web-viewer server binds every interface for good: only the fetch subprocess may start it."""

    def refuse(*args, **kwargs):
        raise AssertionError("rerun's web-viewer server was started in the app's process")

    monkeypatch.setattr(rr, "start_web_viewer_server", refuse)
    monkeypatch.setattr(rerun_bindings, "start_web_viewer_server", refuse)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("recordings")


@pytest.fixture(scope="module")
def settings(folder) -> ServerSettings:
    return _settings(folder)


def new_session(c, **body) -> str:
    r = c.post("/api/sessions", json={"seed": 3, "level": "color", **body})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def step(c, session_id: str, n: int, headers: dict | None = None) -> None:
    for _ in range(n):
        r = c.post(f"/api/sessions/{session_id}/control", json={"action": "step"}, headers=headers)
        assert r.status_code == 200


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
    flags = ["--seed", "2", "--question", QUESTION, "--out", str(out), "--steps", "4", "--level", "color"]
    main([*flags, "--untrained"])
    assert "untrained" in capsys.readouterr().out
    contents = read_recording(out)
    assert contents.steps["ego"] == 5 and contents.steps["answers/top"] == 5
    assert json.loads(out.with_suffix(".json").read_text())["question"] == QUESTION
    with pytest.raises(SystemExit) as exit_:  # exists, no --overwrite
        main(["--question", QUESTION, "--out", str(out), "--steps", "1"])
    assert exit_.value.code == 2
    assert "--overwrite" in capsys.readouterr().err


def test_cli_refuses_a_bad_question_with_the_apis_message(tmp_path, capsys):
    out = tmp_path / "bad.rrd"
    with pytest.raises(SystemExit) as exit_:
        main(["--question", "what is the colr of the chiar", "--out", str(out)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "colr" in err and "did you mean 'chair'" in err and not out.exists()


@pytest.mark.parametrize("out", ["x.txt", "a.b.rrd", "-x.rrd"])
def test_cli_refuses_a_bad_out_name(tmp_path, out):
    with pytest.raises(SystemExit):
        main(["--question", QUESTION, "--out", str(tmp_path / out)])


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
    assert entry["owned"] and not entry["published"]
    assert entry["url"].startswith("/api/recordings/api_1.rrd?expires=") and "&key=" in entry["url"]
    assert unquote(entry["viewer"]).endswith(entry["url"]) and entry["viewer"].startswith("/rerun/?url=")
    download = c.get(entry["url"])
    assert download.status_code == 200 and download.content == (folder / "api_1.rrd").read_bytes()
    assert c.post(f"/api/sessions/{sid}/recording", json={"name": "api_1"}).status_code == 409  # name taken
    assert c.delete("/api/recordings/api_1.rrd").status_code == 204
    assert not (folder / "api_1.rrd").exists() and not (folder / "api_1.json").exists()
    assert "api_1" not in {r["name"] for r in c.get("/api/recordings").json()["recordings"]}


def _with_token(c) -> tuple[str, dict]:
    r = c.post("/api/sessions", json={"seed": 3, "level": "color"})
    assert r.status_code == 201, r.text
    return r.json()["id"], {"X-Session-Token": r.json()["token"]}


def _finished_recording(c, name: str) -> tuple[str, dict]:
    sid, headers = _with_token(c)
    assert c.post(f"/api/sessions/{sid}/recording", json={"name": name}, headers=headers).status_code == 201
    step(c, sid, 1, headers)
    assert c.delete(f"/api/sessions/{sid}/recording", headers=headers).status_code == 200
    return sid, headers


def test_a_recording_is_its_sessions_until_published(client, folder):
    """Another visitor neither lists, downloads nor deletes an unpublished recording; once published it reads it
    by its plain link and still cannot delete it; the owner's signed link works without a token, a forged one not."""
    client.send_tokens = False  # each request below says whose it is
    try:
        _, mine = _finished_recording(client, "owned_1")
        _, theirs = _with_token(client)
        names = lambda headers: {r["name"] for r in client.get("/api/recordings", headers=headers).json()["recordings"]}  # noqa: E731
        assert "owned_1" in names(mine) and "owned_1" not in names(theirs) and "owned_1" not in names({})
        assert client.get("/api/recordings/owned_1.rrd", headers=theirs).status_code == 404  # as a missing one
        assert client.delete("/api/recordings/owned_1.rrd", headers=theirs).status_code == 404
        assert client.post("/api/recordings/owned_1/publish", headers=theirs).status_code == 404
        assert client.get("/api/recordings/owned_1.rrd", headers=mine).status_code == 200
        signed = next(r for r in client.get("/api/recordings", headers=mine).json()["recordings"] if r["owned"])["url"]
        assert client.get(signed).status_code == 200  # a plain <a href> or rerun's viewer: no header
        forged = signed[: -len("0000")] + "0000" if not signed.endswith("0000") else signed[:-4] + "1111"
        assert client.get(forged).status_code == 404
        expired = signed.replace("expires=", "expires=1")  # another expiry: the key no longer matches
        assert client.get(expired).status_code == 404
        published = client.post("/api/recordings/owned_1/publish", headers=mine)
        assert published.status_code == 200 and published.json()["published"]
        assert "owned_1" in names(theirs) and "owned_1" in names({})
        assert client.get("/api/recordings/owned_1.rrd").status_code == 200  # its plain link, by anyone
        r = client.delete("/api/recordings/owned_1.rrd", headers=theirs)
        assert r.status_code == 403 and "published by another session" in r.json()["detail"]
        assert client.delete("/api/recordings/owned_1.rrd", headers=mine).status_code == 204
    finally:
        client.send_tokens = True


def test_a_file_without_an_owner_is_listed_to_all_and_deleted_by_none(c, folder):
    """What ``python -m app.record`` writes into the folder: read by anyone, changed through no session."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "from_cli.rrd").write_bytes(b"RRF2")
    listed = {r["name"]: r for r in c.get("/api/recordings").json()["recordings"]}
    assert listed["from_cli"]["published"] and not listed["from_cli"]["owned"]
    assert c.delete("/api/recordings/from_cli.rrd").status_code == 403
    (folder / "from_cli.rrd").unlink()


def test_the_quota_holds_per_owner(folder):
    with TestClient(create_app(_settings(folder, max_recordings_per_owner=1))) as c:
        sid, headers = _finished_recording(c, "quota_1")
        r = c.post(f"/api/sessions/{sid}/recording", json={"name": "quota_2"}, headers=headers)
        assert r.status_code == 409 and "1 of its 1 recordings" in r.json()["detail"]
        other = new_session(c)
        assert c.post(f"/api/sessions/{other}/recording", json={"name": "quota_3"}).status_code == 201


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


def test_a_session_outlives_its_stream_and_its_deletion_finishes_the_recording(c, folder):
    sid = new_session(c)
    c.post(f"/api/sessions/{sid}/recording", json={"name": "disconnected"})
    with c.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        ws.receive()
        step(c, sid, 1)
    assert c.get(f"/api/sessions/{sid}").status_code == 200  # a session outlives its stream clients
    assert c.delete(f"/api/sessions/{sid}").status_code == 204  # as the page's closing tab does
    assert _wait_listed(c, "disconnected")["steps"] == 2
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
        # The viewer follows through the app's own port (app.routes.rerun_relay), not the gRPC port.
        assert r.json()["live"] and unquote(r.json()["live_viewer"]).endswith("=rerun+http://127.0.0.1/proxy")
        assert _listening(port)
        step(c, sid, 2)
        assert c.delete(f"/api/sessions/{sid}/live").status_code == 204
        assert c.delete(f"/api/sessions/{sid}/live").status_code == 404
    deadline = time.monotonic() + 5
    while _listening(port) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _listening(port)


def test_without_the_viewer_there_is_no_live_following(tmp_path):
    with TestClient(create_app(_settings(tmp_path, rerun_viewer=False))) as c:
        sid = new_session(c)
        r = c.post(f"/api/sessions/{sid}/live", json={})
        assert r.status_code == 503 and "--no-rerun-viewer" in r.json()["detail"]
        assert c.get("/rerun/").status_code == 404
        assert c.post(f"/api/sessions/{sid}/recording", json={}).status_code == 201  # files still work


# ---------------------------------------------------------------------- rerun's web viewer, from its cache
FAKE_VIEWER = {  # index.html -> a.js -> b.wasm, and a style sheet -> an image; b_bg.js is a name the server lacks
    "index.html": b'<html><head><link rel="icon" href="favicon.ico"><link rel="stylesheet" href="style.css">'
    b'<link href="https://fonts.example/css2?family=x.css" rel="stylesheet"></head>'
    b'<body><script src="a.js"></script></body></html>',
    "a.js": b'fetch("./b.wasm"); const imports = {"./b_bg.js": {}}; load("../up.js", "/abs.js", "sub/c.js");',
    "b.wasm": b"\0asm\x01\0\0\0",
    "style.css": b'body { background: url("bg.png"); }',
    "bg.png": b"\x89PNG not really",
    "favicon.ico": b"not an icon either",
}
MEDIA = {
    "index.html": "text/html",
    "a.js": "text/javascript",
    "b.wasm": "application/wasm",
    "style.css": "text/css",
    "bg.png": "image/png",
    "favicon.ico": "image/x-icon",
}


@pytest.fixture(scope="module")
def fake_viewer():
    """A tiny HTTP server in place of rerun's (every file ``text/plain``: the app picks its own types)."""
    requested: list[str] = []

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self):
            requested.append(self.path)
            body = FAKE_VIEWER.get("index.html" if self.path == "/" else self.path.lstrip("/"))
            self.send_response(404 if body is None else 200)
            self.send_header("Content-Type", "text/plain")
            self.end_headers()
            self.wfile.write(body or b"not found")

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}", requested
    server.shutdown()
    server.server_close()


def test_references_are_the_plain_relative_names_a_file_names():
    assert references(FAKE_VIEWER["index.html"].decode()) == {"favicon.ico", "style.css", "a.js"}
    assert references(FAKE_VIEWER["a.js"].decode()) == {"b.wasm", "b_bg.js"}  # not ../up.js, /abs.js, sub/c.js
    assert references(FAKE_VIEWER["style.css"].decode()) == {"bg.png"}


def test_the_viewer_is_downloaded_through_its_references_into_a_complete_cache(fake_viewer, tmp_path):
    url, requested = fake_viewer
    manifest = download_viewer(url, tmp_path / "cache")
    assert manifest["files"] == {name: len(body) for name, body in FAKE_VIEWER.items()}
    assert manifest["not_found"] == ["b_bg.js"] and manifest["rerun_version"] == rr.__version__
    for name, body in FAKE_VIEWER.items():
        assert (tmp_path / "cache" / name).read_bytes() == body
    assert read_manifest(tmp_path / "cache") == manifest
    assert os.listdir(tmp_path) == ["cache"]  # the temporary folder was renamed, nothing left beside
    assert not {"/up.js", "/abs.js", "/sub/c.js", "/../up.js"} & set(requested)
    # a cache of another rerun version is replaced as a whole
    stale = json.loads((tmp_path / "cache" / MANIFEST).read_text())
    (tmp_path / "cache" / MANIFEST).write_text(json.dumps({**stale, "rerun_version": "0.1.0"}))
    (tmp_path / "cache" / "old.js").write_text("from the old version")
    assert read_manifest(tmp_path / "cache") is None
    download_viewer(url, tmp_path / "cache")
    assert read_manifest(tmp_path / "cache") is not None and not (tmp_path / "cache" / "old.js").exists()
    assert os.listdir(tmp_path) == ["cache"]


def test_a_folder_that_is_not_a_viewer_cache_is_left_alone(fake_viewer, tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(ViewerFetchError, match="is not a rerun viewer cache.*--rerun-viewer-cache"):
        download_viewer(fake_viewer[0], tmp_path / "mine")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me" and os.listdir(tmp_path) == ["mine"]
    with pytest.raises(ViewerFetchError, match="not found"):  # a server without an index.html
        download_viewer(fake_viewer[0] + "/nothing", tmp_path / "other")


@pytest.fixture(scope="module")
def viewer_client(fake_viewer, tmp_path_factory):
    """An app whose viewer cache was filled from the fake server."""
    root = tmp_path_factory.mktemp("viewer")
    download_viewer(fake_viewer[0], root / "cache")
    (root / "cache" / "stray.js").write_text("in the folder but not in the manifest")
    with TestClient(create_app(_settings(root / "recordings", rerun_viewer_cache=str(root / "cache")))) as c:
        yield c


def test_cached_viewer_files_are_served_with_their_media_types(viewer_client, monkeypatch):
    def no_fetch(*args, **kwargs):
        raise AssertionError("a complete cache was fetched again")

    monkeypatch.setattr(subprocess, "run", no_fetch)
    for name, media_type in MEDIA.items():
        r = viewer_client.get(f"/rerun/{name}")
        assert r.status_code == 200 and r.content == FAKE_VIEWER[name], name
        assert r.headers["content-type"].split(";")[0] == media_type, (name, r.headers["content-type"])
    page = viewer_client.get("/rerun/?url=http%3A%2F%2Fx%2Fa.rrd")
    assert page.status_code == 200 and page.content == FAKE_VIEWER["index.html"]
    location = viewer_client.get("/rerun?url=x", follow_redirects=False).headers["location"]
    assert location == "/rerun/?url=x"


@pytest.mark.parametrize(
    "name", ["nope.js", "b_bg.js", "stray.js", MANIFEST, "..%2Fapi%2Fhealth", "%2E%2E", "a%2Fb.js", "%2Fetc%2Fpasswd"]
)
def test_names_that_are_not_the_viewers_files_are_404(viewer_client, name):
    r = viewer_client.get(f"/rerun/{name}")
    assert r.status_code == 404 and "has no file" in r.json()["detail"], (name, r.status_code, r.text)


def test_a_failed_fetch_answers_503_and_says_why(tmp_path, monkeypatch):
    (tmp_path / "a_file").write_text("a cache cannot be made below a file")
    calls = []
    real_run = subprocess.run
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: calls.append(a) or real_run(*a, **k))
    with TestClient(create_app(_settings(tmp_path, rerun_viewer_cache=str(tmp_path / "a_file" / "viewer")))) as c:
        first = c.get("/rerun/")
        assert first.status_code == 503, first.text
        detail = first.json()["detail"]
        assert "fetching rerun's web viewer into" in detail and "cannot write the viewer cache" in detail, detail
        again = c.get("/rerun/re_viewer.js")
        assert again.status_code == 503 and again.json()["detail"] == detail
    assert len(calls) == 1 and calls[0][0][1:4] == ["-m", "app.rerun_viewer", "--fetch"]  # not retried at once


def test_the_real_viewer_is_fetched_by_a_subprocess_and_served_from_the_cache(tmp_path):
    """rerun's 43 MB viewer, fetched in about 1.5 s (the autouse fixture forbids the server in this process)."""
    cache = tmp_path / "viewer"
    with TestClient(create_app(_settings(tmp_path / "recordings", rerun_viewer_cache=str(cache)))) as c:
        page = c.get("/rerun/")
        assert page.status_code == 200, page.text
        assert "re_viewer.js" in page.text and page.headers["content-type"].startswith("text/html")
        js = c.get("/rerun/re_viewer.js")
        assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
        wasm = c.get("/rerun/re_viewer_bg.wasm")
        assert wasm.status_code == 200 and wasm.headers["content-type"] == "application/wasm"
        assert wasm.content[:4] == b"\0asm" and len(wasm.content) > 10_000_000
    manifest = read_manifest(cache)
    assert {"index.html", "re_viewer.js", "re_viewer_bg.wasm"} <= set(manifest["files"])
    assert os.listdir(tmp_path) == ["viewer"]  # no temporary folder left beside it


def test_the_default_cache_is_per_user_and_per_rerun_version(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == tmp_path / "probing-emergent-semantics" / f"rerun-viewer-{rr.__version__}"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir().parent == Path.home() / ".cache" / "probing-emergent-semantics"
    with pytest.raises(ValueError, match="rerun_viewer_cache"):
        ServerSettings(rerun_viewer_cache=" ")


# ---------------------------------------------------------------------- the page, in a real browser
def test_the_page_records_and_lists_a_recording(tmp_path, browser):
    import threading

    import uvicorn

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
        page = browser.new_page(bypass_csp=True)  # Playwright's wait_for_function evaluates strings
        try:
            page.goto(f"http://127.0.0.1:{port}/")
            page.wait_for_selector("#recordings:not([hidden])", timeout=30_000)
            page.fill("#recording-name", "from_the_page")
            page.click("#record")
            page.wait_for_function("document.getElementById('recording-status').innerText.includes('from_the_page')")
            page.click("#record")
            row = page.locator("#recordings-list tbody tr", has_text="from_the_page")
            row.locator("a", has_text="open in viewer").wait_for(timeout=15_000)
            href = row.locator("a", has_text="download").get_attribute("href")
            assert href.startswith("/api/recordings/from_the_page.rrd?expires=")  # the owner's signed link
        finally:
            page.close()
    finally:
        server.should_exit = True
        thread.join(timeout=30)
    assert read_recording(tmp_path / "from_the_page.rrd").steps["ego"] >= 1


def test_cli_records_the_shipped_agent_unless_told_otherwise(monkeypatch, tmp_path):
    import app.settings
    from app.record import parse_args

    shipped = tmp_path / "simcore_cpu"
    shipped.mkdir()
    (shipped / "model.safetensors").write_bytes(b"")
    monkeypatch.setattr(app.settings, "DEFAULT_CHECKPOINT", shipped)
    base = ["--question", QUESTION, "--out", str(tmp_path / "x.rrd")]
    assert parse_args(base).checkpoint == str(shipped)
    assert parse_args([*base, "--untrained"]).checkpoint is None
    with pytest.raises(SystemExit):
        parse_args([*base, "--untrained", "--checkpoint", "elsewhere"])
