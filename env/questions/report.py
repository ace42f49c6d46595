"""The question suite's command-line reports: ``stats`` and ``sample`` (paper, Table 1 and Section 5.1).

``stats``: per level, the template-space size, the mean number of valid questions
per room (the many-questions mode, over rooms drawn without a constraint), the
answer entropy (bits) and question-only ceiling of the balanced episode sampler
(exact), and the same two figures for the unbalanced many-questions mode
(measured over the rooms, ``*_unbalanced``).
``sample``: one room's objects and every valid question with its answer.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from env.config import EnvConfig
from env.questions.balance import answer_entropy, measured_stats, question_only_ceiling
from env.questions.config import QuestionConfig
from env.questions.generate import enumerate_questions
from env.questions.sample import RoomSampler, scene_sampler
from env.questions.templates import LEVELS, template_space
from env.scene import ObjectSpec


def draw_rooms(
    rng: np.random.Generator, env_cfg: EnvConfig, n_rooms: int, draw_room: RoomSampler = scene_sampler
) -> list[list[ObjectSpec]]:
    """Rooms without a constraint, the number of objects uniform in the room's range."""
    sizes = rng.integers(env_cfg.min_objects, env_cfg.max_objects + 1, size=n_rooms)
    return [draw_room(rng, env_cfg, None, int(n)) for n in sizes]


def question_stats(
    env_cfg: EnvConfig,
    qcfg: QuestionConfig | None = None,
    n_rooms: int = 200,
    seed: int = 0,
    split: str = "all",
    draw_room: RoomSampler = scene_sampler,
) -> dict[str, dict[str, float]]:
    """The ``stats`` report: one dict per level codename (see the module docstring)."""
    qcfg = qcfg or QuestionConfig.for_env(env_cfg)
    rooms = draw_rooms(np.random.default_rng(seed), env_cfg, n_rooms, draw_room)
    measured = measured_stats([enumerate_questions(room, qcfg, split) for room in rooms], split, qcfg)
    report: dict[str, dict[str, float]] = {}
    for level in LEVELS:
        report[level] = {
            "template_space": template_space(level, qcfg.count_values, qcfg.shapes),
            "questions_per_room": round(measured[level]["questions_per_room"], 2),
            "answer_entropy": round(answer_entropy(level, split, qcfg), 4),
            "question_only_ceiling": round(question_only_ceiling(level, split, qcfg), 4),
            "answer_entropy_unbalanced": round(measured[level]["answer_entropy_unbalanced"], 4),
            "question_only_ceiling_unbalanced": round(measured[level]["question_only_ceiling_unbalanced"], 4),
        }
    return report


def format_stats(report: dict[str, dict[str, float]]) -> str:
    """The ``stats`` report as an aligned text table."""
    columns = list(next(iter(report.values())))
    widths = [len(c) + 2 for c in columns]
    header = f"{'level':<16}" + "".join(f"{c:>{w}}" for c, w in zip(columns, widths, strict=True))
    rows = [
        f"{level:<16}" + "".join(f"{row[c]:>{w}}" for c, w in zip(columns, widths, strict=True))
        for level, row in report.items()
    ]
    return "\n".join([header, *rows])


def room_report(
    seed: int,
    env_cfg: EnvConfig,
    qcfg: QuestionConfig | None = None,
    split: str = "all",
    draw_room: RoomSampler = scene_sampler,
) -> dict[str, Any]:
    """The ``sample`` report: ``{"objects": [...], "questions": [{"level", "question", "answer"}]}``."""
    qcfg = qcfg or QuestionConfig.for_env(env_cfg)
    (objects,) = draw_rooms(np.random.default_rng(seed), env_cfg, 1, draw_room)
    return {
        "objects": [
            {
                "shape": o.shape,
                "color": o.color,
                "size": o.size,
                "position": [round(float(x), 3) for x in o.position],
            }
            for o in objects
        ],
        "questions": [
            {"level": q.level, "question": q.text, "answer": q.answer}
            for q in enumerate_questions(objects, qcfg, split)
        ],
    }


def format_room(report: dict[str, Any]) -> str:
    """The ``sample`` report as text: one line per object, then one per question."""
    lines = [f"{len(report['objects'])} objects:"]
    for o in report["objects"]:
        x, y = o["position"]
        lines.append(f"  {o['size']} {o['color']} {o['shape']} at ({x:.2f}, {y:.2f})")
    lines.append(f"{len(report['questions'])} questions:")
    lines.extend(f"  [{q['level']}] {q['question']} {q['answer']}" for q in report["questions"])
    return "\n".join(lines)
