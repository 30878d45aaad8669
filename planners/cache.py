"""A thread-safe LRU map bounded in **bytes** (and optionally in entries).

Used where a cache's values are arrays whose size depends on the input (line-of-sight maps in
:mod:`hide.planners.visibility`, the server's value maps and parsed grids): a count bound alone lets a
client with large grids grow memory without limit.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class ByteLRU(Generic[K, V]):
    """LRU with a byte budget: ``put`` evicts the least recently used entries until the total fits.

    ``size_of(value)`` gives an entry's bytes; a value larger than the whole budget is not kept.
    """

    def __init__(self, max_bytes: int, size_of: Callable[[V], int], max_entries: int | None = None) -> None:
        if max_bytes < 0 or (max_entries is not None and max_entries < 1):
            raise ValueError(f"bad cache bounds: max_bytes={max_bytes}, max_entries={max_entries}")
        self.max_bytes, self.max_entries, self._size_of = int(max_bytes), max_entries, size_of
        self._data: OrderedDict[K, tuple[V, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def __getstate__(self) -> dict[str, object]:
        # a copy (deepcopy of a planner for its target network, pickling) starts empty: the entries are
        # derived data, and the lock cannot be copied
        return {"max_bytes": self.max_bytes, "max_entries": self.max_entries, "_size_of": self._size_of}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._data = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    @property
    def nbytes(self) -> int:
        """Bytes held now (the sum of ``size_of`` over the entries)."""
        return self._bytes

    def __len__(self) -> int:
        return len(self._data)

    def get(self, key: K) -> V | None:
        with self._lock:
            hit = self._data.get(key)
            if hit is None:
                return None
            self._data.move_to_end(key)
            return hit[0]

    def put(self, key: K, value: V) -> V:
        """Insert (or refresh) ``key`` and return ``value``; evicts to stay within the bounds."""
        size = int(self._size_of(value))
        with self._lock:
            old = self._data.pop(key, None)
            if old is not None:
                self._bytes -= old[1]
            if size > self.max_bytes:
                return value  # would evict everything and still not fit
            self._data[key] = (value, size)
            self._bytes += size
            while self._bytes > self.max_bytes or (self.max_entries is not None and len(self._data) > self.max_entries):
                _, (_, dropped) = self._data.popitem(last=False)
                self._bytes -= dropped
            return value

    def discard(self, predicate: Callable[[K], bool]) -> None:
        """Drop every entry whose key matches ``predicate``."""
        with self._lock:
            for key in [k for k in self._data if predicate(k)]:
                self._bytes -= self._data.pop(key)[1]
