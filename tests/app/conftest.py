"""Fixtures the app tests share: the app's ``settings``, a ``client`` on an app built from them, and ``c``.

A module that needs other settings overrides ``settings`` with its own module-scoped fixture; ``client``
and ``c`` then serve that module's app.
"""

from __future__ import annotations

import warnings

import pytest

with warnings.catch_warnings():  # starlette's TestClient asks for httpx2; httpx still works
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from app.main import create_app  # noqa: E402
from app.settings import ServerSettings  # noqa: E402


@pytest.fixture(scope="module")
def settings() -> ServerSettings:
    """Two sessions at the most, paused at the start, seed 0, frames at twice the room's size."""
    return ServerSettings(max_sessions=2, start_playing=False, seed=0, display_scale=2, idle_timeout_seconds=60)


@pytest.fixture(scope="module")
def client(settings: ServerSettings):
    """One TestClient per module on an app built from ``settings``, its lifespan started and stopped around it."""
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture
def c(client):
    """The module's shared client, with every session closed after the test."""
    yield client
    for s in client.get("/api/sessions").json()["sessions"]:
        client.delete(f"/api/sessions/{s['id']}")
