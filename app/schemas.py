"""Request and response bodies of the API (their JSON Schema is the OpenAPI schema's)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from app.settings import MIN_STEPS_PER_SECOND


class RequestBody(BaseModel):
    """A request body: unknown fields, NaN and infinities are refused (422) rather than ignored."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class CreateSession(RequestBody):
    """Start an episode: a given room (seed) and question level, or random ones."""

    seed: int | None = Field(
        None,
        strict=True,
        ge=0,
        le=2**33 - 1,
        description="room seed; random when absent (held-out evaluation rooms have seeds of 2**32 and above)",
    )
    level: str | None = Field(None, description="question level (template) to suggest, e.g. 'color'; random if absent")
    agent: str | None = Field(None, max_length=200, description="agent name (GET /api/agents); the default if absent")
    # A moment (GET .../moment): these replay the first episode to `step` before the session is shown (paused).
    policy_seed: int | None = Field(
        None,
        strict=True,
        ge=0,
        le=2**33 - 1,  # as the room seed, its default (held-out rooms have seeds >= 2**32)
        description="seed of the policy's action sampler; the room seed if absent",
    )
    probe: Literal["online", "posthoc"] | None = Field(None, description="the probe answering; the agent's default")
    actions: str | None = Field(
        None, max_length=4000, description="a person's actions of steps 1..step, encoded as GET .../moment gives them"
    )
    step: int | None = Field(None, strict=True, ge=0, description="replay the episode to this step and pause there")
    question: str | None = Field(None, max_length=200, description="a question to follow from step 0 of the replay")


class SessionInfo(BaseModel):
    """A session's state."""

    id: str
    seed: int
    level: str
    suggested_question: str
    episode: int
    step: int
    episode_steps: int
    reward: float
    episode_return: float
    visits: int
    done: bool
    playing: bool
    speed: float
    stream_clients: int
    untrained: bool
    agent: str = Field(description="the name of the agent acting in this session (GET /api/agents)")
    group: str | None = Field(None, description="the compare group this session belongs to, if any")
    auto_next: bool = Field(True, description="a finished episode rolls on to a new room by itself while playing")
    next_episode_in: float | None = Field(None, description="seconds until the next room starts; null: not rolling")
    probe: str = Field("online", description="the probe answering: 'online' or 'posthoc'")
    driver: str = Field("agent", description="who picks the actions: 'agent' (its policy) or 'human' (POST .../act)")
    policy_seed: int | None = Field(None, description="the seed of the policy's action sampler this episode")


class Moment(BaseModel):
    """One step of a session's episode as a link holds it: POST /api/sessions with these fields replays it."""

    agent: str
    probe: str
    seed: int = Field(description="the room's seed")
    policy_seed: int = Field(description="the seed of the policy's action sampler")
    level: str | None = Field(description="the level the session drew its rooms for; null: drawn from the seed")
    actions: str = Field(description="a person's actions of steps 1..step: '-' the policy's draw, a-z an action")
    step: int
    question: str | None
    url: str = Field(description="the page's address that opens this moment (relative; it holds no token)")


class CreatedSession(SessionInfo):
    """A new session: its state and the token every request about it must carry."""

    token: str = Field(
        description="send it as the X-Session-Token header (or the `token` query parameter of the stream "
        "WebSocket and of frame URLs) with every request about this session"
    )


class SessionList(BaseModel):
    sessions: list[SessionInfo] = Field(description="the sessions whose tokens the request's X-Session-Token names")
    open: int = Field(description="how many sessions are open on the server, everyone's")
    max_sessions: int


class Control(RequestBody):
    """A playback command; ``speed`` (agent steps per second) may come with any action."""

    action: Literal["play", "pause", "step", "restart", "new_room"] | None = Field(
        None, description="what to do; absent: only the settings given (speed, auto_next, probe) change"
    )
    speed: float | None = Field(
        None, strict=True, ge=MIN_STEPS_PER_SECOND, description="agent steps per second (at most the server's limit)"
    )

    auto_next: bool | None = Field(
        None, strict=True, description="start a new room by itself a few seconds after an episode ends"
    )
    probe: Literal["online", "posthoc"] | None = Field(
        None, description="the probe that answers: 'online' (trained beside the agent) or 'posthoc' where it has one"
    )
    driver: Literal["agent", "human"] | None = Field(
        None,
        description="who picks the actions: 'agent' (its policy, on the playback clock) or 'human' (the session "
        "pauses and steps only on POST .../act); the episode and the agent's state go on as they are",
    )


class Act(RequestBody):
    """A person's action for the room (while the session's driver is 'human')."""

    action: str = Field(description="an action name of GET /api/vocabulary's 'actions', e.g. 'MOVE_FORWARD'")


class AskQuestion(RequestBody):
    question: str = Field(description="an English question, e.g. 'What is the color of the chair?'")
    step: int | None = Field(
        None, strict=True, ge=0, description="answer on the state of this kept step (GET .../steps); absent: now"
    )


class Answer(BaseModel):
    answer: str
    probability: float


class AnswerUpdate(BaseModel):
    """The probe's top 5 for a question on one step's state, and what is known of the question in this room.

    The reply of ``POST /api/sessions/{id}/answer``, and the same fields under the same names in every update of
    the stream WebSocket (there every question field is null while the client asks none).
    """

    question: str | None = Field(description="the question as typed; null in a stream update that answers none")
    step: int = Field(description="the step whose state was asked")
    answers: list[Answer] | None = Field(description="the probe's top 5, most likely first; null without a question")
    ground_truth: str | None = Field(description="the correct answer; null if no template question in this room")
    level: str | None = Field(description="the question's template (its accuracy is in GET /api/agents); null: none")
    no_answer: str | None = Field(description="why the question has no correct answer in this room, if so")
    untrained: bool = Field(description="the agent has no checkpoint: it acts and answers at random")
    probe: str = Field(description="the probe that answered: 'online' or 'posthoc'")


class Suggestions(BaseModel):
    """Valid questions of the session's current room, each with exactly one correct answer there."""

    episode: int
    questions: list[str]
    levels: list[str] = Field(description="each question's template, in the same order")


class ObjectKnowledge(BaseModel):
    """What the probe reads about one object from the agent's state."""

    index: int
    shape: str
    color: str
    seen: bool = Field(description="at least seen_pixels of it were in view in one frame this episode")
    pixels: int = Field(description="the most of its pixels in view in one frame so far")
    p_color: float | None = Field(description="P(right answer) to 'What is the color of the <shape>?'; null: invalid")
    p_shape: float | None = Field(description="P(right answer) to 'What shape is the <color> object?'; null: invalid")
    map: list[float] = Field(description="its place on the top-down map: (column, row) as fractions of the map")
    position: list[float] = Field(description="its (x, y) on the floor, metres (it moves when the agent carries it)")
    last_seen: int | None = Field(
        None, description="the last step it was in view (at least seen_pixels of it in the frame); null: not yet"
    )
    steps_since: int | None = Field(None, description="steps since then (0: in view now); null: not in view yet")


class Knowledge(BaseModel):
    episode: int
    step: int
    probe: str
    seen_pixels: int
    seen_from: int | None = Field(
        description="the step from which what was in view is tracked this episode (0: all of it; it starts when "
        "knowledge is first asked for, the page asks from its first frame)"
    )
    objects: list[ObjectKnowledge]


class KeptStepInfo(BaseModel):
    """One kept step in ``GET /api/sessions/{id}/steps``."""

    step: int
    action: str | None = Field(description="the action that led to this step; null at step 0")
    driver: str | None = Field(description="who picked it: 'agent' or 'human'; null at step 0")
    reward: float
    done: bool
    hd: bool = Field(description="its ego_hd.jpg was rendered (only while a client wanted the HD camera)")
    knowledge: bool = Field(description="its knowledge was computed (only while a client wanted it)")


class StepList(BaseModel):
    """The steps of the current episode a session keeps for rewinding, oldest first."""

    episode: int
    steps: list[KeptStepInfo]
    max_kept_steps: int = Field(description="the most steps kept (the server's --max-kept-steps); oldest go first")
    bytes: int = Field(description="what the kept steps hold: JPEGs, states, answers, knowledge")


class StepView(BaseModel):
    """One kept step as it was shown live: its counters, the followed question's answers and the knowledge."""

    id: str
    episode: int
    step: int
    seed: int
    level: str
    suggested_question: str
    reward: float
    episode_return: float
    visits: int
    done: bool
    action: str | None = Field(description="the action that led to this step; null at step 0")
    driver: str | None = Field(description="who picked it: 'agent' or 'human'; null at step 0")
    answer: AnswerUpdate = Field(description="the followed question's top 5 at this step (every field null: none)")
    knowledge: Knowledge | None = Field(description="what the probe knew of each object; null: not computed then")
    frames: dict[str, str | None] = Field(description="view -> its URL under this step (ego_hd null: not rendered)")


class QuestionProblem(BaseModel):
    """Why a question was refused (the body's ``detail``)."""

    message: str
    unknown_words: list[str]
    suggestions: dict[str, list[str]]


class ReliabilityBin(BaseModel):
    """One equal-width bin of a reliability diagram: the answers whose top-1 probability fell in it."""

    confidence: float = Field(description="their mean top-1 probability")
    accuracy: float = Field(description="the fraction of them answered right")
    n: int


class CalibrationFigures(BaseModel):
    """The calibration of a probe's top-1 probability on held-out questions, at one temperature."""

    ece: float | None = Field(description="expected calibration error (count-weighted |confidence - accuracy|)")
    reliability: list[ReliabilityBin] = Field(description="the non-empty confidence bins")
    n: int = Field(description="held-out questions measured (fewer than about 1,000 bias the ECE upward)")


class LevelCalibration(BaseModel):
    """A level's calibration before (T = 1) and after dividing the probe's logits by its temperature."""

    temperature: float | None
    before: CalibrationFigures
    after: CalibrationFigures


_TEMPERATURES = (
    "level -> temperature: a question's answer logits are divided by its level's, else by the pooled temperature"
)
_CALIBRATION = (
    "level (and 'overall') -> ECE and reliability bins before and after the probe's temperature, from its "
    "evaluation at that temperature, else from agents.probe calibrate's check rooms; null: not measured"
)


_BY_RECENCY = (
    "level (and 'overall') -> recency bin ('0', '1-4', '5-9', '10+', '5+': steps since the question's objects were "
    "last in view) -> {accuracy, ci95, n}, from the served probe's audit (python -m app.audit); null: not measured"
)


class PosthocAccuracy(BaseModel):
    """A post-hoc probe's measured accuracy, from its saved report."""

    probe_accuracy: dict[str, float] | None
    question_only: dict[str, float]
    n: dict[str, int]
    source: str | None
    temperature: float = Field(1.0, description="its pooled temperature (1: not calibrated)")
    temperatures: dict[str, float] = Field(default_factory=dict, description=_TEMPERATURES)
    calibration: dict[str, LevelCalibration] | None = Field(None, description=_CALIBRATION)
    calibration_source: str | None = None
    by_recency: dict[str, dict[str, dict[str, float | int | list[float] | None]]] | None = Field(
        None, description=_BY_RECENCY
    )
    by_recency_source: str | None = None


class AgentInfo(BaseModel):
    """An agent a session can run."""

    name: str = Field(description="what to pass as ``agent`` to POST /api/sessions or POST /api/compare")
    kind: str
    trained: bool
    probe_trained: bool
    untrained: bool
    source: str = Field(description="'checkpoint <name>' or 'untrained (<preset> preset)': a name, never a path")
    frame: list[int] = Field(description="egocentric frame size, [width, height]")
    episode_steps: int
    room: str = Field(description="id of the agent's room config: compare mode takes agents of one room")
    shapes: int = Field(description="how many shape types its rooms are drawn from")
    probe_accuracy: dict[str, float] | None = Field(
        description="level (and 'overall') -> the online probe's top-1 accuracy on held-out rooms, read from the "
        "checkpoint's eval.json (agents.evaluate); null: not measured"
    )
    question_only: dict[str, float] = Field(
        description="level (and 'overall') -> the accuracy of the best guess from the question alone"
    )
    accuracy_n: dict[str, int] = Field(description="level -> held-out questions behind probe_accuracy")
    accuracy_source: str | None = Field(description="what measured probe_accuracy (a file name and protocol)")
    temperature: float = Field(1.0, description="the online probe's pooled temperature (1: not calibrated)")
    temperatures: dict[str, float] = Field(default_factory=dict, description="the online probe's " + _TEMPERATURES)
    calibration: dict[str, LevelCalibration] | None = Field(None, description="the online probe's: " + _CALIBRATION)
    calibration_source: str | None = Field(None, description="what measured the online probe's calibration")
    by_recency: dict[str, dict[str, dict[str, float | int | list[float] | None]]] | None = Field(
        None, description="the online probe's accuracy by recency: " + _BY_RECENCY
    )
    by_recency_source: str | None = Field(None, description="what measured the online probe's by_recency")
    probes: list[str] = Field(description="probes a session can answer with: 'online', and 'posthoc' where saved")
    posthoc: PosthocAccuracy | None = Field(
        None, description="the post-hoc probe's figures (agents.probe run --out <checkpoint>/posthoc), if any"
    )
    imagination: bool = Field(
        False, description="whether it has a generative model to imagine with (GET /api/sessions/{id}/imagination.png)"
    )


class Failure(BaseModel):
    """A held-out moment where the probe was confident and wrong (``python -m app.audit``)."""

    seed: int = Field(description="the room's seed (held-out rooms have seeds of 2**32 and above)")
    level: str = Field(description="the question's template; with the seed it fixes the room a session draws")
    step: int = Field(description="the step whose state answered (the frame of the episode's last action)")
    question: str
    answer: str = Field(description="the probe's top answer")
    truth: str = Field(description="the right answer")
    confidence: float = Field(description="the probability the page's bar gave its answer (served temperature)")
    p_truth: float = Field(description="the probability it gave the right answer")
    recency: int | None = Field(description="steps since the question's objects were last in view; null: one never")
    probe: str
    url: str = Field(description="the page's URL of this moment: a session on the seed and level, at the step")


class FailureList(BaseModel):
    agent: str
    probe: str
    source: str | None = Field(description="what measured them (the audit's file and protocol)")
    total: int = Field(description="confident wrong answers the audit kept (the list shows the first `limit`)")
    failures: list[Failure] = Field(description="most confident first")


class MemoryPoint(BaseModel):
    step: int
    p_right: float = Field(description="the probe's probability of the right answer on this step's state")
    steps_since: int | None = Field(
        description="steps since the question's objects were last in view then (0: all in view); null: one not yet"
    )


class Memory(BaseModel):
    """One question over the episode so far: P(right answer) against the steps since its objects were in view."""

    episode: int
    step: int
    question: str
    level: str | None
    probe: str
    ground_truth: str | None
    no_answer: str | None = Field(description="why the question has no right answer here (then no points)")
    objects: list[int] = Field(description="the objects (indices into the knowledge's list) the question is about")
    seen_from: int | None = Field(description="the step from which what was in view is tracked; null: not tracked")
    points: list[MemoryPoint] = Field(description="one per kept step of the episode, oldest first")
    by_recency: dict[str, dict[str, float | int | list[float] | None]] | None = Field(
        description="the agent's held-out accuracy per recency bin for this level (its audit); null: not measured"
    )


class AgentList(BaseModel):
    agents: list[AgentInfo]
    default: str = Field(description="the agent of a session created without ``agent``")
    compare_sizes: list[int] = Field(description="how many agents a compare group may hold")


class CompareRequest(RequestBody):
    """Compare mode: 2 or 3 different agents in the same room, each acting with its own policy."""

    agents: list[str] = Field(min_length=2, max_length=3, description="agent names (GET /api/agents)")
    seed: int | None = Field(
        None, strict=True, ge=0, le=2**31 - 1, description="room seed shared by all; random when absent"
    )
    level: str | None = Field(None, description="question level (template) to suggest; random if absent")


class CompareGroup(BaseModel):
    """The sessions of a compare group, in the order of the request's agents."""

    group: str
    seed: int
    level: str
    sessions: list[CreatedSession] = Field(description="each with its own token")
