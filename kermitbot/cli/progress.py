"""Progress bars on long work (tqdm), or none with ``--quiet``."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sized
from typing import TypeVar

T = TypeVar("T")


def progress_bar(quiet: bool, unit: str) -> Callable[[Iterable[T], str], Iterable[T]]:
    """Wraps an iterable in a labelled bar counting ``unit``s (its length, if it has one)."""

    def wrap(items: Iterable[T], label: str) -> Iterable[T]:
        if quiet:
            return items
        from tqdm import tqdm

        total = len(items) if isinstance(items, Sized) else None
        bar: Iterable[T] = tqdm(items, desc=label, unit=unit, total=total)
        return bar

    return wrap
