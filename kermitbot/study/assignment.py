"""The balanced assignment rule, shared by the live study and the simulated one."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Protocol, TypeVar


class Named(Protocol):
    @property
    def name(self) -> str: ...


NamedT = TypeVar("NamedT", bound=Named)


def balanced_choice(
    conditions: Sequence[NamedT], counts: Mapping[str, int], draw: Callable[[int], int]
) -> tuple[NamedT, list[NamedT]]:
    """The balanced assignment rule: among the conditions with the fewest participants
    (``counts`` by name), the one at index ``draw(len(candidates))``; and the candidates."""
    fewest = min(counts[c.name] for c in conditions)
    candidates = [c for c in conditions if counts[c.name] == fewest]
    return candidates[draw(len(candidates))], candidates
