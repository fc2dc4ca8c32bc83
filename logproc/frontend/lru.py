"""A loader with the most recently used values kept: flat memory along long missions."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class LruLoader(Generic[K, V]):
    """``loader(key)`` is ``load(key)``, with the last ``capacity`` values used kept."""

    def __init__(self, load: Callable[[K], V], capacity: int) -> None:
        self._load, self._capacity = load, capacity
        self._kept: OrderedDict[K, V] = OrderedDict()

    def __call__(self, key: K) -> V:
        if key in self._kept:
            self._kept.move_to_end(key)
            return self._kept[key]
        value = self._load(key)
        self._kept[key] = value
        if len(self._kept) > self._capacity:
            self._kept.popitem(last=False)
        return value
