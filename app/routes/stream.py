"""``WebSocket /api/sessions/{id}/stream``: frames and live answers of one session.

Server to client, per new step: binary messages of one tag byte then a JPEG (:data:`EGO_TAG` for the upscaled
egocentric view, :data:`MAP_TAG` for the top-down map), then a JSON text update (step, reward, visits, playback
state, the suggested question and its ``suggested_level``, and the fields of :class:`app.schemas.AnswerUpdate` for
the client's question -- the probe's top 5, the ground truth, the question's ``level`` and ``no_answer`` -- with
the top answer's ``timeline``). Client to server: JSON text ``{"question": "..."}`` (or ``null`` to stop asking); a
valid question becomes the one the session follows (:mod:`app.live`), a refused one comes back as
``question_error`` in the next update. ``{"hd": true}`` adds the agent's camera rendered at display resolution
(:data:`EGO_HD_TAG`) beside the agent's own input after every step, ``{"knowledge": true}`` the update's
``knowledge`` (:mod:`app.knowledge`: what the probe reads about each object); both stay on until the client sends
``false`` or leaves. Each client has a bounded queue of updates: a slow client loses the oldest ones instead of
growing the server's memory. A session outlives its stream clients: it ends when deleted (the page deletes its own
as its tab closes), when idle for ``idle_timeout_seconds`` with no client, or past its lifetime, so a script may
open and close streams on a session it made. When the session ends (deleted, reaped, past its lifetime, or its
thread crashed) the server sends ``{"type": "closed", "reason": ...}`` and closes the socket (code 4410, or 1011
after a crash). The socket needs the session's token as the ``X-Session-Token`` header (a script), or a ticket as
the ``ticket`` query parameter (a browser, which cannot set headers on a WebSocket: ``POST
/api/sessions/{id}/ticket`` gives one, valid once for ``ticket_seconds``). The socket is accepted, then closed with
4401 without either (or with a ``?token=``: tokens stay out of URLs) or with a spent or expired ticket, 4403 for a
wrong token or another session's ticket, 4404 for an unknown or ended session, 4410 for a crashed one: a browser
sees these codes, not a refused handshake.

The timeline is sent incrementally: ``{"generation", "start", "points": [[step, answer, probability], ...]}`` holds
the points from index ``start`` on; ``start`` 0 replaces what the client had (a new question or episode, or an
update dropped for a slow client).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app.answers import answer_update
from app.deps import (
    TICKET_QUERY,
    TOKEN_HEADER,
    TOKEN_IN_URL,
    TOKEN_QUERY,
    Manager,
    SessionRefused,
    Settings,
    session_for,
    shown_id,
)
from app.live import LiveAnswers
from app.questions import QuestionRejected, TypedQuestion, check_question
from app.sessions import Session, SessionManager, Snapshot
from app.settings import ServerSettings

EGO_TAG = b"\x01"
MAP_TAG = b"\x02"
EGO_HD_TAG = b"\x03"
"""The agent's camera at display resolution (``hd_width`` wide), sent beside the agent's input to clients that ask."""
WANTS = {"hd": "hd", "knowledge": "knowledge"}
"""Client message keys that turn per-step extras on or off (``{"hd": true}``) -> the session's feature."""
log = logging.getLogger(__name__)
router = APIRouter(tags=["stream"])

Update = tuple[list[bytes], str]  # tagged frames, then the JSON text


class StreamClient:
    """One WebSocket client of a session: a producer of updates, a sender and a receiver of questions."""

    def __init__(self, websocket: WebSocket, session: Session, settings: ServerSettings) -> None:
        self.ws = websocket
        self.session = session
        self.settings = settings
        self.queue: asyncio.Queue[Update] = asyncio.Queue(maxsize=settings.stream_queue_size)
        self.wake = asyncio.Event()
        self.dropped = 0
        self.asked: TypedQuestion | None = None
        self.question_error: dict[str, Any] | None = None
        self._timeline_sent: tuple[int, int] | None = None  # (generation, points sent) of the session's timeline
        self._loop = asyncio.get_running_loop()
        self._ended = False
        self.wanted: set[str] = set()
        """The session features this client asked for (:data:`WANTS`)."""

    def _notify(self) -> None:
        """Called from the session thread after each step."""
        try:
            self._loop.call_soon_threadsafe(self.wake.set)
        except RuntimeError:  # the event loop has closed
            pass

    def _notify_end(self) -> None:
        """Called when the session thread ends (deleted, reaped or crashed): the stream ends too."""
        self._ended = True
        self._notify()

    async def run(self) -> None:
        """Stream until the client disconnects, a send fails or the session ends."""
        self.session.subscribe(self._notify)
        remove_hook = self.session.on_close(self._notify_end)
        self.wake.set()
        tasks = [asyncio.create_task(c) for c in (self._produce(), self._send(), self._receive())]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in done:
                if not task.cancelled() and task.exception() is not None:
                    exc = task.exception()
                    if not isinstance(exc, WebSocketDisconnect | RuntimeError):
                        log.warning("stream of session %s ended: %r", self.session.id, exc)
        finally:
            self.session.unsubscribe(self._notify)
            remove_hook()
            for feature in self.wanted:
                self.session.want(feature, False)
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def _produce(self) -> None:
        last_version = hd_version = -1  # the snapshot versions whose frames, and HD camera, this client has
        while True:
            await self.wake.wait()
            self.wake.clear()
            if self._ended or self.session.stopping:
                return
            snap = self.session.snapshot()
            fresh = snap.version != last_version
            last_version = snap.version
            if self.queue.full():  # drop the oldest update, never block the producer
                self.queue.get_nowait()
                self.dropped += 1
                self._timeline_sent = None  # its timeline points are lost: the next update resends them all
            text = await asyncio.to_thread(self._update_json, snap)
            frames = [EGO_TAG + snap.ego_jpeg, MAP_TAG + snap.map_jpeg] if fresh else []
            # Not only when fresh: a paused session renders the HD camera of the step it shows when a client asks,
            # and republishes that snapshot under the same version.
            if "hd" in self.wanted and snap.ego_hd_jpeg is not None and snap.version != hd_version:
                frames.append(EGO_HD_TAG + snap.ego_hd_jpeg)
                hd_version = snap.version
            self.queue.put_nowait((frames, text))

    def _update_json(self, snap: Snapshot) -> str:
        """The JSON update of ``snap`` with this client's answers (runs in a worker thread)."""
        status = self.session.status()
        asked = self.asked  # one read: the receiver may replace it meanwhile
        top, timeline = None, None
        if asked is not None:
            live = snap.live if snap.live is not None and snap.live.question == asked.text else None
            top = live.answers if live is not None else None
            timeline = self._timeline_update(live)
        update = {
            "type": "update",
            **{k: status[k] for k in ("id", "episode", "seed", "suggested_question", "playing", "speed")},
            # "level" is the answer's (the asked question's template), as in POST .../answer.
            "suggested_level": status["level"],
            "episode_steps": status["episode_steps"],
            "reward": snap.reward,
            "episode_return": snap.episode_return,
            "visits": snap.visits,
            "done": snap.done,
            **answer_update(self.session, asked, snap, top).model_dump(),
            "question_error": self.question_error,
            "timeline": timeline,
            "dropped": self.dropped,
            **{k: status[k] for k in ("auto_next", "next_episode_in", "driver")},
            "knowledge": snap.knowledge if "knowledge" in self.wanted else None,
        }
        return json.dumps(update)

    def _timeline_update(self, live: LiveAnswers | None) -> dict[str, Any] | None:
        """The timeline points this client has not had yet (all of them after a fresh start)."""
        if live is None:  # not this client's question (yet): whatever comes next is sent from the start
            self._timeline_sent = None
            return None
        sent = self._timeline_sent
        start = sent[1] if sent is not None and sent[0] == live.generation and sent[1] <= len(live.timeline) else 0
        self._timeline_sent = (live.generation, len(live.timeline))
        points = [[p.step, p.answer, p.probability] for p in live.timeline[start:]]
        return {"generation": live.generation, "start": start, "points": points}

    async def _send(self) -> None:
        while True:
            frames, text = await self.queue.get()
            for frame in frames:
                await self.ws.send_bytes(frame)
            await self.ws.send_text(text)

    async def _receive(self) -> None:
        while True:
            message = await self.ws.receive()
            if message["type"] == "websocket.disconnect":
                return
            self.session.touch()
            if message.get("text") is not None:
                self._on_message(message["text"])
                self.wake.set()

    def _on_message(self, text: str) -> None:
        """``{"question": ...}`` and/or ``{"hd": bool, "knowledge": bool}``: what this client asks for."""
        try:
            body = json.loads(text)
        except json.JSONDecodeError:
            body = None
        wants = {k: v for k, v in body.items() if k in WANTS} if isinstance(body, dict) else {}
        for key, on in wants.items():
            if isinstance(on, bool) and on != (WANTS[key] in self.wanted):
                (self.wanted.add if on else self.wanted.discard)(WANTS[key])
                self.session.want(WANTS[key], on)
        if not wants or "question" in body:
            self._set_question(body)

    def _set_question(self, body: object) -> None:
        if not isinstance(body, dict) or not isinstance(body.get("question", ""), str | None):
            self.question_error = {"message": 'send JSON like {"question": "What is the color of the chair?"}'}
            return
        question = body.get("question")
        previous = self.asked.text if self.asked is not None else None
        self.asked, self.question_error = None, None
        try:
            if question is None:
                return
            self.asked = check_question(question, self.session.agent.vocab, self.settings.max_question_chars)
            self.session.follow_question(self.asked)
        except QuestionRejected as e:
            self.question_error = e.detail()
        finally:
            if self.asked is None and previous is not None:
                self.session.unfollow_question(previous)


async def _release(manager: SessionManager, session: Session) -> None:
    """A client left: the session lives on (its idle time starts now) until deleted, reaped or past its lifetime."""
    session.stream_clients -= 1
    session.touch()


def _close_reason(text: str) -> str:
    """A WebSocket close reason: at most 123 bytes of UTF-8."""
    return text.encode()[:123].decode(errors="ignore")


def _ended(session: Session) -> tuple[int, str] | None:
    """The close code and reason of a session that has ended, None while it runs."""
    if session.error is not None:
        return 1011, f"session stopped after an error ({type(session.error).__name__}); start a new one"
    if session.stopping:
        return 4410, "session closed (deleted, idle or past its lifetime); start a new one"
    return None


def _stream_token(websocket: WebSocket, session_id: str, manager: SessionManager) -> str | None:
    """The token the socket presents: its header, or the session's own token for a stream ticket of it (spent)."""
    if TOKEN_QUERY in websocket.query_params:
        raise SessionRefused(401, TOKEN_IN_URL)
    header = websocket.headers.get(TOKEN_HEADER)
    ticket = websocket.query_params.get(TICKET_QUERY)
    if header or not ticket:
        return header
    try:
        session = manager.get(session_id)
    except KeyError:
        return None  # session_for answers 404 (the ticket stays unspent: it opened nothing)
    opened = websocket.app.state.tickets.redeem(ticket, "stream")
    if opened is None:
        raise SessionRefused(401, "that ticket is spent, expired or not a stream ticket; get a new one")
    if session_id not in opened:
        raise SessionRefused(403, f"that ticket is not one of session {shown_id(session_id)}")
    return session.token


@router.websocket("/api/sessions/{session_id}/stream")
async def stream_session(websocket: WebSocket, session_id: str, manager: Manager, settings: Settings) -> None:
    """Binary tagged JPEG frames and JSON updates of a session; needs its ``token`` (close codes 44xx say why)."""
    try:
        session = session_for(manager, session_id, _stream_token(websocket, session_id, manager))
    except SessionRefused as e:
        # Accepted first: a refused handshake reaches a browser as a bare failure (1006), a close code says why.
        await websocket.accept()
        await websocket.close(code=4000 + e.status, reason=_close_reason(e.message))
        return
    await websocket.accept()
    session.stream_clients += 1
    try:
        await StreamClient(websocket, session, settings).run()
    finally:
        ended = _ended(session)  # before the release, which closes the session when this was its last client
        await _release(manager, session)
        with contextlib.suppress(RuntimeError, OSError, WebSocketDisconnect):  # the client may have gone already
            if ended is not None:
                await websocket.send_text(json.dumps({"type": "closed", "reason": ended[1]}))
                await websocket.close(code=ended[0], reason=_close_reason(ended[1]))
            else:
                await websocket.close()
