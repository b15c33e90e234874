"""Stage results on disk, found by content key (issue 11).

An entry is ``<root>/<stage>/<key[:2]>/<key>.entry``: a magic line, the SHA-256 of the stage, the key
and the payload together, and the payload (a pickle of the stage's frozen result). The checksum binds
the entry to its key: an entry copied over another's name fails it, like a damaged one. It is
written under a temporary name in the same folder and hard-linked into place, so

* a reader never sees a partial entry (the name appears only when the bytes are complete);
* two processes filling one entry at once leave one valid entry: the first link wins, the loser
  drops its copy (both computed the same bytes: stages are pure);
* a corrupt or truncated entry (a full disk, a copy gone wrong) fails its checksum, is reported
  as a warning, removed and recomputed: never a crash, never a wrong result.

A hit refreshes the entry's modification time, which ``prune`` uses as "last used". Every
process counts its hits and misses per stage (:class:`CacheStats`); the commands record them in
``<root>/last-run.json`` for ``crackle cache info``.

A cache folder is marked as crackle's by ``CACHEDIR.TAG`` (the Cache Directory Tagging
Specification's tag, which backup tools also honour), written when crackle creates the folder or
adopts an empty one. crackle stores entries only in a marked folder (or one holding nothing but
entries of an older crackle, which it marks), and ``clear`` and ``prune`` remove only files named
as entries are, refusing a folder that is not a cache: ``--cache ~`` removes nothing of the user's.

The cache is trusted local storage (pickles run code when loaded): share it only between the
machines of one farm, as one would share the renders themselves.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import stat
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from pipeline.atomic import PREFIX, remove_stale_temporaries, share_like_a_new_file, temporary_in, write_atomically
from pipeline.errors import CrackleError

MAGIC = b"crackle-cache 2\n"
#: Entries of crackle before the checksum covered the key: read as misses, replaced when written.
OLD_MAGICS = (b"crackle-cache 1\n",)
MARKER = "CACHEDIR.TAG"
MARKER_TEXT = (
    "Signature: 8a477f597d28d172789f06886806bc55\n"
    "# This file is a cache directory tag created by crackle (its stage cache).\n"
    "# crackle cache clear and prune remove only crackle's entries in this folder.\n"
    "# For information about cache directory tags see https://bford.info/cachedir/\n"
)
#: What crackle's own files in a cache folder are named: ``<stage>/<key[:2]>/<key>.entry``.
STAGE_NAME = re.compile(r"[a-z][a-z0-9_]*")
ENTRY_NAME = re.compile(r"[0-9a-f]{16,128}\.entry")
#: Largest size ``prune --max-size`` takes: an exbibyte.
MAX_SIZE = 2**60
SUFFIX = ".entry"
LAST_RUN = "last-run.json"
SIZE_UNITS = {
    "": 1,
    "b": 1,
    "k": 1024,
    "kb": 1024,
    "m": 1024**2,
    "mb": 1024**2,
    "g": 1024**3,
    "gb": 1024**3,
    "t": 1024**4,
    "tb": 1024**4,
}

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
    """``"500M"``, ``"2G"``, ``"1.5gb"``, ``"4096"`` as bytes (binary units), at most :data:`MAX_SIZE`.

    Raises:
        CacheError: not a size, or beyond an exbibyte (a typo: 310 digits overflow a float).
    """
    from decimal import Decimal

    match = re.fullmatch(r"\s*([0-9]{1,40}(?:\.[0-9]{0,40})?)\s*([a-zA-Z]*)\s*", str(text)[:200])
    unit = match.group(2).lower() if match else None
    if match is None or unit not in SIZE_UNITS:
        raise CacheError(f"--max-size {_shown(text)}: give a size such as 500M, 2G or 4096 (bytes)")
    size = int(Decimal(match.group(1)) * SIZE_UNITS[unit])  # exact: no float overflow or rounding
    if size > MAX_SIZE:
        raise CacheError(f"--max-size {_shown(text)}: at most 1 EiB ({MAX_SIZE} bytes); give a size such as 500M or 2G")
    return size


def _shown(text: str) -> str:
    text = repr(str(text))
    return text if len(text) <= 40 else text[:37] + "..."


def folder_kind(root: Path) -> str:
    """What ``root`` is, for the cache: ``"missing"``, ``"empty"``, ``"cache"`` (marked),
    ``"legacy"`` (unmarked, but holding only files named as crackle's entries and its run
    record: a cache of a crackle before markers), ``"file"`` (not a folder) or ``"foreign"``."""
    root = Path(root)
    try:
        if not root.exists():
            return "missing"
        if not root.is_dir():
            return "file"
        if (root / MARKER).is_file() and "crackle" in (root / MARKER).read_text(errors="replace")[:4096]:
            return "cache"
        names = [entry.name for entry in root.iterdir()]
    except OSError:
        return "foreign"
    if not names:
        return "empty"
    for name in names:
        if name == LAST_RUN:
            continue
        folder = root / name
        if not (STAGE_NAME.fullmatch(name) and folder.is_dir() and not folder.is_symlink()):
            return "foreign"
        try:
            if not any(folder.iterdir()):
                return "foreign"  # an empty folder that merely has a stage's kind of name
            for bucket in folder.iterdir():
                if not (re.fullmatch(r"[0-9a-f]{2}", bucket.name) and bucket.is_dir() and not bucket.is_symlink()):
                    return "foreign"
                if any(not (ENTRY_NAME.fullmatch(f.name) or f.name.startswith(PREFIX)) for f in bucket.iterdir()):
                    return "foreign"
        except OSError:
            return "foreign"
    return "legacy"


def _checksum(stage: str, key: str, payload: bytes) -> bytes:
    """What an entry's checksum covers: its stage and key as well as its bytes."""
    return hashlib.sha256(f"{stage}\0{key}\0".encode() + payload).digest()


@dataclass(frozen=True)
class Removal:
    """What ``prune`` or ``clear`` did: entries and bytes removed, and those it could not remove
    (``failed``, with the first reason)."""

    removed: int
    removed_bytes: int
    failed: int = 0
    failed_bytes: int = 0
    reason: str | None = None


@dataclass
class CacheStats:
    """Hits, misses and seconds spent computing, per stage, in this process."""

    hits: dict[str, int] = field(default_factory=dict)
    misses: dict[str, int] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    corrupt: int = 0

    def as_dict(self) -> dict[str, Any]:
        stages = sorted(set(self.hits) | set(self.misses) | set(self.seconds))
        return {
            stage: {
                "hits": self.hits.get(stage, 0),
                "misses": self.misses.get(stage, 0),
                "seconds": round(self.seconds.get(stage, 0.0), 4),
            }
            for stage in stages
        }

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
        self._claimed = False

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
        if blob.startswith(OLD_MAGICS):  # an older crackle's entry: a miss, replaced when stored
            path.unlink(missing_ok=True)
            return _MISSING
        payload = blob[len(MAGIC) + 32 :]
        if not blob.startswith(MAGIC) or _checksum(stage, key, payload) != blob[len(MAGIC) : len(MAGIC) + 32]:
            self._drop_corrupt(
                path, "its checksum does not match its key and bytes (truncated, damaged, or another entry copied over it)"
            )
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

    def _claim(self) -> str | None:
        """Make sure the root is crackle's before anything is stored in it: create and mark a new or
        empty folder, mark a legacy cache; None when it may be written, else why not."""
        assert self.root is not None
        if self._claimed:
            return None
        kind = folder_kind(self.root)
        if kind == "foreign":
            return (
                f"{self.root} holds files that are not crackle's and no {MARKER}: it is not a crackle cache; "
                "give --cache a new or empty folder"
            )
        if kind == "file":
            return f"{self.root} is a file, not a folder"
        if kind != "cache":
            try:
                self.root.mkdir(parents=True, exist_ok=True)
                write_atomically(self.root / MARKER, MARKER_TEXT)
            except (OSError, CrackleError) as error:
                return str(error)
        self._claimed = True
        return None

    def write(self, stage: str, key: str, value: object) -> None:
        """Store ``value``; the first complete writer of a key wins. A cache that cannot be
        written (full disk, read-only, a folder that is not a cache) is reported once and then
        left alone: the run goes on."""
        if self.root is None:
            return
        refused = self._claim()
        if refused:
            self.warn(f"cannot use the cache: {refused}; going on without storing anything (use --cache DIR or --no-cache)")
            self.root = None
            return
        path = self.entry_path(stage, key)
        payload = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        temporary = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            handle, temporary = temporary_in(path.parent, key[:16], SUFFIX)
            with os.fdopen(handle, "wb") as stream:
                stream.write(MAGIC + _checksum(stage, key, payload) + payload)
            share_like_a_new_file(temporary)
            try:
                os.link(temporary, path)
            except FileExistsError:
                pass  # another process stored the same result first
        except OSError as error:
            self.warn(
                f"cannot write the cache entry {path}: {error.strerror or error}; "
                "going on without storing it (use --cache DIR or --no-cache)"
            )
            self.root = None
        finally:
            if temporary is not None:
                Path(temporary).unlink(missing_ok=True)

    # --- housekeeping: crackle cache info / prune / clear ------------------------------------------

    def entries(self) -> list[tuple[str, Path, int, float]]:
        """``(stage, path, bytes, last used)`` of every entry: files named as entries are, in a
        stage folder's buckets (nothing else in the folder is crackle's)."""
        if self.root is None or not self.root.is_dir():
            return []
        found = []
        try:
            stage_folders = sorted(
                p for p in self.root.iterdir() if STAGE_NAME.fullmatch(p.name) and p.is_dir() and not p.is_symlink()
            )
        except OSError:
            return []
        for stage_folder in stage_folders:
            for path in stage_folder.glob(f"[0-9a-f][0-9a-f]/*{SUFFIX}"):
                if not ENTRY_NAME.fullmatch(path.name) or path.parent.is_symlink():
                    continue
                try:
                    status = path.lstat()
                except OSError:
                    continue
                if stat.S_ISREG(status.st_mode):
                    found.append((stage_folder.name, path, status.st_size, status.st_mtime))
        return found

    def info(self) -> dict[str, Any]:
        """Entries and bytes per stage, and the last recorded run's hits and misses.

        Raises:
            CacheError: the folder exists but is not a crackle cache.
        """
        self._require_cache("describe")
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
        return {"root": str(self.root), "stages": stages, "bytes": sum(r["bytes"] for r in stages.values()), "last_run": last_run}

    def _require_cache(self, action: str) -> bool:
        """True when the root is a crackle cache (marked, or an unmarked one of an older crackle),
        False when it does not exist. Raises :class:`CacheError` for anything else: crackle
        touches no folder that is not its own."""
        if self.root is None:
            return False
        kind = folder_kind(self.root)
        if kind in ("missing", "empty"):
            return False
        if kind == "file":
            raise CacheError(f"--cache {self.root}: is a file, not a cache folder; crackle will not {action} it")
        if kind == "foreign":
            raise CacheError(
                f"--cache {self.root}: is not a crackle cache (no {MARKER} written by crackle, and it holds "
                f"files that are not cache entries); crackle will not {action} it. Check the folder "
                "(--cache or $CRACKLE_CACHE), or remove it yourself"
            )
        return True

    def _remove(self, chosen: list[tuple[str, Path, int, float]]) -> Removal:
        removed = removed_bytes = failed = failed_bytes = 0
        reason = None
        for _, path, size, _ in chosen:
            try:
                path.unlink()
            except FileNotFoundError:
                continue  # another process removed it first
            except OSError as error:
                failed += 1
                failed_bytes += size
                reason = reason or f"{path}: {error.strerror or error}"
                continue
            removed += 1
            removed_bytes += size
        self._remove_empty_folders()
        return Removal(removed, removed_bytes, failed, failed_bytes, reason)

    def _remove_empty_folders(self) -> None:
        """Bucket and stage folders left empty (``rmdir``: a folder holding anything stays)."""
        assert self.root is not None
        for stage_folder in [p for p in self.root.iterdir() if STAGE_NAME.fullmatch(p.name) and p.is_dir()]:
            for bucket in stage_folder.glob("[0-9a-f][0-9a-f]"):
                remove_stale_temporaries(bucket)  # only dead processes' temporaries
                try:
                    bucket.rmdir()
                except OSError:
                    pass
            try:
                stage_folder.rmdir()
            except OSError:
                pass

    def prune(self, max_bytes: int) -> Removal:
        """Remove least recently used entries until at most ``max_bytes`` remain.

        Raises:
            CacheError: the folder is not a crackle cache.
        """
        if not self._require_cache("prune"):
            return Removal(0, 0)
        entries = sorted(self.entries(), key=lambda entry: entry[3])
        total = sum(entry[2] for entry in entries)
        chosen = []
        for entry in entries:
            if total <= max_bytes:
                break
            chosen.append(entry)
            total -= entry[2]
        return self._remove(chosen)

    def clear(self) -> Removal:
        """Remove every entry and the last run's record (the folder and its marker stay).

        Raises:
            CacheError: the folder is not a crackle cache.
        """
        if not self._require_cache("clear"):
            return Removal(0, 0)
        removal = self._remove(self.entries())
        try:
            (self.root / LAST_RUN).unlink(missing_ok=True)
        except OSError:
            pass
        return removal

    def record_run(self, command: str, stages: Mapping[str, Any] | None = None) -> None:
        """Write this run's hits and misses for ``crackle cache info`` (best effort): ``stages``
        as :meth:`CacheStats.as_dict` gives them (a farm's, summed over its workers), else this
        process's."""
        if self.root is None or self._claim():
            return
        record = {
            "command": command,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "stages": dict(stages) if stages is not None else self.stats.as_dict(),
        }
        try:
            write_atomically(self.root / LAST_RUN, json.dumps(record, indent=1) + "\n")
        except CrackleError:
            pass


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


_MISSING = _Missing()
