"""The service's cache of computed answers, bounded by their size in bytes."""

from __future__ import annotations

from collections import OrderedDict
from typing import Any


class AnswerCache:
    """Least recently used answers, bounded by their total size in bytes rather than their count (a reference
    may be a few kB or, at the largest rate and period count, tens of MB). Keyed on a request's exact parameters
    and the library's sha256, so a kept answer is the one a fresh computation would give."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self.size = 0
        self._items: OrderedDict[tuple[Any, ...], tuple[Any, int]] = OrderedDict()

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: tuple[Any, ...]) -> Any:
        item = self._items.get(key)
        if item is None:
            return None
        self._items.move_to_end(key)
        return item[0]

    def put(self, key: tuple[Any, ...], value: Any, size: int) -> None:
        """Keep ``value`` (``size`` bytes), dropping the least recently used answers beyond the bound."""
        if size > self.max_bytes:
            return
        old = self._items.pop(key, None)
        if old is not None:
            self.size -= old[1]
        self._items[key] = (value, size)
        self.size += size
        while self.size > self.max_bytes:
            _, (_, dropped) = self._items.popitem(last=False)
            self.size -= dropped
