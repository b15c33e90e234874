"""Atomic file writes: a reader never sees half a file, and a failure leaves nothing behind.

A temporary file is written beside the target and renamed onto it. Its name says whose it is
(``.crackle-tmp.<host>.<pid>.<name>.<random><suffix>``), so that a later write into the same
folder removes the temporaries of processes on this host that were killed before they could
clean up (SIGKILL, power loss), and never those of a live process (a farm writes frames into one
folder from many processes). Files get the permissions the umask gives (``mkstemp`` alone makes
them 0600, unreadable to the other users of a farm).
"""

from __future__ import annotations

import ctypes
import errno
import os
import shutil
import socket
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from pipeline.errors import CrackleError

PREFIX = ".crackle-tmp."


class OutputError(CrackleError):
    """An output file cannot be written (disk full, no permission, a folder in the way)."""


def _host() -> str:
    return socket.gethostname().replace(".", "_") or "host"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's live process
    return True


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Remove this host's crackle temporaries in ``folder`` whose process has died; returns them."""
    removed = []
    host = _host()
    try:
        entries = list(Path(folder).glob(PREFIX + "*"))
    except OSError:
        return removed
    for entry in entries:
        parts = entry.name[len(PREFIX) :].split(".")
        if len(parts) < 3 or parts[0] != host or not parts[1].isdigit():
            continue
        if int(parts[1]) != os.getpid() and not _alive(int(parts[1])):
            try:
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)  # a killed bless's staging folder, or a swapped-out old set
                else:
                    entry.unlink()
                removed.append(entry)
            except OSError:
                pass
    return removed


def temporary_in(folder: Path, stem: str, suffix: str) -> tuple[int, str]:
    """A new temporary file in ``folder`` named as this module's temporaries are (so a later
    write cleans it up if this process dies first): ``(open descriptor, path)``. Removes the
    folder's stale temporaries first.

    Raises:
        OSError: the folder cannot be written.
    """
    remove_stale_temporaries(folder)
    return tempfile.mkstemp(prefix=f"{PREFIX}{_host()}.{os.getpid()}.{stem}.", suffix=suffix, dir=folder)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def share_like_a_new_file(path: Path | str) -> None:
    """Give ``path`` the permissions the umask gives a new file (``mkstemp`` makes them 0600,
    unreadable to the other users of a farm)."""
    os.chmod(path, 0o666 & ~_umask())


@contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; on success it is renamed onto ``path``, on
    failure removed. For writers that want a file name (OpenEXR) rather than bytes.

    Raises:
        OutputError: the folder or the file cannot be written (the message names the file).
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = temporary_in(path.parent, path.stem, path.suffix)
        os.close(handle)
    except OSError as error:
        raise OutputError(f"{path}: cannot write: {error.strerror or error}") from None
    try:
        yield Path(temporary)
        share_like_a_new_file(temporary)
        os.replace(temporary, path)
    except OSError as error:
        Path(temporary).unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot write: {error.strerror or error}") from None
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_atomically(path: Path, content: str | bytes) -> None:
    """Write ``content`` to ``path`` through a temporary file and a rename."""
    data = content.encode("utf-8") if isinstance(content, str) else content
    with replacing(path) as temporary:
        temporary.write_bytes(data)


def writable_problem(folder: Path) -> str | None:
    """Why files cannot be created in ``folder`` (None when they can). A folder that does not
    exist yet is judged by the nearest one above it that does (writers make the rest); that one
    is probed by creating a file: permission bits alone do not tell (root, read-only mounts, /proc)."""
    probe = Path(folder).absolute()
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        return f"{probe} is a file, not a folder"
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as error:
        return f"cannot create files in {probe}: {error.strerror or error}"
    return None


def _exchange(first: Path, second: Path) -> bool:
    """Swap two paths in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False where the system or
    the file system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(first), at_fdcwd, os.fsencode(second), rename_exchange) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(second))


@contextmanager
def replacing_folder(folder: Path) -> Iterator[Path]:
    """A new, empty folder beside ``folder`` to fill; on success it takes ``folder``'s place whole
    (swapped in one step where Linux can, else by two renames), and the old folder is removed;
    on failure (a render that fails, a kill) ``folder`` is left byte for byte as it was, and the
    staging folder is removed (by a later call, after a kill: it is named like the temporaries).

    Raises:
        OutputError: the staging folder cannot be made, or the swap fails (the message names it).
    """
    folder = Path(folder)
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(folder.parent)
        staging = Path(tempfile.mkdtemp(prefix=f"{PREFIX}{_host()}.{os.getpid()}.{folder.name}.", dir=folder.parent))
    except OSError as error:
        raise OutputError(f"{folder}: cannot write: {error.strerror or error}") from None
    try:
        yield staging
        os.chmod(staging, 0o777 & ~_umask())
        if not folder.exists():
            os.rename(staging, folder)
        elif _exchange(staging, folder):
            shutil.rmtree(staging)  # now the old folder
        else:
            old = Path(tempfile.mkdtemp(prefix=f"{PREFIX}{_host()}.{os.getpid()}.{folder.name}.old.", dir=folder.parent))
            os.rename(folder, old / folder.name)
            os.rename(staging, folder)
            shutil.rmtree(old)
    except OSError as error:
        shutil.rmtree(staging, ignore_errors=True)
        raise OutputError(f"{folder}: cannot replace it: {error.strerror or error}") from None
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
