"""Fixtures the app tests share: the app's ``settings``, a ``client`` on an app built from them, and ``c``.

A module that needs other settings overrides ``settings`` with its own module-scoped fixture; ``client``
and ``c`` then serve that module's app.  ``client`` is a :class:`tests.app.client.AppClient`: it sends
the token of every session it created, as the page does (``new_session`` creates one and returns its
id and token headers, for tests that send them explicitly).
"""

from __future__ import annotations

import os
import shutil

import pytest

from app.main import create_app
from app.settings import ServerSettings
from tests.app.client import AppClient, new_session  # noqa: F401 -- new_session: for the test modules

#: Chromium's flags for these machines: no sandbox as root, and nothing that reaches for the closed network.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update", "--no-first-run"]


def chromium_path() -> str:
    """Debian's chromium, which the browser tests drive (``scripts/install.sh --dev`` installs it).  Missing, the
    browser tests are skipped on a developer's machine and fail in CI (``CI`` set), where a skip would hide them."""
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        why = "Debian's chromium is not installed (bash scripts/install.sh --dev)"
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    return path


@pytest.fixture(scope="module")
def browser():
    """One headless chromium per test module, driven by Playwright (no browser download)."""
    try:
        from playwright import sync_api
    except ImportError:
        if os.environ.get("CI"):
            pytest.fail("playwright is not installed (bash scripts/install.sh --dev)")
        pytest.skip("playwright is not installed (bash scripts/install.sh --dev)")
    path = chromium_path()
    with sync_api.sync_playwright() as p:
        launched = p.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
        yield launched
        launched.close()


@pytest.fixture(scope="module")
def settings() -> ServerSettings:
    """Two sessions at the most, paused at the start, seed 0, frames at twice the room's size."""
    return ServerSettings(max_sessions=2, start_playing=False, seed=0, display_scale=2, idle_timeout_seconds=60)


@pytest.fixture(scope="module")
def client(settings: ServerSettings):
    """One AppClient per module on an app built from ``settings``, its lifespan started and stopped around it."""
    with AppClient(create_app(settings)) as c:
        yield c


@pytest.fixture
def c(client):
    """The module's shared client, with every session closed after the test (its own and any other)."""
    yield client
    manager = client.app.state.manager
    for s in manager.list():
        manager.close(s.id)
    client.tokens.clear()
