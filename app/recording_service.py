"""Recording sessions from the server: the recordings folder and each session's recorders.

A :class:`RecordingService` (``app.state.recordings``) starts and stops, per session, one file
recording (``<recordings_dir>/<name>.rrd``) and one live stream to a gRPC server of the session's own.
Both are :class:`~app.recording.EpisodeRecorder` s fed by a listener on the session thread: a
new snapshot is logged as a step (with the objects' visible pixels from a segmentation render
done right there, where the room's GL context lives); a re-published snapshot (the followed
question changed) re-logs the answers.  The question answered is the one the session follows
(what the page's user types), else the recording's own, else the episode's suggested one.

A recording belongs to the session that made it (its *owner*: a hash of the session's token, kept in the summary):
only a request that presents that token lists it, downloads it (through a signed link that lapses after
:data:`LINK_SECONDS`, so that a plain ``<a href>`` and rerun's viewer can fetch it), publishes it or deletes it.
A published recording is listed to everyone and readable by its plain link, never deletable but by its owner.  A
file without an owner (written by ``python -m app.record``, or before recordings had owners) counts as published.
The quota holds per owner (``max_recordings_per_owner``) and for the folder (``max_recordings``,
``max_recordings_bytes``).

Every recording ends cleanly: on request, after ``max_recording_steps``, or when its session
ends for any reason (deleted, reaped, its last stream client gone, server shutdown) through
:meth:`~app.sessions.Session.on_close`.  A finished file gets a ``<name>.json`` summary
beside it.  Names come only through :func:`app.paths.safe_child`.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import hmac
import json
import logging
import os
import secrets
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import rerun as rr

from app.paths import UnsafeNameError, check_name, safe_child
from app.questions import TypedQuestion
from app.recording import EpisodeRecorder, count_steps, visible_pixels
from app.rerun_viewer import RerunViewer
from app.sessions import Session
from app.settings import ServerSettings

log = logging.getLogger(__name__)
SUFFIX = ".rrd"
LINK_SECONDS = 600
"""How long a signed download link of an unpublished recording stays valid."""


def owner_key(token: str) -> str:
    """The owner a session token stands for, as the summary keeps it (the token itself is never written)."""
    return hashlib.sha256(token.encode()).hexdigest()[:32]


def owners_of(tokens: Iterable[str]) -> frozenset[str]:
    """The owners a request's session tokens stand for."""
    return frozenset(owner_key(t) for t in tokens if t)


class RecordingForbidden(PermissionError):
    """The recording is readable by this request but not its to change (a published recording of another)."""


class RecordingConflict(RuntimeError):
    """The request clashes with the current state (already recording, name taken, still being written)."""


class RecordingQuotaError(RuntimeError):
    """The recordings folder holds ``max_recordings`` files or ``max_recordings_bytes`` already."""


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def write_summary(path: Path, recorder: EpisodeRecorder, **extra: object) -> None:
    """The ``<name>.json`` beside a finished ``<name>.rrd``: steps, agent and question, for the list."""
    summary = {"name": recorder.name, "steps": recorder.steps, "agent": recorder.agent.name, **extra}
    summary["rerun_sdk"] = rr.__version__
    path.with_suffix(".json").write_text(json.dumps(summary, indent=1))


@dataclass
class SessionRecorders:
    """The recorders of one session and the question the recording answers when the session follows none."""

    session: Session
    question: TypedQuestion | None = None
    file: EpisodeRecorder | None = None
    live: EpisodeRecorder | None = None
    live_pass: str | None = None
    """The secret that lets a browser read the live stream (:meth:`RecordingService.live_session_of`)."""
    started: str = field(default_factory=_now)
    listener: Callable[[], None] | None = None

    @property
    def owner(self) -> str:
        return owner_key(self.session.token)

    def active(self) -> list[EpisodeRecorder]:
        return [r for r in (self.file, self.live) if r is not None]


class RecordingService:
    """Recordings of the server's sessions, the recordings folder, and the rerun viewer they open in."""

    def __init__(self, settings: ServerSettings, viewer: RerunViewer | None = None) -> None:
        self.settings = settings
        self.folder = Path(settings.recordings_dir)
        self.viewer = viewer or RerunViewer(
            # The gRPC server listens on loopback only: browsers follow through the app's port (app.routes.rerun_relay).
            settings.rerun_viewer,
            "127.0.0.1",
            settings.rerun_grpc_port,
            settings.port,
            settings.rerun_viewer_cache,
        )
        self._lock = threading.RLock()
        self._by_session: dict[str, SessionRecorders] = {}
        self._hooked: set[str] = set()  # sessions whose end already stops their recordings
        self._finishing: list[EpisodeRecorder] = []  # stopped, footer and summary not yet written
        self._owner_of_writing: dict[str, str] = {}  # recording name -> owner, while it is being written
        self._link_secret = secrets.token_bytes(32)  # signs download links; a restart voids the old ones
        self._live_passes: dict[str, str] = {}  # live pass -> session id, while the session is followed live

    # ------------------------------------------------------------------ per session
    def start(self, session: Session, name: str | None = None, question: TypedQuestion | None = None) -> dict:
        """Record ``session`` to ``<name>.rrd`` (a name from the time and a random suffix if none)."""
        stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        # The folder's list is everyone's: a default name carries no session id.
        name = check_name(name or f"recording-{stamp}-{secrets.token_hex(3)}", "recording name")
        path = safe_child(self.folder, name, SUFFIX, "recording name")
        with self._lock:
            current = self._by_session.get(session.id)
            if current is not None and current.file is not None:
                raise RecordingConflict(
                    f"session {session.id} is already recording to {current.file.name!r}; stop it first"
                )
            if path.exists() or self.in_progress(name) is not None:
                raise RecordingConflict(f"a recording named {name!r} exists; choose another name or delete it")
            self._check_quota(owner_key(session.token))
            self.folder.mkdir(parents=True, exist_ok=True)
            recorder = EpisodeRecorder(session.agent, name, name, path=path, jpeg_quality=self.settings.jpeg_quality)
            entry = self._entry(session)
            if question is not None:
                entry.question = question
            entry.file, entry.started = recorder, _now()
            self._owner_of_writing[name] = entry.owner
        self._log_now(entry, recorder)
        self._finish_if_ended(session)
        return self.status(session.id)

    def stop(self, session_id: str) -> dict | None:
        """Finish the session's file recording; its summary, or None if it was not recording."""
        with self._lock:
            entry = self._by_session.get(session_id)
            recorder = entry.file if entry else None
            if recorder is None:
                return None
            entry.file = None
            self._finishing.append(recorder)  # still listed as being written until its summary exists
            self._forget_if_idle(entry)
        try:
            recorder.close()
            extra = {"session": session_id, "question": recorder.question, "created": entry.started}
            write_summary(recorder.path, recorder, **extra, finished=_now(), owner=entry.owner, published=False)
        finally:
            with self._lock:
                self._finishing.remove(recorder)
                self._owner_of_writing.pop(recorder.name, None)
        return self.describe(recorder.name, frozenset({entry.owner}))

    def follow_live(self, session: Session, question: TypedQuestion | None = None) -> dict:
        """Stream ``session`` to a gRPC server of its own (started on first use)."""
        url = self.viewer.serve_live(session.id)
        with self._lock:
            entry = self._entry(session)
            if question is not None:
                entry.question = question
            recorder = None
            if entry.live is None:
                recorder = entry.live = EpisodeRecorder(
                    session.agent,
                    f"{session.id}-live-{dt.datetime.now():%Y%m%d-%H%M%S}",
                    f"session {session.id} (live)",
                    grpc_url=url,
                    jpeg_quality=self.settings.jpeg_quality,
                )
                entry.live_pass = secrets.token_urlsafe(32)
                self._live_passes[entry.live_pass] = session.id
        if recorder is not None:
            self._log_now(entry, recorder)
            self._finish_if_ended(session)
        return self.status(session.id)

    def unfollow_live(self, session_id: str) -> bool:
        """Stop streaming the session live; False if it was not."""
        with self._lock:
            entry = self._by_session.get(session_id)
            recorder = entry.live if entry else None
            if recorder is None:
                return False
            entry.live = None
            self._live_passes.pop(entry.live_pass or "", None)
            entry.live_pass = None
            self._forget_if_idle(entry)
        recorder.close()
        self.viewer.stop_live(session_id)
        return True

    def live_pass(self, session_id: str) -> str | None:
        """The secret a browser presents (as a cookie) to read the session's live stream; None if not followed."""
        with self._lock:
            entry = self._by_session.get(session_id)
            return entry.live_pass if entry is not None else None

    def live_session_of(self, live_pass: str | None) -> str | None:
        """The id of the session followed live whose pass this is, else None."""
        if not live_pass:
            return None
        with self._lock:
            return self._live_passes.get(live_pass)

    def status(self, session_id: str) -> dict:
        """What the session records now."""
        with self._lock:
            entry = self._by_session.get(session_id)
            file, live = (entry.file, entry.live) if entry else (None, None)
        return {
            "session": session_id,
            "recording": None if file is None else {"name": file.name, "steps": file.steps, "url": _url(file.name)},
            "live": live is not None,
            "grpc_port": self.viewer.live_port(session_id) if live is not None else None,
        }

    def _entry(self, session: Session) -> SessionRecorders:
        entry = self._by_session.get(session.id)
        if entry is None:
            entry = self._by_session[session.id] = SessionRecorders(session)
            entry.listener = lambda: self._on_snapshot(entry)
            session.subscribe(entry.listener)
            if session.id not in self._hooked:
                self._hooked.add(session.id)
                session.on_close(lambda: self._on_session_end(session.id, ended=True))
        return entry

    def _finish_if_ended(self, session: Session) -> None:
        # A session whose thread ended before the recorder was attached would never call its close hook again.
        if not session.alive:
            self._on_session_end(session.id)

    def _forget_if_idle(self, entry: SessionRecorders) -> None:
        if not entry.active() and self._by_session.get(entry.session.id) is entry:
            del self._by_session[entry.session.id]
            entry.session.unsubscribe(entry.listener)

    def _question_for(self, entry: SessionRecorders) -> TypedQuestion | None:
        followed = entry.session.question.followed
        return followed if followed is not None else entry.question

    def _log_now(self, entry: SessionRecorders, recorder: EpisodeRecorder) -> None:
        """The current snapshot as the recording's first step (no visibility: the GL context is elsewhere)."""
        recorder.set_question(self._question_for(entry))
        recorder.log_step(entry.session.snapshot())

    def _on_snapshot(self, entry: SessionRecorders) -> None:
        """Listener on the session thread: log a new step, or the answers to a changed question."""
        with self._lock:
            if self._by_session.get(entry.session.id) is not entry:
                return
            recorders = entry.active()
        if not recorders:
            return
        try:
            snap = entry.session.snapshot()
            question = self._question_for(entry)
            for r in recorders:
                if r.question_text != (None if question is None else question.text):
                    r.set_question(question)
            if any(r.is_new(snap) for r in recorders):
                visible = visible_pixels(entry.session.room)
                for r in recorders:
                    r.log_step(snap, visible)
        except Exception:  # never let a recorder stop the session: drop the recording instead
            log.exception("recording of session %s failed; stopping it", entry.session.id)
            self._on_session_end(entry.session.id)
            return
        if entry.file is not None and entry.file.steps >= self.settings.max_recording_steps:
            self.stop(entry.session.id)

    def _on_session_end(self, session_id: str, ended: bool = False) -> None:
        self.stop(session_id)
        self.unfollow_live(session_id)
        if ended:
            with self._lock:
                self._hooked.discard(session_id)

    # ------------------------------------------------------------------ the folder
    def _check_quota(self, owner: str) -> None:
        """RecordingQuotaError if the owner holds ``max_recordings_per_owner`` recordings, or the folder (with the
        recordings being written) is full by count or bytes."""
        files = list(self.folder.glob(f"*{SUFFIX}")) if self.folder.is_dir() else []
        writing = sum(1 for e in self._by_session.values() if e.file is not None) + len(self._finishing)
        count, size = len(files) + writing, sum(f.stat().st_size for f in files if f.is_file())
        s = self.settings
        mine = sum(1 for f in files if self._summary(f).get("owner") == owner)
        mine += sum(1 for o in self._owner_of_writing.values() if o == owner)
        if mine >= s.max_recordings_per_owner:
            raise RecordingQuotaError(
                f"this session holds {mine} of its {s.max_recordings_per_owner} recordings: delete some with "
                "DELETE /api/recordings/<name>.rrd"
            )
        if count >= s.max_recordings or size >= s.max_recordings_bytes:
            raise RecordingQuotaError(
                f"the recordings folder is full ({count} of {s.max_recordings} recordings, "
                f"{size / 1e6:.0f} of {s.max_recordings_bytes / 1e6:.0f} MB): delete some with "
                "DELETE /api/recordings/<name>.rrd"
            )

    def path_of(self, name: str) -> Path:
        """The file of a recording name (``x`` or ``x.rrd``); UnsafeNameError, or FileNotFoundError if none."""
        stem = name[: -len(SUFFIX)] if name.endswith(SUFFIX) else name
        path = safe_child(self.folder, stem, SUFFIX, "recording name")
        if not path.is_file():
            raise FileNotFoundError(f"no recording {stem!r}; GET /api/recordings lists them")
        return path

    def in_progress(self, stem: str) -> EpisodeRecorder | None:
        """The recorder writing ``<stem>.rrd`` now, if any."""
        with self._lock:
            writing = [e.file for e in self._by_session.values() if e.file is not None] + self._finishing
            return next((r for r in writing if r.name == stem), None)

    @staticmethod
    def _summary(path: Path) -> dict:
        """The ``<name>.json`` beside a recording, or {} if it is missing or unreadable."""
        summary_file = path.with_suffix(".json")
        if not summary_file.is_file():
            return {}
        try:
            summary = json.loads(summary_file.read_text())
        except (OSError, ValueError):
            return {}
        return summary if isinstance(summary, dict) else {}

    def _owner_and_published(self, path: Path) -> tuple[str | None, bool]:
        """Who owns a recording and whether it is published (a file without an owner counts as published)."""
        with self._lock:
            writing = self._owner_of_writing.get(path.stem)
        if writing is not None:
            return writing, False
        summary = self._summary(path)
        owner = summary.get("owner")
        return (owner, bool(summary.get("published"))) if isinstance(owner, str) else (None, True)

    def signed_url(self, stem: str, now: float | None = None) -> str:
        """A download link of ``stem`` valid for :data:`LINK_SECONDS` without any token."""
        expires = int((time.time() if now is None else now) + LINK_SECONDS)
        return f"{_url(stem)}?expires={expires}&key={self._signature(stem, expires)}"

    def _signature(self, stem: str, expires: int) -> str:
        return hmac.new(self._link_secret, f"{stem}\n{expires}".encode(), hashlib.sha256).hexdigest()[:32]

    def link_is_valid(self, stem: str, expires: int | None, key: str | None) -> bool:
        """Whether ``(expires, key)`` is an unexpired signed link of ``stem``."""
        if expires is None or not key or expires < time.time():
            return False
        return hmac.compare_digest(key.encode(), self._signature(stem, expires).encode())

    def readable(self, name: str, owners: frozenset[str], expires: int | None = None, key: str | None = None) -> Path:
        """The file of a recording that these owners (or this signed link) may read; FileNotFoundError otherwise,
        as for a recording that does not exist (a stranger learns nothing of others' recordings)."""
        path = self.path_of(name)
        owner, published = self._owner_and_published(path)
        if published or owner in owners or self.link_is_valid(path.stem, expires, key):
            return path
        raise FileNotFoundError(f"no recording {path.stem!r}; GET /api/recordings lists them")

    def describe(self, stem: str, owners: frozenset[str] = frozenset()) -> dict:
        """One recording of the folder, as these owners see it: name, size, creation time, steps and links."""
        path = self.path_of(stem)
        summary = self._summary(path)
        owner, published = self._owner_and_published(path)
        owned = owner is not None and owner in owners
        recorder = self.in_progress(path.stem)
        steps = recorder.steps if recorder is not None else summary.get("steps")
        if steps is None and recorder is None:
            try:
                steps = count_steps(path)
            except Exception:  # noqa: BLE001 -- a damaged file is still listed, without a step count
                steps = None
        stat = path.stat()
        return {
            "name": path.stem,
            "file": path.name,
            "size": stat.st_size,
            "created": summary.get("created")
            or dt.datetime.fromtimestamp(stat.st_mtime, dt.UTC).isoformat(timespec="seconds"),
            "steps": steps,
            "recording": recorder is not None,
            "agent": summary.get("agent"),
            "question": summary.get("question"),
            "owned": owned,
            "published": published,
            "url": self.signed_url(path.stem) if owned and not published else _url(path.stem),
        }

    def list(self, owners: frozenset[str] = frozenset()) -> list[dict]:
        """The ``.rrd`` files these owners may see (their own and the published ones), newest first."""
        if not self.folder.is_dir():
            return []
        out = []
        for path in self.folder.glob(f"*{SUFFIX}"):
            try:
                owner, published = self._owner_and_published(path)
                if published or owner in owners:
                    out.append(self.describe(path.stem, owners))
            except (UnsafeNameError, FileNotFoundError):  # a file someone put there with an odd name
                continue
        return sorted(out, key=lambda d: d["created"], reverse=True)

    def _owned(self, name: str, owners: frozenset[str], doing: str) -> Path:
        """The file of a recording these owners own; RecordingForbidden if they may only read it, FileNotFoundError
        if they may not see it."""
        path = self.readable(name, owners)
        owner, _ = self._owner_and_published(path)
        if owner is None or owner not in owners:
            raise RecordingForbidden(f"recording {path.stem!r} is published by another session: only it may {doing} it")
        return path

    def delete(self, name: str, owners: frozenset[str]) -> None:
        """Remove a finished recording of these owners, and its summary."""
        path = self._owned(name, owners, "delete")
        if self.in_progress(path.stem):
            raise RecordingConflict(f"recording {path.stem!r} is still being written; stop it first")
        path.unlink()
        path.with_suffix(".json").unlink(missing_ok=True)

    def publish(self, name: str, owners: frozenset[str]) -> dict:
        """Make a finished recording of these owners readable by its plain link and listed to everyone."""
        path = self._owned(name, owners, "publish")
        if self.in_progress(path.stem):
            raise RecordingConflict(f"recording {path.stem!r} is still being written; stop it first")
        summary = {**self._summary(path), "published": True}
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(summary, indent=1))
        os.replace(tmp, path.with_suffix(".json"))
        return self.describe(path.stem, owners)

    def close(self) -> None:
        """Finish every recording (sessions normally did already) and stop the live servers."""
        for session_id in list(self._by_session):
            self._on_session_end(session_id)
        self.viewer.close()


def _url(stem: str) -> str:
    return f"/api/recordings/{stem}{SUFFIX}"
