"""The viser 3D view: one viser server, and for each connected browser its own panel of its own sessions.

viser is not an ASGI app: one ``viser.ViserServer`` per app runs on a loopback port of its own (the lifespan
starts and closes it) and the app relays its page and socket under ``/viser/`` (:mod:`app.routes.viser_relay`).
Each browser that connects gets a :class:`~app.viser_panel.SessionPanel` drawn with its ``client.scene`` and
``client.gui``, which reach that browser only.  A panel shows and drives only the sessions it was granted:

* the relay admits a socket only with a ``viser`` ticket (``POST /api/viser/ticket``, which needs the sessions'
  tokens in ``X-Session-Token``) or the tokens themselves in that header (a script); it then calls :meth:`admit`
  with those sessions' ids and connects upstream with the one-time *grant key* it gets in its URL
  (``/?grant=<key>``: loopback only, never seen by the browser);
* when viser registers the client (its first camera message), :meth:`_on_connect` finds the key in the
  upstream connection's request path and builds the panel with that grant; a client that presents no grant
  (a direct connection to viser's loopback port) gets an empty panel.

So viser's dropdown lists no other session's id, and a GUI message from one client reaches only its own
panel's handles (viser routes a client's GUI messages to that client's GUI alone).  The panel's "New session"
button grants the new session to the panel that made it.

Threads: the sessions only set an event; the view's updater thread draws each panel's latest snapshot at most
``viser_max_hz`` times a second.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import logging
import secrets
import threading
import time
from collections.abc import Iterable
from urllib.parse import parse_qs, urlsplit

import viser

from app.insight.room_copy import RoomWorker
from app.sessions import Session, SessionManager
from app.settings import ServerSettings
from app.viser_guard import guard_viser
from app.viser_panel import NEWEST, SessionPanel  # noqa: F401 -- NEWEST: the dropdown's first entry
from env.config import EnvConfig
from env.physics import RoomPhysics

log = logging.getLogger(__name__)

POLL_SECONDS = 0.5  # how often each panel's list of granted sessions is read
GRANT_SECONDS = 30.0
"""How long a grant key waits for its client to register (viser counts a client after its first camera message)."""
GRANT_QUERY = "grant"
RELAYED_HOST = "127.0.0.1"
"""viser listens here only; the app relays its page and WebSocket under ``/viser/`` on the app's own port."""
RELAY_URL = "/viser/"


def upstream_path(server: viser.ViserServer, client_id: int) -> str | None:
    """The request path of the WebSocket viser knows as ``client_id`` (viser 1.1 keeps it in its infra server;
    None if that changed or the client left)."""
    try:
        connection = server._websock_server._live_connections.get(client_id)  # noqa: SLF001 -- viser==1.1.1 pinned
        return None if connection is None else connection.request.path
    except AttributeError:
        return None


class ViserView:
    """A viser server whose every client sees its own panel of its own sessions."""

    def __init__(
        self,
        manager: SessionManager,
        settings: ServerSettings,
        only_when_watched: bool = True,
        insight: RoomWorker | None = None,
    ) -> None:
        """Start the viser server and the updater thread; ``only_when_watched=False`` also draws the panels opened
        with :meth:`open_panel` (on the server itself: tests, no browser); ``insight``: the app's worker of room
        copies, on which the panels' imagination strips are drawn (None: a worker of the view's own)."""
        self.manager = manager
        self._own_insight = insight is None
        self.insight = RoomWorker() if insight is None else insight
        self.settings = settings
        self.only_when_watched = only_when_watched
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._closing = threading.Event()
        self._grants: dict[str, tuple[tuple[str, ...], float]] = {}  # grant key -> (session ids, deadline)
        self._panels: dict[object, SessionPanel] = {}  # viser client id (or a key of open_panel) -> its panel
        self._keys = itertools.count()
        self._physics: dict[EnvConfig, RoomPhysics] = {}
        # Loopback only: browsers reach it through the app's port (app.routes.viser_relay), so one port is open.
        guard_viser()  # Host and Origin checks on viser's page and WebSocket (app.viser_guard)
        # viser prints a start-up box naming its internal loopback port, which browsers never use (they reach it as
        # /viser/ on the app's own port, which python -m app prints): kept off the console.
        with contextlib.redirect_stdout(io.StringIO()):
            self.server = viser.ViserServer(
                host=RELAYED_HOST, port=settings.viser_port, label="Agent inspector", verbose=False
            )
        self.server.gui.configure_theme(control_width="large", show_share_button=False, show_logo=False)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        self._thread = threading.Thread(target=self._run, name="viser-view", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ public (any thread)
    @property
    def port(self) -> int:
        """The port viser is bound to (the one asked for, a free one for 0, or the next free one up)."""
        return self.server.get_port()

    def url(self) -> str:
        """viser's own server, reachable from this machine only (browsers use :data:`RELAY_URL` on the app's port)."""
        return f"http://{RELAYED_HOST}:{self.port}/"

    def admit(self, session_ids: Iterable[str]) -> str:
        """A one-time grant key for the next client that connects with it (``/?grant=<key>``): its panel may show
        and drive ``session_ids``."""
        key = secrets.token_urlsafe(24)
        now = time.monotonic()
        with self._lock:
            self._grants = {k: g for k, g in self._grants.items() if g[1] > now}
            self._grants[key] = (tuple(session_ids), now + GRANT_SECONDS)
        return key

    def upstream_url(self, session_ids: Iterable[str]) -> str:
        """viser's socket with a fresh grant key of ``session_ids`` (:meth:`admit`), for the relay to connect to."""
        return f"ws://{RELAYED_HOST}:{self.port}/?{GRANT_QUERY}={self.admit(session_ids)}"

    def panels(self, session_ids: Iterable[str] | None = None) -> list[SessionPanel]:
        """The open panels (those granted any of ``session_ids``, if given)."""
        with self._lock:
            panels = list(self._panels.values())
        if session_ids is None:
            return panels
        wanted = set(session_ids)
        return [p for p in panels if p.granted & wanted]

    def open_panel(self, session_ids: Iterable[str] = ()) -> SessionPanel:
        """A panel drawn on the server itself (seen by every client): for tests and drawing without a browser."""
        panel = SessionPanel(
            self.server, self.manager, self.settings, session_ids, self._wake.set, self._physics, self.insight
        )
        with self._lock:
            self._panels[f"server-{next(self._keys)}"] = panel
        self._wake.set()
        return panel

    def describe(self, session_ids: Iterable[str]) -> dict[str, object]:
        """A JSON summary for the API about the given sessions only: where viser is, and for each of them how many
        viser clients show it now (other sessions' ids and viewers are never named)."""
        ids = list(session_ids)
        panels = self.panels(ids)
        shown = {sid: sum(1 for p in panels if p.following is not None and p.following.id == sid) for sid in ids}
        return {
            "enabled": True,
            "port": self.port,
            "url": RELAY_URL,
            "direct_url": self.url(),
            "clients": len(panels),
            "shown": shown,
            "following": next((sid for sid, n in shown.items() if n), None),
            "pinned": any(p.pinned for p in panels),
        }

    def follow(self, session_id: str | None, presented: Iterable[str]) -> int:
        """Make every panel granted one of ``presented`` (the ids of sessions whose tokens the request carried)
        show ``session_id`` (one of them), or its newest granted session with None; how many panels changed."""
        panels = self.panels(presented)
        for panel in panels:
            try:
                panel.follow(session_id)
            except KeyError:  # that panel was not granted this session: it keeps what it shows
                continue
        self._wake.set()
        return len(panels)

    def close(self) -> None:
        """Stop the updater, let go of the sessions and stop viser (its port is free afterwards)."""
        self._closing.set()
        self._wake.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=10)
        with self._lock:
            panels, self._panels = list(self._panels.values()), {}
        for panel in panels:
            panel.close()
        self.server.stop()
        if self._own_insight:
            self.insight.close()

    # ------------------------------------------------------------------ viser's callbacks (its event loop / pool)
    def _take_grant(self, client_id: int) -> tuple[str, ...]:
        path = upstream_path(self.server, client_id) or ""
        key = (parse_qs(urlsplit(path).query).get(GRANT_QUERY) or [""])[0]
        with self._lock:
            ids, deadline = self._grants.pop(key, ((), 0.0))
        return ids if deadline > time.monotonic() else ()

    def _on_connect(self, client: viser.ClientHandle) -> None:
        granted = self._take_grant(client.client_id)
        try:
            panel = SessionPanel(
                client, self.manager, self.settings, granted, self._wake.set, self._physics, self.insight
            )
        except Exception:  # noqa: BLE001 -- a client whose panel cannot be built sees nothing; the server goes on
            log.exception("viser view: the panel of client %s could not be built", client.client_id)
            return
        with self._lock:
            if self._closing.is_set():
                return
            self._panels[client.client_id] = panel
        self._wake.set()

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            panel = self._panels.pop(client.client_id, None)
        if panel is not None:
            panel.close()

    # ------------------------------------------------------------------ the updater thread
    def _run(self) -> None:
        period = 1.0 / self.settings.viser_max_hz
        while not self._closing.is_set():
            self._wake.wait(POLL_SECONDS)
            self._wake.clear()
            if self._closing.is_set():
                return
            with self._lock:
                panels = list(self._panels.items())
            for key, panel in panels:
                on_server = isinstance(key, str)
                if on_server and self.only_when_watched and not self.server.get_clients():
                    continue
                try:
                    panel._sync_sessions()  # noqa: SLF001 -- the view owns its panels
                    shown: Session | None = panel.following
                    if shown is not None and not on_server:
                        shown.touch()  # a viser viewer keeps its session from being reaped
                    panel.refresh()
                except Exception:  # noqa: BLE001 -- a failed update is logged; the next step tries again
                    log.exception("viser view: update failed")
            self._closing.wait(period)  # at most viser_max_hz updates a second
