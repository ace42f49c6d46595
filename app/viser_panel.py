"""One viser client's 3D view of a session: the room, the agent and its path, and an inspector panel.

A :class:`SessionPanel` draws into one *target*: a viser ``ClientHandle`` (its ``client.scene`` and
``client.gui`` reach that browser only), which is how the app uses it (:class:`app.viser_view.ViserView`
makes one per connected client), or the ``ViserServer`` itself (every client: tests, and drawing with no
browser).  It shows only the sessions it was *granted* (those whose tokens the client presented, through a
ticket, and those it started itself): the "Session" dropdown lists those and no others, and its buttons and
question box act on the shown one alone.

Scene: the floor and walls are the room model's geoms; every object is rebuilt per episode
from the object slots' geoms of a private :class:`~env.physics.RoomPhysics` (meshed by
:mod:`app.viser_geometry`).  Every new step moves
the agent's body frame, its camera frustum (textured with the egocentric frame), held or
moved objects, and redraws the path.  Panel: status and playback, a question box answered
by the same probe as the page (top 5 as bars, refusals as text), the egocentric frame and
the top-down map, and on a button the imagination strip (SimCore agents: the PNG of ``GET
/api/sessions/{id}/imagination.png`` at its defaults, a full turn on the spot from the shown step; other agents
get a note saying they have no generative model).

Threads: the session thread only sets an event (the view's ``wake``); the view's updater thread calls
:meth:`SessionPanel.refresh`.  viser runs GUI callbacks in its thread pool; one re-entrant lock per panel
serialises them with the updater.
"""

from __future__ import annotations

import contextlib
import html
import io
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import TimeoutError as FutureTimeout

import numpy as np
import trimesh
import viser
from PIL import Image

from app.insight import imagination as imagination_view
from app.insight.room_copy import RoomWorker
from app.questions import QuestionRejected, check_question
from app.sessions import DriverConflict, Session, SessionLimitError, SessionManager, Snapshot
from app.settings import ServerSettings
from app.viser_geometry import BODY_TO_OPENCV, MeshPart, object_parts, room_parts
from env.config import EnvConfig
from env.physics import RoomPhysics, mat_to_quat, rot_y, rot_z
from env.scene import Scene

NEWEST = "newest session"
PLAYBACK = ("Play", "Pause", "Step", "Restart", "New room")
DRIVE_BUTTONS = {
    "Move": {"Forward": "MOVE_FORWARD", "Back": "MOVE_BACKWARD", "Left": "MOVE_LEFT", "Right": "MOVE_RIGHT"},
    "Look": {"Left": "LOOK_LEFT", "Right": "LOOK_RIGHT", "Up": "LOOK_UP", "Down": "LOOK_DOWN"},
    "Other": {"Wait": "NOOP", "Grab": "GRAB"},
}
"""The drive folder's button groups: label -> room action (env.actions), the moves of the page's keys."""
PATH_HEIGHT = 0.02  # the path is drawn just above the floor, metres
IMAGINE_HINT = (
    "Press **Imagine** for what the agent's generative model predicts over a full turn on the spot from the shown "
    "step, beside the true frames of a copy of the room and their error (rows truth, model, error)."
)
NO_GRANT = (
    "No session to show: open the 3D view from the inspector page (its **3D view** panel), which presents your "
    "session's ticket, or press **New session**."
)


def decode_jpeg(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def _ego_frame(snap: Snapshot, scale: int, hd: bool = False) -> np.ndarray:
    """The egocentric frame for display: the camera at display resolution (``hd``, once the session has rendered
    it), else the agent's own input upscaled, as the page shows it."""
    if hd and snap.ego_hd_jpeg is not None:
        return decode_jpeg(snap.ego_hd_jpeg)
    if snap.rgb is None:
        return decode_jpeg(snap.ego_jpeg)
    return np.repeat(np.repeat(snap.rgb, scale, axis=0), scale, axis=1)


RING_COLOURS = {"p_color": (232, 89, 12), "p_shape": (28, 126, 214)}  # as the page's rings: colour, shape
RING_TRACK, RING_INVALID = (210, 210, 210), (120, 120, 120)
RING_SEGMENTS = 48


def knowledge_rings(knowledge: dict, radii: np.ndarray, height: float = PATH_HEIGHT + 0.01) -> tuple:
    """Line segments ``(M, 2, 3)`` and colours ``(M, 2, 3)`` of two floor rings per object: the outer filled (from
    the front, counter-clockwise) by the probe's probability of its right colour, the inner of its right shape;
    grey where the question is not valid; every other segment left out (dashed) until the agent has seen it."""
    segments, colours = [], []
    angles = np.linspace(0.0, 2 * np.pi, RING_SEGMENTS + 1)
    for obj, radius in zip(knowledge["objects"], radii, strict=True):
        x, y = obj["position"]
        for key, r in (("p_color", radius + 0.16), ("p_shape", radius + 0.08)):
            p = obj[key]
            points = np.column_stack([x + r * np.cos(angles), y + r * np.sin(angles), np.full(len(angles), height)])
            for i in range(RING_SEGMENTS):
                if not obj["seen"] and i % 2:
                    continue
                filled = p is not None and (i + 0.5) / RING_SEGMENTS <= p
                colour = RING_INVALID if p is None else RING_COLOURS[key] if filled else RING_TRACK
                segments.append(points[i : i + 2])
                colours.append((colour, colour))
    if not segments:
        return np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8)
    return np.asarray(segments, np.float32), np.asarray(colours, np.uint8)


def answers_html(answers: list[tuple[str, float]], truth: str | None, show_truth: bool, error: str | None) -> str:
    """The top answers as labelled bars (the correct one marked when asked), or a refusal as text."""
    if error:
        return f'<div style="color:#b42318;padding:4px 8px">{html.escape(error)}</div>'
    if not answers:
        return '<div style="opacity:.7;padding:4px 8px">Type a question to see the probe\'s top 5 answers.</div>'
    rows = []
    for answer, p in answers:
        mark = "&#10003; " if show_truth and answer == truth else ""
        colour = "#2f9e44" if mark else "#228be6"
        rows.append(
            f'<div style="display:flex;align-items:center;gap:6px;margin:2px 8px">'
            f'<span style="width:38%;overflow:hidden;white-space:nowrap">{mark}{html.escape(answer)}</span>'
            f'<span style="flex:1;background:#e9ecef;height:12px;border-radius:2px">'
            f'<span style="display:block;height:12px;width:{max(1.0, 100 * p):.1f}%;background:{colour}"></span>'
            f'</span><span style="width:44px;text-align:right">{100 * p:.1f}%</span></div>'
        )
    if show_truth:
        text = "none (not a valid question in this room)" if truth is None else truth
        rows.append(f'<div style="margin:4px 8px;opacity:.8">Ground truth: {html.escape(text)}</div>')
    return "".join(rows)


class SessionPanel:
    """One target's view of one granted session at a time (the newest granted unless one is picked), with a panel."""

    def __init__(
        self,
        target: viser.ViserServer | viser.ClientHandle,
        manager: SessionManager,
        settings: ServerSettings,
        granted: Iterable[str] = (),
        wake: Callable[[], None] = lambda: None,
        physics: dict[EnvConfig, RoomPhysics] | None = None,
        insight: RoomWorker | None = None,
    ) -> None:
        """Build the panel and room on ``target``; ``granted``: ids of the sessions it may show and drive;
        ``wake``: called when something is to be drawn (the view's updater thread); ``physics``: room models shared
        between the panels of one view (built once per room config; only the updater thread draws); ``insight``:
        the app's worker of room copies, which the imagination strip is drawn on (None: no imagination here)."""
        self.target = target
        self._insight = insight
        self.manager = manager
        self.settings = settings
        self.granted: set[str] = set(granted)
        self.answers: list[tuple[str, float]] = []
        """The top answers last shown in the panel."""
        self._lock = threading.RLock()
        self._quiet = 0  # > 0 while the view itself sets GUI values (their callbacks then do nothing)
        self._listener = wake
        self._session: Session | None = None
        self._pinned = False
        self._drawn: tuple[str, int] | None = None
        self._episode: tuple[str, int] | None = None
        self._objects: list[viser.FrameHandle] = []
        self._labels: list[viser.LabelHandle] = []
        self._object_poses = np.zeros((0, 7))
        self._path: viser.LineSegmentsHandle | None = None
        self._rings: viser.LineSegmentsHandle | None = None
        self._question = ""
        self._cfg: EnvConfig | None = None
        self._physics = {} if physics is None else physics  # geometry only: never stepped, never rendered
        self.room: dict[str, viser.MeshHandle] = {}
        self._build_panel(manager.agent.env_config)
        self._build_room(manager.agent.env_config)
        self._sync_sessions()

    # ------------------------------------------------------------------ public (any thread)
    @property
    def following(self) -> Session | None:
        """The session shown now."""
        return self._session

    @property
    def pinned(self) -> bool:
        """Whether the shown session was picked (else the newest granted one is shown)."""
        return self._pinned

    def grant(self, session_ids: Iterable[str]) -> None:
        """Let the panel show and drive these sessions too."""
        with self._lock:
            self.granted.update(session_ids)
        self._sync_sessions()

    def follow(self, session_id: str | None) -> Session | None:
        """Show ``session_id`` until it closes, or the newest granted session with None; ``KeyError`` if unknown or
        not granted (a session this panel may not show is, to it, no session at all)."""
        if session_id is not None and session_id not in self.granted:
            raise KeyError(session_id)
        session = None if session_id is None else self.manager.get(session_id)
        with self._lock:
            self._pinned = session is not None
            if session is not None:
                self._switch(session)
            self._sync_sessions()
            return self._session

    def ask(self, text: str) -> list[tuple[str, float]]:
        """Answer ``text`` on the shown session now and after every step; a refusal is shown as text ([] then)."""
        with self._lock:
            self._question = text
            with self._quiet_gui():
                self.question.value = text
            self._render_answers()
            return list(self.answers)

    def imagine(self) -> bytes | None:
        """Draw the shown session's imagination strip from its current step (the imagination route's PNG at its
        defaults) and return the PNG; None, with a note in the panel saying why, where there is none to draw."""
        with self._lock:
            session = self._session
        if session is None:
            self.imagination_note.content = "No session shown: there is nothing to imagine from."
            return None
        agent = session.agent
        if agent.generative is None or self._insight is None:
            with self._lock:
                self._reset_imagination(session)
            return None
        self.imagine_button.disabled = True  # one at a time: each is a render per step and a ConvDRAW draw
        try:
            snap = session.snapshot()
            actions = imagination_view.parse_actions(None, None, agent.env_config.agent.turn_step)
            im = imagination_view.imagine_on(self._insight, agent, snap, actions)
            png = imagination_view.picture(im)
        except (FutureTimeout, ValueError) as e:  # the worker was busy too long, or the step has no pose
            self.imagination_note.content = f"**Could not imagine now:** {e or 'the worker took too long'}; try again."
            return None
        finally:
            self.imagine_button.disabled = False
        mean = im.describe()["mean"]
        with self._lock:
            if self._session is not session:  # the panel moved to another session meanwhile
                return png
            self.imagination_image.image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
            self.imagination_image.visible = True
            self.imagination_note.content = (
                f"From step {im.step} of episode {snap.episode} (seed {snap.seed}), {len(im.actions)} steps of "
                f"{imagination_view.DEFAULT_ACTION}: mean error {mean['own_state']:.4f} from its "
                f"own state, {mean['other_room_state']:.4f} from its state in another room, "
                f"{mean['copy_current_frame']:.4f} copying the current frame."
            )
        return png

    def refresh(self) -> bool:
        """Draw the shown session's latest snapshot if it is not drawn yet; True if something was drawn."""
        with self._lock:
            session = self._session
            if session is None:
                if self._drawn != ("", -1):
                    self._clear()
                    self._drawn = ("", -1)
                return False
            snap = session.snapshot()
            if self._drawn == (session.id, snap.version):
                return False
            hd, rings = self.show_hd.value, self.show_knowledge.value
            if hd:
                session.keep("hd")  # the session renders its camera at display resolution while this shows it
            if rings:
                session.keep("knowledge")
            ego = _ego_frame(snap, self.settings.display_scale, hd)
            with self.target.atomic():
                if session.agent.env_config != self._cfg:
                    self._build_room(session.agent.env_config)
                if self._episode != (session.id, snap.episode):
                    self._draw_objects(session.id, snap)
                self._draw_pose(snap, ego)
                self._draw_knowledge(snap if rings else None)
            self._draw_panel(session, snap, ego)
            self._drawn = (session.id, snap.version)
            return True

    def close(self) -> None:
        """Let go of the shown session (the target's handles go with its client, or stay on a server)."""
        with self._lock:
            if self._session is not None:
                self._session.unsubscribe(self._listener)
                self._session = None

    # ------------------------------------------------------------------ building
    def _add_part(self, name: str, part: MeshPart, visible: bool = True) -> viser.MeshHandle:
        return self.target.scene.add_mesh_simple(
            name, part.vertices, part.faces, color=part.rgb, flat_shading=part.flat,
            position=part.position, wxyz=part.wxyz, visible=visible,
        )  # fmt: skip

    def _build_room(self, cfg: EnvConfig) -> None:
        """Floor, walls, the agent's body and camera for a room config (sessions of other presets rebuild it)."""
        r, a = cfg.room, cfg.agent
        scene = self.target.scene
        scene.set_up_direction("+z")
        # From the front, 65 degrees up: high enough to see over the near wall.
        centre, span = np.array([r.width / 2, r.depth / 2, 0.0]), 1.7 * max(r.width, r.depth)
        up = np.deg2rad(65.0)
        camera = self.target.initial_camera if isinstance(self.target, viser.ViserServer) else self.target.camera
        camera.position = centre + span * np.array([0.0, -np.cos(up), np.sin(up)])
        camera.look_at = centre
        if cfg not in self._physics:
            self._physics[cfg] = RoomPhysics(cfg)
        for handle in self.room.values():
            handle.remove()
        parts = room_parts(self._physics[cfg].model)
        walls = self.show_walls.value
        self.room = {
            name: self._add_part(f"/room/{name}", part, visible=walls or not name.startswith("wall"))
            for name, part in parts.items()
        }
        body = trimesh.creation.cylinder(radius=a.radius, height=a.eye_height, sections=24)
        self.agent_body = scene.add_mesh_simple(
            "/agent_body", np.asarray(body.vertices, np.float32), np.asarray(body.faces, np.uint32),
            color=(250, 176, 5), opacity=0.6, visible=False,
        )  # fmt: skip
        self.agent_frame = scene.add_frame("/agent", axes_length=0.35, axes_radius=0.015, visible=False)
        self.frustum = scene.add_camera_frustum(
            "/agent/camera", fov=np.deg2rad(a.fovy), aspect=cfg.width / cfg.height, scale=0.5,
            color=(250, 176, 5), wxyz=mat_to_quat(BODY_TO_OPENCV), image=np.zeros((cfg.height, cfg.width, 3), np.uint8),
        )  # fmt: skip
        self._cfg = cfg
        self._episode = self._drawn = None  # objects are rebuilt from this room's slots, and all redrawn

    def _build_panel(self, cfg: EnvConfig) -> None:
        gui = self.target.gui
        gui.configure_theme(control_width="large", show_share_button=False, show_logo=False)
        self.status = gui.add_markdown(NO_GRANT)
        self.session_dropdown = gui.add_dropdown("Session", (NEWEST,), initial_value=NEWEST, hint="session to show")
        self.new_session = gui.add_button("New session", hint="start a session in a random room and show it")
        self.playback = gui.add_button_group("Playback", PLAYBACK)
        self.question = gui.add_text("Question", "", hint="for example: What is the color of the chair?")
        self.show_truth = gui.add_checkbox("Show the ground truth", False)
        self.answers_box = gui.add_html(answers_html([], None, False, None))
        s = self.settings.display_scale
        with gui.add_folder("Views"):
            self.show_hd = gui.add_checkbox(
                "Camera at display resolution", True, hint="off: the agent's own low-resolution input, upscaled"
            )
            self.ego_image = gui.add_image(
                np.zeros((cfg.height * s, cfg.width * s, 3), np.uint8), label="Egocentric view"
            )
            self.map_image = gui.add_image(np.zeros((cfg.map_size, cfg.map_size, 3), np.uint8), label="Top-down map")
        with gui.add_folder("Imagination", expand_by_default=False):
            self.imagination_note = gui.add_markdown(IMAGINE_HINT)
            self.imagine_button = gui.add_button(
                "Imagine", hint="the model's frames for a full turn on the spot from the shown step"
            )
            self.imagination_image = gui.add_image(
                np.full((1, 1, 3), 255, np.uint8), label="truth, model, error", format="png", visible=False
            )
        with gui.add_folder("Drive", expand_by_default=False):
            self.drive = gui.add_checkbox(
                "I drive",
                False,
                hint="take the controls from the agent, as the page's Drive does: the room steps on the buttons below "
                "and the agent's network consumes every frame and action as when it drives",
            )
            self.drive_groups = {
                name: gui.add_button_group(name, tuple(buttons)) for name, buttons in DRIVE_BUTTONS.items()
            }
        with gui.add_folder("Display", expand_by_default=False):
            self.show_walls = gui.add_checkbox("Walls", True)
            self.show_labels = gui.add_checkbox("Object labels", True)
            self.show_knowledge = gui.add_checkbox(
                "Knowledge rings", True, hint="per object: the probe's P(right colour) outer, P(right shape) inner"
            )
        self.session_dropdown.on_update(lambda e: self._on_pick(e.target.value))
        self.new_session.on_click(lambda _: self._on_new_session())
        self.imagine_button.on_click(lambda _: self.imagine())
        self.playback.on_click(lambda e: self._on_playback(e.target.value))
        self.drive.on_update(lambda e: self._on_drive(e.target.value))
        for name, group in self.drive_groups.items():
            group.on_click(lambda e, name=name: self._on_act(DRIVE_BUTTONS[name][e.target.value]))
        self.question.on_update(lambda e: self._unless_quiet(self.ask, e.target.value))
        self.show_truth.on_update(lambda _: self._unless_quiet(self._render_answers))
        self.show_walls.on_update(lambda e: self._set_visible(self.room, "wall", e.target.value))
        self.show_labels.on_update(lambda e: self._unless_quiet(self._show_labels, e.target.value))
        for toggle in (self.show_hd, self.show_knowledge):
            toggle.on_update(lambda _: self._redraw())

    # ------------------------------------------------------------------ GUI callbacks (viser's thread pool)
    @contextlib.contextmanager
    def _quiet_gui(self) -> Iterator[None]:
        """Set GUI values without their callbacks acting (viser calls them at once, in this thread)."""
        with self._lock:
            self._quiet += 1
            try:
                yield
            finally:
                self._quiet -= 1

    def _unless_quiet(self, fn: Callable[..., object], *args: object) -> None:
        with self._lock:
            if not self._quiet:
                fn(*args)

    def _on_pick(self, value: str) -> None:
        with self._lock:
            if self._quiet:
                return
            try:
                self.follow(None if value == NEWEST else value)
            except KeyError:  # it closed meanwhile
                self.follow(None)

    def _on_new_session(self) -> None:
        try:
            session = self.manager.create()  # blocks until the room is up: never under the lock
        except SessionLimitError as e:
            self.status.content = f"**Busy:** {e}"
            return
        self.grant([session.id])  # its starter holds it (the idle reaper frees it once nobody watches)
        self.follow(session.id)

    def _on_playback(self, label: str) -> None:
        session = self._session
        if session is not None and session.id in self.granted:
            try:
                session.control(label.lower().replace(" ", "_"))
            except DriverConflict as e:  # a person drives it from the page: say so rather than fail in a callback
                self.status.content = f"**A person drives this session:** {e}"
                return
            self._listener()

    def _on_drive(self, on: bool) -> None:
        """Hand the shown (granted) session to a person or back to the agent; its state and episode go on."""
        with self._lock:
            if self._quiet:  # the panel showing the session's driver, not a person's click
                return
            session = self._session
        if session is None or session.id not in self.granted:
            return
        session.control(None, driver="human" if on else "agent")
        self._listener()

    def _on_act(self, action: str) -> None:
        """One step of the room by ``action`` while a person drives the shown session (else say what to do)."""
        session = self._session
        if session is None or session.id not in self.granted:
            return
        try:
            session.act(action)
        except DriverConflict as e:
            hint = " Tick **I drive** first." if session.driver != "human" else ""
            self.status.content = f"**Not now:** {e}.{hint}"

    def _set_visible(self, handles: dict[str, viser.MeshHandle], prefix: str, visible: bool) -> None:
        for name, handle in handles.items():
            if name.startswith(prefix):
                handle.visible = visible

    def _redraw(self) -> None:
        """Draw the shown snapshot again (a display toggle changed)."""
        with self._lock:
            self._drawn = None
        self._listener()

    def _show_labels(self, visible: bool) -> None:
        for label in self._labels:
            label.visible = visible

    # ------------------------------------------------------------------ following (under the lock)
    def _switch(self, session: Session | None) -> None:
        if session is self._session:
            return
        if self._session is not None:
            self._session.unsubscribe(self._listener)
        self._session, self._drawn, self._episode = session, None, None
        self._reset_imagination(session)
        if session is not None:
            session.subscribe(self._listener)
        self._listener()

    def _reset_imagination(self, session: Session | None) -> None:
        """No strip yet for ``session``, and a note of what the button does, or why its agent imagines nothing."""
        self.imagination_image.visible = False
        why = None
        if session is not None and session.agent.generative is None:
            why = imagination_view.no_model(session.agent)
        elif session is not None and self._insight is None:
            why = "this view was started without the app's worker of room copies"
        self.imagination_note.content = IMAGINE_HINT if why is None else f"No imagination here: {why}."
        self.imagine_button.disabled = why is not None

    def _sync_sessions(self) -> None:
        """Drop a closed session, follow the newest granted unless pinned, and list the granted live sessions in the
        dropdown (no other session's id reaches this target)."""
        with self._lock:
            live = [s for s in self.manager.list() if s.id in self.granted]
            if self._session is not None and self._session not in live:
                self._pinned = False
            if not self._pinned:
                self._switch(live[-1] if live else None)
            options = (NEWEST, *(s.id for s in live))
            with self._quiet_gui():
                if tuple(self.session_dropdown.options) != options:
                    self.session_dropdown.options = options
                want = self._session.id if self._pinned and self._session is not None else NEWEST
                if self.session_dropdown.value != want:
                    self.session_dropdown.value = want

    # ------------------------------------------------------------------ drawing (under the lock)
    def _clear(self) -> None:
        for frame in self._objects:
            frame.remove()
        self._objects, self._labels, self._object_poses = [], [], np.zeros((0, 7))
        if self._path is not None:
            self._path.remove()
            self._path = None
        self._draw_knowledge(None)
        self.agent_frame.visible = self.agent_body.visible = False
        self.status.content = NO_GRANT
        self.answers = []
        self._render_answers()

    def _draw_objects(self, session_id: str, snap: Snapshot) -> None:
        """Rebuild the objects from the slots' geoms for a new episode (a new room or a restart)."""
        scene, pose = self.target.scene, snap.pose
        assert pose is not None, "sessions publish the room's pose with every snapshot"
        for frame in self._objects:
            frame.remove()
        self._objects, self._labels = [], []
        physics = self._physics[self._cfg]
        physics.set_scene(Scene(list(snap.objects), pose.agent_position, pose.agent_yaw))
        for i, obj in enumerate(snap.objects):
            p = pose.object_poses[i]
            frame = scene.add_frame(f"/objects/obj{i}", show_axes=False, position=p[:3], wxyz=p[3:])
            for j, part in enumerate(object_parts(physics, i)):
                self._add_part(f"/objects/obj{i}/part{j}", part)
            top = float(physics.obj_corners_local[i][:, 2].max())
            self._labels.append(
                scene.add_label(
                    f"/objects/obj{i}/label",
                    f"{obj.color} {obj.shape}",
                    position=(0.0, 0.0, top + 0.1),
                    anchor="bottom-center",
                    visible=self.show_labels.value,
                )
            )
            self._objects.append(frame)
        self._object_poses = pose.object_poses.copy()
        self._episode = (session_id, snap.episode)

    def _draw_pose(self, snap: Snapshot, ego: np.ndarray) -> None:
        """The agent's frame and frustum, objects that moved and the path, for one snapshot."""
        pose, a = snap.pose, self._cfg.agent
        assert pose is not None, "sessions publish the room's pose with every snapshot"
        x, y = pose.agent_position
        self.agent_frame.position = (x, y, a.eye_height)
        self.agent_frame.wxyz = mat_to_quat(rot_z(pose.agent_yaw) @ rot_y(-pose.agent_pitch))
        self.agent_body.position = (x, y, a.eye_height / 2)
        self.agent_frame.visible = self.agent_body.visible = True
        s = self.settings.display_scale
        self.frustum.image = snap.rgb if snap.rgb is not None else np.ascontiguousarray(ego[::s, ::s])
        moved = ~np.isclose(pose.object_poses, self._object_poses, atol=1e-6).all(axis=1)
        for i in np.flatnonzero(moved):
            self._objects[i].position = pose.object_poses[i, :3]
            self._objects[i].wxyz = pose.object_poses[i, 3:]
        self._object_poses = pose.object_poses.copy()
        path = pose.trajectory
        if len(path) < 2:
            if self._path is not None:
                self._path.remove()
                self._path = None
            return
        points = np.column_stack([path, np.full(len(path), PATH_HEIGHT)]).astype(np.float32)
        segments = np.stack([points[:-1], points[1:]], axis=1)  # (N - 1, 2, 3)
        fade = np.linspace(0.3, 1.0, len(segments))[:, None]  # older steps lighter
        colours = (255 - fade * np.array([255 - 34, 255 - 139, 255 - 230])).astype(np.uint8)  # towards #228be6
        self._path = self.target.scene.add_line_segments(
            "/path", segments, np.repeat(colours[:, None], 2, axis=1), thickness=0.03
        )

    def _draw_knowledge(self, snap: Snapshot | None) -> None:
        """Rings on the floor around each object, filled by what the probe knows of it (None: no rings)."""
        if self._rings is not None:
            self._rings.remove()
            self._rings = None
        if snap is None or snap.knowledge is None or not snap.knowledge["objects"]:
            return
        radii = np.array([o.radius for o in snap.objects])
        segments, colours = knowledge_rings(snap.knowledge, radii)
        if len(segments):
            self._rings = self.target.scene.add_line_segments("/knowledge", segments, colours, thickness=0.04)

    def _draw_panel(self, session: Session, snap: Snapshot, ego: np.ndarray) -> None:
        status = session.status()
        state = "done" if snap.done else "playing" if status["playing"] else "paused"
        agent = session.agent
        untrained = " · **untrained** (acts and answers at random)" if not agent.trained else ""
        self.status.content = (
            f"**Session** `{session.id}`{' (pinned)' if self._pinned else ''} · agent {agent.name}{untrained}\n\n"
            f"Episode {snap.episode} (seed {snap.seed}, {snap.level}) · step {snap.step}/{status['episode_steps']}"
            f" · return {snap.episode_return:.2f} · visits {snap.visits} · {state}\n\n"
            f"Try: *{snap.suggested_question}*"
        )
        self.ego_image.image = ego
        self.map_image.image = decode_jpeg(snap.map_jpeg)
        driving = session.driver == "human"  # the page may have taken or given back the controls
        if self.drive.value != driving:
            with self._quiet_gui():
                self.drive.value = driving
        self._render_answers(snap)

    def _render_answers(self, snap: Snapshot | None = None) -> None:
        """The probe's top 5 for the typed question on the shown session (checked with its agent's words)."""
        with self._lock:
            session, text = self._session, self._question
            self.answers, truth, error = [], None, None
            if text.strip():
                agent = session.agent if session is not None else self.manager.agent
                try:
                    question = check_question(text, agent.vocab, self.settings.max_question_chars)
                except QuestionRejected as e:
                    error = e.message  # it names the unknown words and close known ones
                else:
                    if session is None:
                        error = "No session to ask: open the 3D view from the inspector page, or press New session."
                    else:
                        snap = snap or session.snapshot()
                        self.answers = session.answer(question.ids, snap)
                        truth = session.ground_truth(question, snap)
            self.answers_box.content = answers_html(self.answers, truth, self.show_truth.value, error)
