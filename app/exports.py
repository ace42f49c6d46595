"""Exports for a talk (issue 32, item 4): the kept steps of an episode as a clip, and its answer-over-time plot.

* :func:`render_clip`: one video frame per kept step at display resolution, the camera (the HD render where the step
  had one, else the agent's input scaled up), the map, the question, the probe's top-5 bars and the ground truth
  drawn in with Pillow, encoded as MP4 (H.264 through PyAV) or GIF (Pillow).  Frames are drawn one at a time: an MP4
  holds one frame and the encoded bytes at once; Pillow's GIF writer holds every palette frame (a byte a pixel)
  until it finishes, which the megapixel bound bounds.
* :func:`render_timeline`: the probability of each answer the probe ever ranked first (and of the right one) over
  the kept steps, with the step where each object was first seen marked (matplotlib, PNG or SVG).

:class:`ExportLimits` bounds an export before it starts (steps, pixels) and while it runs (seconds):
:class:`ExportTooLarge` says which bound and what to ask for instead.
"""

from __future__ import annotations

import io
import textwrap
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from app.questions import TypedQuestion
from app.sessions import Session
from app.sessions.history import KeptStep
from env.questions.seen import SEEN_PIXELS

CLIP_FORMATS = ("mp4", "gif")
PLOT_FORMATS = ("png", "svg")
MEDIA_TYPES = {"mp4": "video/mp4", "gif": "image/gif", "png": "image/png", "svg": "image/svg+xml"}
TITLE_HEIGHT = 26
PANEL_WIDTH = 340
COLORS = {"bg": (255, 255, 255), "text": (30, 30, 30), "muted": (110, 110, 110), "bar": (76, 126, 168),
          "right": (29, 122, 49), "track": (230, 230, 230)}  # fmt: skip


class ExportTooLarge(ValueError):
    """An export past one of :class:`ExportLimits`' bounds; the message says which and what to ask for."""


@dataclass(frozen=True)
class ExportLimits:
    """How large an export may be (``ServerSettings``' ``max_export_*``)."""

    steps: int
    """Most frames (steps) of one clip."""
    megapixels: float
    """Most pixels of one clip, all frames together, in millions."""
    seconds: float
    """Longest an export may take to draw and encode; past it, it stops."""


@dataclass(frozen=True)
class ClipStep:
    """What one video frame shows: a kept step and the probe's top 5 on its state for the question."""

    kept: KeptStep
    answers: tuple[tuple[str, float], ...]


def select_steps(session: Session, start: int | None, stop: int | None) -> list[KeptStep]:
    """The kept steps of the current episode in ``start..stop`` (inclusive; None: the first or last kept);
    ``ValueError`` if none is."""
    kept = session.history.steps()
    if not kept:
        raise ValueError("the session keeps no step yet")
    first, last = kept[0].snapshot.step, kept[-1].snapshot.step
    lo, hi = first if start is None else start, last if stop is None else stop
    chosen = [k for k in kept if lo <= k.snapshot.step <= hi]
    if lo > hi or not chosen:
        raise ValueError(f"no kept step in {lo}..{hi}: episode {kept[0].snapshot.episode} keeps steps {first}..{last}")
    return chosen


def answered(session: Session, question: TypedQuestion, steps: Sequence[KeptStep]) -> list[ClipStep]:
    """Each step with the probe's top 5 for ``question`` on its state (the streamed ones where it was followed)."""
    out = []
    for k in steps:
        live = k.snapshot.live
        if live is not None and live.question == question.text:
            top = live.answers
        else:
            top = tuple(session.agent.answer(k.snapshot.state, np.asarray(question.ids), probe=k.probe))  # type: ignore
        out.append(ClipStep(k, tuple(top)))
    return out


class ClipLayout:
    """Where each part of a frame goes: title band on top, then the camera, the map and the answers panel."""

    def __init__(self, session: Session) -> None:
        env, s = session.agent.env_config, session.settings
        self.ego = (_even(s.hd_width), _even(round(s.hd_width * env.height / env.width)))
        self.map = (self.ego[1], self.ego[1])
        self.size = (self.ego[0] + self.map[0] + PANEL_WIDTH, TITLE_HEIGHT + self.ego[1])
        self.font = ImageFont.load_default(size=14)
        self.small = ImageFont.load_default(size=12)

    @property
    def pixels(self) -> int:
        return self.size[0] * self.size[1]


def check_clip(layout: ClipLayout, n_steps: int, limits: ExportLimits) -> None:
    """:class:`ExportTooLarge` if ``n_steps`` frames of ``layout`` pass the step or pixel bound."""
    if n_steps > limits.steps:
        raise ExportTooLarge(
            f"{n_steps} steps is more than the {limits.steps} frames an export may have; "
            f"ask for fewer with start= and stop= (kept steps: GET .../steps)"
        )
    megapixels = n_steps * layout.pixels / 1e6
    if megapixels > limits.megapixels:
        most = int(limits.megapixels * 1e6 // layout.pixels)
        raise ExportTooLarge(
            f"{n_steps} frames of {layout.size[0]}x{layout.size[1]} are {megapixels:.0f} megapixels, more than the "
            f"{limits.megapixels:g} an export may have; ask for at most {most} steps with start= and stop="
        )


def draw_frame(session: Session, layout: ClipLayout, question: TypedQuestion, step: ClipStep) -> np.ndarray:
    """One video frame (H, W, 3) uint8: the camera, the map, the question, the top-5 bars and the ground truth."""
    snap = step.kept.snapshot
    frame = Image.new("RGB", layout.size, COLORS["bg"])
    ego = Image.open(io.BytesIO(snap.ego_hd_jpeg or snap.ego_jpeg)).convert("RGB")
    frame.paste(ego.resize(layout.ego, Image.Resampling.NEAREST), (0, TITLE_HEIGHT))
    world = Image.open(io.BytesIO(snap.map_jpeg)).convert("RGB")
    frame.paste(world.resize(layout.map, Image.Resampling.BILINEAR), (layout.ego[0], TITLE_HEIGHT))
    draw = ImageDraw.Draw(frame)
    steps = session.agent.env_config.episode_steps
    title = f"{session.agent.name} | room seed {snap.seed} | episode {snap.episode} | step {snap.step}/{steps}"
    if step.kept.driver == "human":
        title += " | driven by a person"
    draw.text((6, 5), title, fill=COLORS["text"], font=layout.font)
    x, y = layout.ego[0] + layout.map[0] + 10, TITLE_HEIGHT + 6
    for line in textwrap.wrap(question.text, 38)[:3]:
        draw.text((x, y), line, fill=COLORS["text"], font=layout.font)
        y += 18
    truth = session.ground_truth(question, snap)
    y += 6
    width = PANEL_WIDTH - 20
    for answer, p in step.answers:
        right = truth is not None and answer == truth
        draw.text((x, y), answer[:22], fill=COLORS["right"] if right else COLORS["text"], font=layout.small)
        draw.text((x + width - 44, y), f"{p * 100:5.1f}%", fill=COLORS["muted"], font=layout.small)
        draw.rectangle((x, y + 16, x + width, y + 24), fill=COLORS["track"])
        draw.rectangle(
            (x, y + 16, x + max(1, round(width * p)), y + 24), fill=COLORS["right"] if right else COLORS["bar"]
        )
        y += 34
    reason = session.no_answer(question, snap)
    text = f"Ground truth: {truth}" if truth is not None else f"No answer here: {reason or 'none'}"
    for line in textwrap.wrap(text, 42)[:2]:
        draw.text((x, y + 2), line, fill=COLORS["right"] if truth is not None else COLORS["muted"], font=layout.small)
        y += 16
    return np.asarray(frame)


def _frames(
    session: Session, layout: ClipLayout, question: TypedQuestion, steps: Sequence[ClipStep], limits: ExportLimits
) -> Iterator[np.ndarray]:
    deadline = time.monotonic() + limits.seconds
    for i, step in enumerate(steps):
        if time.monotonic() > deadline:
            raise ExportTooLarge(
                f"the export took more than {limits.seconds:g} s and stopped after {i} of {len(steps)} frames; "
                "ask for fewer steps with start= and stop="
            )
        yield draw_frame(session, layout, question, step)


def render_clip(
    session: Session,
    question: TypedQuestion,
    steps: Sequence[KeptStep],
    fmt: str,
    fps: float,
    limits: ExportLimits,
) -> bytes:
    """The steps as an ``mp4`` or ``gif`` clip at ``fps`` frames per second, one frame per step."""
    if fmt not in CLIP_FORMATS:
        raise ValueError(f"no clip format {fmt!r}; choose {', '.join(CLIP_FORMATS)}")
    layout = ClipLayout(session)
    check_clip(layout, len(steps), limits)
    frames = _frames(session, layout, question, answered(session, question, steps), limits)
    return encode_mp4(frames, layout.size, fps) if fmt == "mp4" else encode_gif(frames, fps)


def encode_mp4(frames: Iterator[np.ndarray], size: tuple[int, int], fps: float) -> bytes:
    """H.264 in MP4 (yuv420p, so any player reads it), one encoder thread (the machine's other jobs keep theirs)."""
    import av  # PyAV: FFmpeg's encoders, bundled in its wheel

    buf = io.BytesIO()
    with av.open(buf, mode="w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
        stream.width, stream.height, stream.pix_fmt = size[0], size[1], "yuv420p"
        stream.codec_context.thread_count = 1
        stream.options = {"preset": "veryfast", "crf": "23"}
        for rgb in frames:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")))
        container.mux(stream.encode())
    return buf.getvalue()


def encode_gif(frames: Iterator[np.ndarray], fps: float) -> bytes:
    """An endlessly looping GIF, each frame quantised to its own 256-colour palette (fast octree: a tenth of median
    cut's time here, and the flat colours of the room and the panel lose nothing to it)."""
    octree = Image.Quantize.FASTOCTREE
    images = (Image.fromarray(rgb).quantize(256, method=octree, dither=Image.Dither.NONE) for rgb in frames)
    buf = io.BytesIO()
    # Pillow keeps a copy of every palette frame until it writes the file (one byte a pixel): the megapixel bound
    # bounds that; the frames are handed over one at a time, so no second copy is held here.
    first = next(images)
    first.save(
        buf, format="GIF", save_all=True, append_images=images, duration=round(1000 / fps), loop=0, optimize=False
    )
    return buf.getvalue()


def first_seen(steps: Sequence[KeptStep]) -> tuple[list[int | None], bool]:
    """The step at which each object was first seen (``SEEN_PIXELS`` of it in one frame; None: not seen in these
    steps), and whether sightings were tracked at all (only while someone watched the knowledge)."""
    tracked = any(k.snapshot.knowledge is not None for k in steps)
    n = len(steps[0].snapshot.objects)
    seen: list[int | None] = [None] * n
    for k in steps:
        best = k.snapshot.best_pixels
        if best is None:
            continue
        for i in range(min(n, len(best))):
            if seen[i] is None and best[i] >= SEEN_PIXELS:
                seen[i] = k.snapshot.step
    return seen, tracked


def render_timeline(session: Session, question: TypedQuestion, steps: Sequence[KeptStep], fmt: str) -> bytes:
    """The answer-over-time plot as ``png`` or ``svg``: a line per answer the probe ranked first at some step, and
    the right answer's (green, thicker), with a dashed line where each object was first seen."""
    from matplotlib.figure import Figure  # no pyplot: no global state, safe on a worker thread

    if fmt not in PLOT_FORMATS:
        raise ValueError(f"no plot format {fmt!r}; choose {', '.join(PLOT_FORMATS)}")
    agent, ids = session.agent, np.asarray(question.ids).reshape(1, -1)
    xs = [k.snapshot.step for k in steps]
    probs = np.stack([agent.answer_probabilities(k.snapshot.state, ids, k.probe)[0].numpy() for k in steps])  # [T, A]
    truth = session.ground_truth(question, steps[-1].snapshot)
    answers = list(agent.vocab.answers)
    shown = list(dict.fromkeys(int(i) for i in probs.argmax(axis=1)))[:6]
    if truth is not None and answers.index(truth) not in shown:
        shown.append(answers.index(truth))
    fig = Figure(figsize=(9, 3.6), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    for i in shown:
        right = answers[i] == truth
        label = f"{answers[i]} (right)" if right else answers[i]
        ax.plot(xs, probs[:, i], label=label, lw=2.6 if right else 1.4, color="#1d7a31" if right else None)
    seen, tracked = first_seen(steps)
    for obj, t in zip(steps[0].snapshot.objects, seen, strict=True):
        if t is not None:
            ax.axvline(t, color="#888", ls="--", lw=0.9)
            ax.annotate(f"{obj.color} {obj.shape} seen", (t, 0.02), rotation=90, fontsize=7, color="#555",
                        va="bottom", ha="right", xycoords=("data", "axes fraction"),
                        bbox={"facecolor": "white", "alpha": 0.75, "lw": 0, "pad": 1})  # fmt: skip
    ax.set(xlabel="step", ylabel="probability", ylim=(0, 1), xlim=(xs[0], max(xs[-1], xs[0] + 1)))
    snap = steps[-1].snapshot
    note = "" if tracked else " (sightings not tracked: nobody watched the knowledge)"
    ax.set_title(f"{question.text}  [{agent.name}, room seed {snap.seed}]{note}", fontsize=9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1), title="answer", title_fontsize=8)
    ax.grid(alpha=0.3)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt)
    return buf.getvalue()


def _even(n: int) -> int:
    return max(2, n + (n % 2))
