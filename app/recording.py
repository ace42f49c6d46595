"""Recording an episode of the agent to rerun: an ``.rrd`` file or a live gRPC stream.

An :class:`EpisodeRecorder` owns one ``rr.RecordingStream`` (never rerun's global one) and logs,
per step of a session, on two sequence timelines -- ``step`` (the recording's own step count,
increasing across episodes) and ``episode_step`` (the step within the episode):

* ``ego``: the agent's egocentric frame (JPEG);
* ``map/image``: the top-down map (JPEG), with ``map/trajectory`` (line strip), ``map/agent``
  (point), ``map/heading`` (arrow) and ``map/objects`` (labelled points) in its pixel frame;
* ``answers/distribution``: the probe's probabilities over every answer, in the fixed order of
  the vocabulary (a bar chart: rerun's bar chart has no category labels, so the static text
  ``answers/labels`` names bar i), ``answers/top``: the question, the top 5 and the ground truth
  (markdown), ``answers/question``: a log line whenever the question changes, and
  ``answers/correct_probability``: the probability of the correct answer where there is one;
* ``plots/reward``, ``plots/return``, ``plots/visits``: scalars;
* ``objects/visible_pixels``: per-object visible pixels in the egocentric frame (one series per
  object, named by colour and shape), from a segmentation render the session thread does for
  the recorder (the room's own ``track_visibility`` stays off for speed);
* ``episode``: a log line at the start of each episode (seed, level, objects).

:func:`default_blueprint` lays these out; :func:`read_recording` reads a file back (the tests
use it).  rerun's API changes between minor versions: this module is written for the pinned
``rerun-sdk==0.41.0``.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun_bindings
from rerun.chunk import RrdReader

from app.agent import InspectedAgent
from app.questions import TypedQuestion
from env.catalog import COLOR_RGB
from env.mapview import world_to_map
from env.room_env import RoomEnv

if TYPE_CHECKING:
    from app.sessions import Snapshot

log = logging.getLogger(__name__)
_release_lock = threading.Lock()
FLUSH_TIMEOUT_SECONDS = 10.0
APP_ID = "probing-emergent-semantics"
"""rerun application id of every recording (one blueprint for all of them)."""
TOP_K = 5
ENTITIES = (
    "ego",
    "map/image",
    "map/trajectory",
    "map/agent",
    "map/heading",
    "map/objects",
    "answers/distribution",
    "answers/top",
    "answers/correct_probability",
    "plots/reward",
    "plots/return",
    "plots/visits",
    "objects/visible_pixels",
)
"""Entities logged at every step (``answers/correct_probability`` only where the question has an answer)."""


def default_blueprint() -> rrb.Blueprint:
    """Views: ego and map on the left, the answers in the middle, reward and visibility plots on the right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="ego", name="Egocentric view"),
                rrb.Spatial2DView(origin="map", name="Top-down map"),
            ),
            rrb.Vertical(
                rrb.BarChartView(origin="answers/distribution", name="Answer distribution (bars: see labels)"),
                rrb.Tabs(
                    rrb.TextDocumentView(origin="answers/top", name="Question and top 5"),
                    rrb.TextDocumentView(origin="answers/labels", name="Bar labels"),
                    rrb.TextLogView(origin="/", contents=["answers/question", "episode"], name="Log"),
                ),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="plots", name="Reward, return, visits"),
                rrb.TimeSeriesView(origin="answers/correct_probability", name="P(correct answer)"),
                rrb.TimeSeriesView(origin="objects", name="Visible pixels per object"),
            ),
            column_shares=[2, 2, 2],
        ),
        collapse_panels=True,
    )


def visible_pixels(room: RoomEnv) -> np.ndarray:
    """Pixels of each object in the room's current egocentric view (n,); renders a segmentation (GL thread only)."""
    return room.physics.visible_pixels(room.segmentation())


@dataclass(frozen=True)
class _Question:
    asked: TypedQuestion
    chosen: bool  # False: the episode's suggested question, replaced at the next episode


class EpisodeRecorder:
    """Logs a session's steps to one rerun recording stream (a file or a gRPC server); thread-safe.

    ``log_step`` is called on the session thread after each step; ``set_question`` may come from
    any thread (the answers are re-logged at the last step at once, so a paused session's answers
    follow the question as it is typed).
    """

    def __init__(
        self,
        agent: InspectedAgent,
        recording_id: str,
        name: str,
        *,
        path: str | Path | None = None,
        grpc_url: str | None = None,
        jpeg_quality: int = 80,
    ) -> None:
        if (path is None) == (grpc_url is None):
            raise ValueError("give exactly one of path (an .rrd file) or grpc_url (a rerun gRPC server)")
        self.agent = agent
        self.name = name
        self.path = Path(path) if path is not None else None
        self.jpeg_quality = jpeg_quality
        self.steps = 0
        self.closed = False
        self._lock = threading.Lock()
        self._question: _Question | None = None
        self._announce = True  # log the question at the next answers
        self._episode: int | None = None
        self._last: Snapshot | None = None
        self._truth: dict[tuple, str | None] = {}
        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
        _open_sink(self.rec, self.path, grpc_url)
        self.rec.send_recording_name(name)
        labels = "\n".join(f"{i:2d}  {a}" for i, a in enumerate(agent.vocab.answers))
        self.rec.log("answers/labels", rr.TextDocument(f"Bar i of the answer distribution:\n\n{labels}"), static=True)
        self.rec.log("agent", rr.TextDocument(f"{agent.kind} agent: {agent.source}"), static=True)

    # ------------------------------------------------------------------ logging
    @property
    def question_text(self) -> str | None:
        """The question chosen for this recording, None while it answers the episode's suggested one."""
        q = self._question
        return q.asked.text if q is not None and q.chosen else None

    @property
    def question(self) -> str | None:
        """The question answered at the last step (chosen or suggested)."""
        q = self._question
        return None if q is None else q.asked.text

    def is_new(self, snap: Snapshot) -> bool:
        """Whether ``snap`` is a step this recorder has not logged (a re-published snapshot is not)."""
        last = self._last
        return last is None or snap.version != last.version

    def set_question(self, question: TypedQuestion | None) -> None:
        """Answer ``question`` (checked: :func:`app.questions.check_question`) from now on; None: the episode's
        suggested one."""
        with self._lock:
            if self.closed:
                return
            self._question = None if question is None else _Question(question, chosen=True)
            self._announce = True
            if self._last is not None:
                self._set_time(self._last, self.steps - 1)
                self._log_answers(self._last)

    def log_step(self, snap: Snapshot, visible: np.ndarray | None = None) -> None:
        """Log one :class:`~app.sessions.Snapshot` (and the objects' visible pixels when known)."""
        with self._lock:
            if self.closed or not self.is_new(snap):
                return
            self._set_time(snap, self.steps)
            if snap.episode != self._episode:
                self._log_episode(snap)
            self._log_views(snap)
            self.rec.log("plots/reward", rr.Scalars(snap.reward))
            self.rec.log("plots/return", rr.Scalars(snap.episode_return))
            self.rec.log("plots/visits", rr.Scalars(snap.visits))
            if visible is not None and len(visible):
                self.rec.log("objects/visible_pixels", rr.Scalars(np.asarray(visible, dtype=float)))
            self._log_answers(snap)
            self._last = snap
            self.steps += 1

    def close(self) -> None:
        """Flush and finish the stream (a file gets its footer); idempotent."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            try:  # bounded: a gRPC server that went away must not hang the session thread
                self.rec.flush(timeout_sec=FLUSH_TIMEOUT_SECONDS)
            except Exception as e:  # noqa: BLE001 -- the data is lost either way; finish the stream
                log.warning("recording %s: flush failed (%s)", self.name, e)
            self.rec.disconnect()
            self.rec = None  # the last reference: the stream is now an orphan rerun can free
        release_streams()

    # ------------------------------------------------------------------ parts
    def _set_time(self, snap: Snapshot, step: int) -> None:
        # rerun's time cursor is per thread: every log call sets it on the thread it runs on.
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("episode_step", sequence=snap.step)

    def _log_episode(self, snap: Snapshot) -> None:
        self._episode = snap.episode
        if self._question is not None and not self._question.chosen:
            self._question, self._announce = None, True
        names = [f"{o.color} {o.shape}" for o in snap.objects]
        colors = [_rgb255(o.color) for o in snap.objects]
        self.rec.log("objects/visible_pixels", rr.SeriesLines(names=names, colors=colors))
        self.rec.log(
            "episode",
            rr.TextLog(
                f"episode {snap.episode}: seed {snap.seed}, level {snap.level}, objects: {', '.join(names)}",
                level=rr.TextLogLevel.INFO,
            ),
        )

    def _log_views(self, snap: Snapshot) -> None:
        if snap.rgb is not None:
            self.rec.log("ego", rr.Image(snap.rgb).compress(jpeg_quality=self.jpeg_quality))
        else:
            self.rec.log("ego", rr.EncodedImage(contents=snap.ego_jpeg, media_type="image/jpeg"))
        self.rec.log("map/image", rr.EncodedImage(contents=snap.map_jpeg, media_type="image/jpeg"))
        pose = getattr(snap, "pose", None)
        if pose is None:
            return
        cfg = self.agent.env_config
        path = world_to_map(cfg, np.asarray(pose.trajectory).reshape(-1, 2))
        here = world_to_map(cfg, pose.agent_position)
        yaw = np.radians(pose.agent_yaw)
        arrow = 0.06 * cfg.map_size * np.array([np.cos(yaw), -np.sin(yaw)])
        self.rec.log("map/trajectory", rr.LineStrips2D([path], colors=[(40, 40, 40)], radii=1.0))
        self.rec.log("map/agent", rr.Points2D([here], colors=[(255, 255, 255)], radii=4.0, labels=["agent"]))
        self.rec.log("map/heading", rr.Arrows2D(origins=[here], vectors=[arrow], colors=[(255, 255, 255)]))
        n = len(snap.objects)
        if n:
            xy = world_to_map(cfg, np.asarray(pose.object_poses)[:n, :2])
            self.rec.log(
                "map/objects",
                rr.Points2D(
                    xy,
                    labels=[f"{o.color} {o.shape}" for o in snap.objects],
                    colors=[_rgb255(o.color) for o in snap.objects],
                    radii=3.0,
                ),
            )

    def _log_answers(self, snap: Snapshot) -> None:
        q = self._question
        if q is None:  # the episode's suggested question until one is chosen
            text = snap.suggested_question
            suggested = TypedQuestion.read(text, self.agent.vocab.encode(text))
            q = self._question = _Question(suggested, chosen=False)
        if self._announce:
            self._announce = False
            label = "question" if q.chosen else "question (suggested)"
            self.rec.log("answers/question", rr.TextLog(f"{label}: {q.asked.text}"))
        answers = self.agent.vocab.answers
        ranked = self.agent.answer(snap.state, np.asarray(q.asked.ids), k=len(answers))
        prob = dict(ranked)
        self.rec.log("answers/distribution", rr.BarChart(np.array([prob[a] for a in answers], dtype=np.float32)))
        truth = self._ground_truth(q.asked, snap)
        if truth is not None:
            self.rec.log("answers/correct_probability", rr.Scalars(prob.get(truth, 0.0)))
        rows = "\n".join(f"| {a} | {p * 100:.1f}% |" for a, p in ranked[:TOP_K])
        shown = "none (not a valid question in this room)" if truth is None else truth
        table = f"| answer | probability |\n|---|---|\n{rows}\n"
        doc = f"**Question:** {q.asked.text}\n\n**Ground truth:** {shown}\n\n{table}"
        self.rec.log("answers/top", rr.TextDocument(doc, media_type=rr.MediaType.MARKDOWN))

    def _ground_truth(self, question: TypedQuestion, snap: Snapshot) -> str | None:
        key = (snap.episode, question.level, question.slots)
        if key not in self._truth:
            self._truth[key] = question.ground_truth(snap.objects, self.agent.qcfg)
        return self._truth[key]


def _open_sink(rec: rr.RecordingStream, path: Path | None, grpc_url: str | None) -> None:
    """Send ``rec`` to the file ``path`` or the gRPC server ``grpc_url``, with :func:`default_blueprint`.

    What ``rec.save(path, default_blueprint=...)`` does, except that the stream that carries the
    blueprint is disconnected once the sink holds it: rerun-sdk 0.41 makes a stream per blueprint
    and never frees it (2 threads and its buffers left behind by every recording).
    """
    carrier = rr.RecordingStream._from_native(
        rerun_bindings.new_blueprint(
            application_id=APP_ID, make_default=False, make_thread_default=False, default_enabled=True
        )
    )
    try:
        carrier.set_time("blueprint", sequence=0)
        default_blueprint()._log_to_stream(carrier)
        storage = carrier.memory_recording().storage
        if path is not None:
            rerun_bindings.save(path=str(path), default_blueprint=storage, recording=rec.to_native(), write_footer=True)
        else:
            rerun_bindings.connect_grpc(url=grpc_url, default_blueprint=storage, recording=rec.to_native())
    finally:
        carrier.disconnect()


def release_streams() -> None:
    """Free the threads and buffers of recording streams nobody holds any more.

    rerun-sdk 0.41 keeps two threads (``RecordingStream``, ``ChunkBatcher``) and the buffers of
    every stream that was disconnected and dropped, until its ``flush_and_cleanup_orphaned_recordings``
    runs (with :func:`_open_sink`'s blueprint stream, each recording left 2 x 2 threads and ~6 MB).
    It flushes the streams still open too (file sinks and the app's own loopback gRPC server: quick);
    a failure is logged.
    """
    with _release_lock:
        try:
            rerun_bindings.flush_and_cleanup_orphaned_recordings()
        except Exception as e:  # noqa: BLE001 -- e.g. a gRPC sink that cannot connect: the streams stay
            log.warning("freeing finished rerun streams failed (%s)", e)


def _rgb255(color: str) -> tuple[int, int, int]:
    r, g, b = COLOR_RGB.get(color, (0.5, 0.5, 0.5))
    return int(r * 255), int(g * 255), int(b * 255)


@dataclass(frozen=True)
class RecordingContents:
    """What an ``.rrd`` file holds, read back with ``rerun.chunk.RrdReader``."""

    application_id: str
    recording_id: str
    rows: dict[str, int]
    """Rows logged per entity path (without the leading ``/``), static rows included."""
    steps: dict[str, int]
    """Distinct values of the ``step`` timeline per entity path that has any."""
    has_blueprint: bool


def read_recording(path: str | Path, entities: Sequence[str] | None = None) -> RecordingContents:
    """Entities, rows and steps of a recording file (the first recording store in it)."""
    reader = RrdReader(path)
    stores = reader.recordings()
    if not stores:
        raise ValueError(f"{path}: no rerun recording in this file")
    rows: dict[str, int] = {}
    steps: dict[str, set[int]] = {}
    for chunk in reader.stream():
        entity = chunk.entity_path.lstrip("/")
        if entities is not None and entity not in entities:
            continue
        rows[entity] = rows.get(entity, 0) + chunk.num_rows
        if "step" in chunk.timeline_names:
            column = chunk.to_record_batch().column("step").to_pylist()
            steps.setdefault(entity, set()).update(int(v) for v in column if v is not None)
    return RecordingContents(
        application_id=stores[0].application_id,
        recording_id=stores[0].recording_id,
        rows=rows,
        steps={e: len(s) for e, s in steps.items()},
        has_blueprint=bool(reader.blueprints()),
    )


def count_steps(path: str | Path) -> int:
    """Steps recorded in a file (distinct ``step`` values of the egocentric view)."""
    return read_recording(path, entities=("ego",)).steps.get("ego", 0)
