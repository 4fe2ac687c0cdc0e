"""The questions participants answer after training, as data: the survey page is drawn from
them, the answers read by them, the bots answer them, and every experiment stores the
questions it was created with (``Experiment.settings["survey"]``, in the export), so that its
data says what was asked even after the questions here change."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, Literal

from kermitbot.study.i18n import N_

MAX_ANSWER = 4000
"""Characters of an answer kept."""


@dataclass(frozen=True)
class Question:
    key: str
    """The answer's ``question`` column."""
    text: str
    widget: Literal["text", "scale"]
    """``text``: a free answer of ``lines`` lines; ``scale``: one of ``choices``, as radios."""
    choices: tuple[str, ...] = ()
    lines: int = 3

    def answer(self, raw: str) -> str:
        """What is stored of a submitted answer: a text cut at ``MAX_ANSWER`` characters, a
        scale answer only if it is one of the choices (else unanswered, empty)."""
        if self.widget == "scale":
            return raw if raw in self.choices else ""
        return raw[:MAX_ANSWER]

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "choices": list(self.choices)}  # as JSON stores it

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Question:
        return cls(**{**data, "choices": tuple(data.get("choices", ()))})


SURVEY: tuple[Question, ...] = (
    Question(
        "strategy", N_("How did you decide when to reward and when to punish Kermitbot?"), "text"
    ),
    Question(
        "learning",
        N_("How well did Kermitbot learn from you? (1 = not at all, 5 = very well)"),
        "scale",
        choices=("1", "2", "3", "4", "5"),
    ),
    Question(
        "problems",
        N_("Did anything go wrong (for example, the page froze or keys did not work)?"),
        "text",
        lines=2,
    ),
)


def questions_of(settings: Mapping[str, Any]) -> tuple[Question, ...]:
    """An experiment's questions: those it was created with (experiments created before
    questions were stored asked today's)."""
    stored = settings.get("survey")
    return SURVEY if stored is None else tuple(Question.from_dict(q) for q in stored)


def read_answers(questions: tuple[Question, ...], form: Mapping[str, Any]) -> dict[str, str]:
    return {q.key: q.answer(str(form.get(q.key, ""))) for q in questions}
