"""The cache of sweep pieces (chains, tubes, junctions) that stopped changing between the frames of a
growing crack."""

from __future__ import annotations


class SweepCache:
    """Pieces of the previous frame of a sequence, reused while they do not change.

    Entries not used during a frame are dropped at :meth:`next_frame`, so memory stays bounded
    by one frame's pieces however long the sequence (a piece that changed never comes back).
    """

    def __init__(self) -> None:
        self._previous: dict = {}
        self._current: dict = {}

    def get(self, key: tuple) -> object | None:
        value = self._current.get(key)
        if value is None:
            value = self._previous.get(key)
            if value is not None:
                self._current[key] = value
        return value

    def put(self, key: tuple, value: object) -> None:
        self._current[key] = value

    def next_frame(self) -> None:
        self._previous, self._current = self._current, {}

    def __len__(self) -> int:
        return len(self._current) + len(self._previous)
