"""Bounded memos: work a process repeats on the same inputs (run after run of a sweep), made once.

One mechanism for the package's caches: :class:`Memo` keeps values by a hashable key (the inputs'
bytes, a file's digest), :class:`IdentityMemo` by the identity of (frozen) objects, for settings
that are costly to hash. Either keeps at most ``size`` entries and drops them all when full: a
process's runs repeat a few inputs at a time, and nothing grows without bound.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any

_MISSING = object()


class Memo:
    """Values made once per key, at most ``size`` kept."""

    def __init__(self, size: int = 64):
        self.size = int(size)
        self._values: dict = {}

    def peek(self, key: Hashable, default: Any = None) -> Any:
        """The value kept for ``key``, or ``default``."""
        return self._values.get(key, default)

    def put(self, key: Hashable, value: Any) -> None:
        """Keep ``value`` for ``key`` (every entry dropped first when full)."""
        if key not in self._values and len(self._values) >= self.size:
            self._values.clear()
        self._values[key] = value

    def get(self, key: Hashable, make: Callable[[], Any]) -> Any:
        """The value kept for ``key``, made by ``make()`` (and kept) the first time."""
        hit = self._values.get(key, _MISSING)
        if hit is _MISSING:
            hit = make()
            self.put(key, hit)
        return hit

    def clear(self) -> None:
        self._values.clear()

    def __len__(self) -> int:
        return len(self._values)


class IdentityMemo(Memo):
    """A :class:`Memo` keyed by a tuple of objects, by their identity (each entry keeps its objects
    alive, so their ``id`` is not reused while it lives)."""

    def get(self, objs: tuple, make: Callable[[], Any]) -> Any:  # type: ignore[override]
        key = tuple(id(o) for o in objs)
        hit = self._values.get(key)
        if hit is not None and all(a is b for a, b in zip(hit[0], objs, strict=True)):
            return hit[1]
        value = make()
        self.put(key, (tuple(objs), value))
        return value
