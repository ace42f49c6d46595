"""How far to trust what the probe says (issue 33): where the served probe fails, and what it keeps of an object.

* ``GET /api/agents/{name}/failures``: held-out moments where the agent's probe was confident and wrong, from its
  audit (:mod:`app.audit`, ``<checkpoint>/audit.json``), each with the URL that opens it in the page;
* ``GET /api/sessions/{id}/memory?question=...``: the probe's probability of the question's right answer at every
  kept step of the episode so far, beside the steps since the question's objects were last in view
  (:mod:`app.memory`), and the agent's held-out accuracy by recency bin for the question's level.

The reliability diagram needs no route of its own: ``GET /api/agents`` carries each level's bins before and after
calibration (``calibration``) and the question-only line (``question_only``).
"""

from __future__ import annotations

from typing import Annotated, Literal
from urllib.parse import urlencode

from fastapi import APIRouter, HTTPException, Query

from app.accuracy import AUDIT_FILE, failures
from app.deps import Agents, LiveSession, Settings
from app.memory import memory
from app.questions import QuestionRejected, check_question
from app.schemas import FailureList, Memory, QuestionProblem

router = APIRouter(tags=["trust"])
MAX_FAILURES = 100


def moment_url(agent: str, seed: int, level: str, question: str, step: int, probe: str) -> str:
    """The page's URL of one moment: a session of ``agent`` on the room of ``seed`` and ``level``, stepped to
    ``step``, asked ``question`` by ``probe`` (the one place this format is written: static/trust.js reads it)."""
    query = {"agent": agent, "seed": seed, "level": level, "probe": probe, "q": question, "step": step}
    return "/?" + urlencode(query)


@router.get(
    "/api/agents/{name}/failures",
    response_model=FailureList,
    responses={404: {"description": "no such agent, no such probe of it, or no audit of that probe"}},
)
def list_failures(
    name: str,
    agents: Agents,
    probe: Annotated[
        Literal["online", "posthoc"] | None,
        Query(description="whose failures: 'online' or 'posthoc'; absent: the probe a session answers with first"),
    ] = None,
    limit: Annotated[int, Query(ge=1, le=MAX_FAILURES, description="most moments listed")] = 20,
) -> dict[str, object]:
    """The most confident wrong answers of the agent's probe on held-out rooms, most confident first: each the
    room's seed and level, the step, the question, the probe's answer and confidence, the truth, and its URL."""
    agent = agents.get(name)
    if agent is None:
        raise HTTPException(404, f"no agent {name!r}; GET /api/agents lists them: {', '.join(agents)}")
    kind = probe or agent.probe_kinds[-1]  # a session answers with the post-hoc probe where there is one
    if kind not in agent.probe_kinds:
        raise HTTPException(404, f"agent {name!r} has no {kind} probe; it has {', '.join(agent.probe_kinds)}")
    found = failures(agent.folder, kind)
    if found is None:
        raise HTTPException(
            404,
            f"agent {name!r} has no audit of its {kind} probe: run `python -m app.audit --checkpoint <its folder> "
            f"--out <its folder>/{AUDIT_FILE}` to measure where it fails",
        )
    moments, source = found
    listed = [
        {**m, "probe": kind, "url": moment_url(agent.name, m["seed"], m["level"], m["question"], m["step"], kind)}
        for m in moments[:limit]
    ]
    return {"agent": agent.name, "probe": kind, "source": source, "total": len(moments), "failures": listed}


@router.get(
    "/api/sessions/{session_id}/memory",
    response_model=Memory,
    responses={
        404: {"description": "no such session"},
        401: {"description": "no session token"},
        403: {"description": "not this session's token"},
        422: {"model": dict[str, QuestionProblem], "description": "a question to fix"},
    },
)
def read_memory(
    session: LiveSession,
    settings: Settings,
    question: Annotated[str, Query(description="an English question, e.g. 'What is the color of the chair?'")],
) -> dict[str, object]:
    """The probe's P(right answer) to ``question`` at every kept step of the episode so far, and the steps since
    the question's objects were last in view at each (null: one not in view yet, or not tracked)."""
    try:
        typed = check_question(question, session.agent.vocab, settings.max_question_chars)
    except QuestionRejected as e:
        raise HTTPException(422, e.detail()) from None
    snap = session.snapshot()
    kept = [k for k in session.history.steps() if k.snapshot.episode == snap.episode]
    probe = session.probe
    figures = session.agent.accuracy if probe == "online" else session.agent.posthoc
    recency = (figures.by_recency or {}).get(typed.level or "") if figures is not None else None
    return {
        "episode": snap.episode,
        "step": snap.step,
        "question": typed.text,
        "probe": probe,
        "no_answer": session.no_answer(typed, snap),
        "seen_from": snap.knowledge.get("seen_from") if snap.knowledge else None,
        "by_recency": recency,
        **memory(session.agent, kept, typed, session.ground_truth(typed, snap), probe),
    }
