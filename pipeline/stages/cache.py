"""Stage results on disk, found by content key (issue 11).

An entry is ``<root>/<stage>/<key[:2]>/<key>.entry``: a magic line, the SHA-256 of the payload and
the payload (a pickle of the stage's frozen result). It is written under a temporary name in the
same folder and hard-linked into place, so

* a reader never sees a partial entry (the name appears only when the bytes are complete);
* two processes filling one entry at once leave one valid entry: the first link wins, the loser
  drops its copy (both computed the same bytes: stages are pure);
* a corrupt or truncated entry (a full disk, a copy gone wrong) fails its checksum, is reported
  as a warning, removed and recomputed: never a crash, never a wrong result.

A hit refreshes the entry's modification time, which ``prune`` uses as "last used". Every
process counts its hits and misses per stage (:class:`CacheStats`); the commands record them in
``<root>/last-run.json`` for ``crackle cache info``.

The cache is trusted local storage (pickles run code when loaded): share it only between the
machines of one farm, as one would share the renders themselves.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from pipeline.atomic import PREFIX, share_like_a_new_file, temporary_in, write_atomically
from pipeline.errors import CrackleError

MAGIC = b"crackle-cache 1\n"
SUFFIX = ".entry"
LAST_RUN = "last-run.json"
SIZE_UNITS = {"": 1, "b": 1, "k": 1024, "kb": 1024, "m": 1024**2, "mb": 1024**2, "g": 1024**3, "gb": 1024**3,
              "t": 1024**4, "tb": 1024**4}

T = TypeVar("T")


class CacheError(CrackleError):
    """The cache folder cannot be used, or a cache command got a bad argument."""


def default_cache_root(environment: Mapping[str, str] | None = None) -> Path:
    """``$CRACKLE_CACHE``, else ``$XDG_CACHE_HOME/crackle``, else ``~/.cache/crackle``."""
    environment = os.environ if environment is None else environment
    if environment.get("CRACKLE_CACHE"):
        return Path(environment["CRACKLE_CACHE"])
    if environment.get("XDG_CACHE_HOME"):
        return Path(environment["XDG_CACHE_HOME"]) / "crackle"
    return Path(environment.get("HOME") or Path.home()) / ".cache" / "crackle"


def parse_size(text: str) -> int:
    """``"500M"``, ``"2G"``, ``"1.5gb"``, ``"4096"`` as bytes (binary units)."""
    match = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?)\s*([a-zA-Z]*)\s*", str(text))
    unit = match.group(2).lower() if match else None
    if match is None or unit not in SIZE_UNITS:
        raise CacheError(f"--max-size {text!r}: give a size such as 500M, 2G or 4096 (bytes)")
    return int(float(match.group(1)) * SIZE_UNITS[unit])


@dataclass
class CacheStats:
    """Hits, misses and seconds spent computing, per stage, in this process."""

    hits: dict[str, int] = field(default_factory=dict)
    misses: dict[str, int] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    corrupt: int = 0

    def as_dict(self) -> dict[str, Any]:
        stages = sorted(set(self.hits) | set(self.misses) | set(self.seconds))
        return {stage: {"hits": self.hits.get(stage, 0), "misses": self.misses.get(stage, 0),
                        "seconds": round(self.seconds.get(stage, 0.0), 4)} for stage in stages}

    def merge(self, other: Mapping[str, Mapping[str, float]]) -> None:
        """Add another process's :meth:`as_dict` (a farm worker's) to these."""
        for stage, numbers in other.items():
            self.hits[stage] = self.hits.get(stage, 0) + int(numbers.get("hits", 0))
            self.misses[stage] = self.misses.get(stage, 0) + int(numbers.get("misses", 0))
            self.seconds[stage] = self.seconds.get(stage, 0.0) + float(numbers.get("seconds", 0.0))


class StageCache:
    """Content-keyed stage results under ``root``; ``root=None`` keeps nothing (``--no-cache``).

    Args:
        root: the cache folder (created when first written).
        warn: called with a message when an entry is corrupt (the CLI prints it on stderr).
    """

    def __init__(self, root: Path | None, warn: Callable[[str], None] | None = None) -> None:
        self.root = None if root is None else Path(root)
        self.warn = warn or (lambda message: None)
        self.stats = CacheStats()

    @property
    def enabled(self) -> bool:
        return self.root is not None

    def entry_path(self, stage: str, key: str) -> Path:
        assert self.root is not None
        return self.root / stage / key[:2] / f"{key}{SUFFIX}"

    def get_or_compute(self, stage: str, key: str, compute: Callable[[], T]) -> T:
        """The stage's value for ``key``: read from disk, or computed, stored and returned."""
        found = self.read(stage, key)
        if found is not _MISSING:
            self.stats.hits[stage] = self.stats.hits.get(stage, 0) + 1
            return found  # type: ignore[return-value]
        self.stats.misses[stage] = self.stats.misses.get(stage, 0) + 1
        began = time.perf_counter()
        value = compute()
        self.stats.seconds[stage] = self.stats.seconds.get(stage, 0.0) + time.perf_counter() - began
        self.write(stage, key, value)
        return value

    def read(self, stage: str, key: str) -> object:
        """The stored value, or the private ``_MISSING`` marker (absent, disabled or corrupt)."""
        if self.root is None:
            return _MISSING
        path = self.entry_path(stage, key)
        try:
            blob = path.read_bytes()
        except OSError:
            return _MISSING
        payload = blob[len(MAGIC) + 32:]
        if not blob.startswith(MAGIC) or hashlib.sha256(payload).digest() != blob[len(MAGIC):len(MAGIC) + 32]:
            self._drop_corrupt(path, "its checksum does not match (truncated or damaged)")
            return _MISSING
        try:
            value = pickle.loads(payload)
        except Exception as error:  # a payload of an older layout of the stage's types
            self._drop_corrupt(path, f"it cannot be read back ({type(error).__name__})")
            return _MISSING
        try:
            os.utime(path)  # last used, for prune
        except OSError:
            pass
        return value

    def _drop_corrupt(self, path: Path, why: str) -> None:
        self.stats.corrupt += 1
        self.warn(f"cache entry {path} is unusable: {why}; recomputing it")
        try:
            path.unlink()
        except OSError:
            pass

    def write(self, stage: str, key: str, value: object) -> None:
        """Store ``value``; the first complete writer of a key wins. A cache that cannot be
        written (full disk, read-only) is reported once and then left alone: the run goes on."""
        if self.root is None:
            return
        path = self.entry_path(stage, key)
        payload = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        temporary = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            handle, temporary = temporary_in(path.parent, key[:16], SUFFIX)
            with os.fdopen(handle, "wb") as stream:
                stream.write(MAGIC + hashlib.sha256(payload).digest() + payload)
            share_like_a_new_file(temporary)
            try:
                os.link(temporary, path)
            except FileExistsError:
                pass  # another process stored the same result first
        except OSError as error:
            self.warn(f"cannot write the cache entry {path}: {error.strerror or error}; "
                      "going on without storing it (use --cache DIR or --no-cache)")
            self.root = None
        finally:
            if temporary is not None:
                Path(temporary).unlink(missing_ok=True)

    # --- housekeeping: crackle cache info / prune / clear ------------------------------------------

    def entries(self) -> list[tuple[str, Path, int, float]]:
        """``(stage, path, bytes, last used)`` of every entry."""
        if self.root is None or not self.root.is_dir():
            return []
        found = []
        for stage_folder in sorted(p for p in self.root.iterdir() if p.is_dir()):
            for path in stage_folder.glob(f"*/*{SUFFIX}"):
                if path.name.startswith(PREFIX):
                    continue
                try:
                    status = path.stat()
                except OSError:
                    continue
                found.append((stage_folder.name, path, status.st_size, status.st_mtime))
        return found

    def info(self) -> dict[str, Any]:
        """Entries and bytes per stage, and the last recorded run's hits and misses."""
        stages: dict[str, dict[str, int]] = {}
        for stage, _, size, _ in self.entries():
            row = stages.setdefault(stage, {"entries": 0, "bytes": 0})
            row["entries"] += 1
            row["bytes"] += size
        last_run = None
        if self.root is not None and (self.root / LAST_RUN).is_file():
            try:
                last_run = json.loads((self.root / LAST_RUN).read_text())
            except (OSError, ValueError):
                last_run = None
        return {"root": str(self.root), "stages": stages, "bytes": sum(r["bytes"] for r in stages.values()),
                "last_run": last_run}

    def prune(self, max_bytes: int) -> tuple[int, int]:
        """Remove least recently used entries until at most ``max_bytes`` remain; returns
        (entries removed, bytes removed)."""
        entries = sorted(self.entries(), key=lambda entry: entry[3])
        total = sum(entry[2] for entry in entries)
        removed = removed_bytes = 0
        for _, path, size, _ in entries:
            if total <= max_bytes:
                break
            try:
                path.unlink()
            except OSError:
                continue
            total -= size
            removed += 1
            removed_bytes += size
        return removed, removed_bytes

    def clear(self) -> int:
        """Remove every entry (and the last run's record); returns the bytes freed."""
        if self.root is None or not self.root.is_dir():
            return 0
        freed = sum(entry[2] for entry in self.entries())
        for stage_folder in [p for p in self.root.iterdir() if p.is_dir()]:
            shutil.rmtree(stage_folder, ignore_errors=True)
        (self.root / LAST_RUN).unlink(missing_ok=True)
        return freed

    def record_run(self, command: str, stages: Mapping[str, Any] | None = None) -> None:
        """Write this run's hits and misses for ``crackle cache info`` (best effort): ``stages``
        as :meth:`CacheStats.as_dict` gives them (a farm's, summed over its workers), else this
        process's."""
        if self.root is None:
            return
        record = {"command": command, "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
                  "stages": dict(stages) if stages is not None else self.stats.as_dict()}
        try:
            write_atomically(self.root / LAST_RUN, json.dumps(record, indent=1) + "\n")
        except CrackleError:
            pass


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


_MISSING = _Missing()
