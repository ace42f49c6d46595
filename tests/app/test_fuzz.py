"""Fuzzing the API from its own OpenAPI schema with schemathesis (issue 5, "Tests"): no request gets a 5xx.

Schemathesis drives the ASGI app in-process: it starts the app's lifespan at a test's first
request and shuts it down (joining every session thread) when the test ends.  Generated
session ids would only ever meet a 404, so every case on ``/api/sessions/{session_id}/...`` is
sent to a live session instead; sessions the cases create are closed after each one, so the
session limit's deliberate 503 ("busy") is never what a case meets.  Recordings go to a
temporary folder and rerun's servers take free ports.  The WebSocket route is not part of the OpenAPI
schema, so it is not fuzzed here (tests/app/test_api.py covers it).
"""

from __future__ import annotations

import os
import shutil
import tempfile

import pytest

schemathesis = pytest.importorskip("schemathesis")

from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.config import SchemathesisConfig  # noqa: E402

from app.agent import load_agents  # noqa: E402
from app.main import create_app  # noqa: E402
from app.settings import ServerSettings  # noqa: E402

RECORDINGS = tempfile.mkdtemp(prefix="fuzz-recordings-")
_SIDE_EFFECTS = {
    "recordings_dir": RECORDINGS,
    "rerun_grpc_port": 0,
    "rerun_viewer_cache": os.path.join(RECORDINGS, "viewer-cache"),
    "viser": False,
}
SETTINGS = ServerSettings(
    max_sessions=4,
    start_playing=False,
    seed=0,
    display_scale=1,
    compare=("cpca",),
    idle_timeout_seconds=600,
    allowed_hosts=("testserver",),  # the Host schemathesis sends in-process (the app refuses unknown names)
    **{k: v for k, v in _SIDE_EFFECTS.items() if k in ServerSettings.__dataclass_fields__},
)
APP = create_app(SETTINGS, load_agents(SETTINGS))  # agents loaded once, not at every test's lifespan
# Examples and random fuzzing only: the coverage phase's ~500 boundary cases (about 100 of them start rooms)
# take minutes here; run with it on (drop `phases`) after changing the API.
CONFIG = SchemathesisConfig.from_dict({"phases": {"coverage": {"enabled": False}}, "generation": {"max-examples": 5}})
schema = schemathesis.openapi.from_asgi("/openapi.json", APP, config=CONFIG)
HEALTH = schema["/api/health"]["GET"]


@pytest.fixture(scope="module", autouse=True)
def _remove_recordings():
    yield
    shutil.rmtree(RECORDINGS, ignore_errors=True)


def prepare(needs_session: bool) -> str | None:
    """Close the sessions earlier cases made (so the limit never answers busy); the live session's id if needed."""
    assert HEALTH.Case().call().status_code == 200  # starts the lifespan if this test has not yet
    manager = APP.state.manager
    sid = getattr(manager, "fuzz_session", None)
    for other in manager.list():
        if other.id != sid:
            manager.close(other.id)
    if needs_session and sid not in {s.id for s in manager.list()}:
        sid = manager.fuzz_session = manager.create(seed=1, level="color").id
    return sid


def test_the_schema_covers_the_api():
    paths = {op.path for op in (r.ok() for r in schema.get_all_operations())}
    assert {"/api/sessions", "/api/sessions/{session_id}/answer", "/api/compare", "/api/agents"} <= paths
    assert not any("stream" in p for p in paths)


@schema.parametrize()
@settings(max_examples=5, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_no_request_gets_a_server_error(case):
    needs_session = bool(case.path_parameters) and "session_id" in case.path_parameters
    sid = prepare(needs_session)
    if needs_session:  # the session's own token, so cases reach the route rather than the 401
        case.path_parameters["session_id"] = sid
        case.headers = {**(case.headers or {}), "X-Session-Token": APP.state.manager.get(sid).token}
    response = case.call()
    assert response.status_code < 500, f"{case.method} {case.formatted_path}: {response.status_code} {response.text}"
