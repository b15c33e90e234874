"""Work that must never block the page: one background thread per kind of job, the latest wins.

A slider being dragged asks for new geometry many times a second; the editor submits each
request here. While a job runs, newer requests replace each other in one pending slot, so at most
one job waits and it is always the newest; a running job asks ``stale()`` between its steps and
stops early when a newer one has been submitted, and its result is then dropped.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable

#: A job: called with ``stale``, which returns True once a newer job has been submitted.
Job = Callable[[Callable[[], bool]], None]


class LatestWins:
    """A worker thread running the most recently submitted job (see the module docstring).

    Args:
        name: the thread's name (shown in tracebacks).
        on_error: called with the traceback text of a job that raised (the job is then done).
    """

    def __init__(self, name: str, on_error: Callable[[str], None] | None = None) -> None:
        self._condition = threading.Condition()
        self._pending: tuple[int, Job] | None = None
        self._submitted = 0
        self._running = False
        self._closed = False
        self._on_error = on_error
        self.completed = 0
        self.dropped = 0
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Job) -> int:
        """Queue ``job``, replacing a job still waiting; returns its generation number."""
        with self._condition:
            if self._pending is not None:
                self.dropped += 1
            self._submitted += 1
            self._pending = (self._submitted, job)
            self._condition.notify_all()
            return self._submitted

    def idle(self, timeout: float | None = None) -> bool:
        """Wait until nothing runs or waits; False when ``timeout`` (seconds) passed first."""
        with self._condition:
            return self._condition.wait_for(lambda: self._pending is None and not self._running, timeout)

    def close(self) -> None:
        with self._condition:
            self._closed = True
            self._pending = None
            self._condition.notify_all()
        self._thread.join(timeout=5)

    def _loop(self) -> None:
        while True:
            with self._condition:
                self._condition.wait_for(lambda: self._pending is not None or self._closed)
                if self._closed:
                    return
                assert self._pending is not None
                generation, job = self._pending
                self._pending = None
                self._running = True

            def stale(generation: int = generation) -> bool:
                return self._submitted != generation or self._closed

            try:
                job(stale)
            except Exception:  # noqa: BLE001 - a failed job must not kill the worker
                if self._on_error is not None:
                    self._on_error(traceback.format_exc())
            finally:
                with self._condition:
                    self._running = False
                    self.completed += 1
                    self._condition.notify_all()
