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
        self._frame: object = None

    def get(self, key: tuple) -> object | None:
        value = self._current.get(key)
        if value is None:
            value = self._previous.get(key)
            if value is not None:
                self._current[key] = value
        return value

    def put(self, key: tuple, value: object) -> None:
        self._current[key] = value

    def next_frame(self, frame: object = None) -> None:
        """Start a frame. ``frame`` names it (a time): naming the frame already started starts
        nothing, so two passes over one time (``crackle edit`` shows a change's carving volume,
        then carves) share that frame's entries; None always starts a new one."""
        if frame is not None and frame == self._frame:
            return
        self._frame = frame
        self._previous, self._current = self._current, {}

    def __len__(self) -> int:
        return len(self._current) + len(self._previous)
