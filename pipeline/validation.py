"""Checking user input: one problem collector and one set of field readers for every file format.

Scenes, atlas templates, recipes and command-line values all report problems the same way:
``<file>[:<line>]: <dotted.field>: <what is wrong and how to fix it>``, every problem of a file at
once. A reader returns the checked value, or None after recording a problem, so a loader can
carry on and report the rest.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import stat
import tomllib
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

#: Largest whole number the renderers and EXR headers take (a signed 32-bit int).
INT32_MAX = 2**31 - 1
#: Most frames one render may have (about 11.5 hours at 24 fps): a range beyond is a typo.
MAX_FRAME_COUNT = 1_000_000


def frame_range_problem(first: int, last: int) -> str | None:
    """Why frames ``first..last`` cannot be rendered (None when they can): frame numbers go into
    the EXR header and file names as 32-bit integers."""
    if last > INT32_MAX:
        return f"frame numbers must be at most {INT32_MAX} (the EXR header stores them as 32-bit integers), got {last}"
    if last - first + 1 > MAX_FRAME_COUNT:
        return (
            f"{last - first + 1:,} frames is more than one render takes ({MAX_FRAME_COUNT:,}); "
            "render the sequence in ranges, or check the numbers"
        )
    return None


#: Largest input file read as TOML (a scene or template is a few kB; a recipe atlas a few hundred).
MAX_TOML_BYTES = 64 * 2**20
#: Largest image a scene may name as a texture or environment (8192 x 8192: 800 MB as float RGB
#: in the renderer); a header that claims more is refused before anything is allocated.
MAX_IMAGE_PIXELS = 8192 * 8192
#: Largest image file read (a compressed 8192 x 8192 float EXR is well under this).
MAX_IMAGE_BYTES = 2 * 2**30


def input_problem(path: Path, most: int, what: str = "file") -> str | None:
    """Why ``path`` is not an input file crackle may read whole (None when it is): missing, a name
    the file system cannot hold, not a regular file (a FIFO, a device, a folder: the type is
    checked, not the size, since ``/dev/zero`` has size 0 and never ends), or over ``most`` bytes."""
    try:
        status = os.stat(path)
    except OSError as error:
        return f"cannot read the {what}: {error.strerror or error}"
    return _status_problem(status, most, what)


def _status_problem(status: os.stat_result, most: int, what: str) -> str | None:
    """Why a file of ``status`` is not one to read whole: not a regular file, or over ``most`` bytes."""
    if not stat.S_ISREG(status.st_mode):
        return f"the {what} is not a regular file (a folder, a device or a pipe); give a file"
    if status.st_size > most:
        return f"the {what} is {_mib(status.st_size)}, more than crackle reads ({_mib(most)}); is it the right file?"
    return None


def _mib(count: int) -> str:
    return f"{count / 2**20:,.1f} MiB" if count < 2**30 else f"{count / 2**30:,.1f} GiB"


def read_input(path: Path, most: int, what: str = "file") -> bytes:
    """The bytes of the regular file at ``path``, at most ``most`` of them.

    Opened without blocking (a FIFO does not wait for a writer), judged on the open file (its
    type and size, with no race with a rename), read with a bound (a file that grows while read is cut at ``most + 1``
    bytes and refused).

    Raises:
        ValueError: why it cannot be read, without the path (the caller names the file and field).
    """
    try:
        handle = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as error:
        raise ValueError(f"cannot read the {what}: {error.strerror or error}") from None
    try:
        problem = _status_problem(os.fstat(handle), most, what)
        if problem:
            raise ValueError(problem)
        chunks, total = [], 0
        while total <= most:
            chunk = os.read(handle, min(2**24, most + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
    except OSError as error:
        raise ValueError(f"cannot read the {what}: {error.strerror or error}") from None
    finally:
        os.close(handle)
    if total > most:
        raise ValueError(f"the {what} is larger than crackle reads ({_mib(most)}); is it the right file?")
    return b"".join(chunks)


def image_size(path: Path) -> tuple[int, int] | None:
    """``(width, height)`` an image file's header claims, read from the header alone (PNG, JPEG,
    EXR, Radiance HDR); None when the header cannot be read."""
    suffix = Path(path).suffix.lower()
    try:
        if suffix == ".exr":
            import OpenEXR

            with OpenEXR.File(str(path), header_only=True) as image:
                (x0, y0), (x1, y1) = image.header()["dataWindow"]
            return int(x1) - int(x0) + 1, int(y1) - int(y0) + 1
        if suffix == ".hdr":
            with open(path, "rb") as stream:
                head = stream.read(65536)
            match = re.search(rb"\n\s*[-+]Y\s+(\d{1,12})\s+[-+]X\s+(\d{1,12})\s*\n", head)
            return (int(match.group(2)), int(match.group(1))) if match else None
        from PIL import Image

        Image.MAX_IMAGE_PIXELS = None  # the size is judged below, by crackle's bound
        with Image.open(path) as image:  # lazy: reads the header only
            return image.size
    except Exception:  # a header the reader cannot parse: the image is unreadable
        return None


def image_problem(path: Path) -> str | None:
    """Why the image at ``path`` cannot be a texture or environment (None when it can): not a
    readable regular file, a header that cannot be read, or more than :data:`MAX_IMAGE_PIXELS`."""
    problem = input_problem(path, MAX_IMAGE_BYTES, "image")
    if problem:
        return problem
    size = image_size(path)
    if size is None:
        return "its header cannot be read as an image of its kind; is the file damaged?"
    width, height = size
    if width <= 0 or height <= 0 or width * height > MAX_IMAGE_PIXELS:
        return (
            f"its header claims {width:,} x {height:,} pixels, more than crackle renders "
            f"({MAX_IMAGE_PIXELS:,} pixels, e.g. 8192 x 8192); scale the image down"
        )
    return None


def read_toml(path: Path, what: str) -> tuple[str, dict[str, Any]]:
    """The text and document of a TOML file, or a :class:`ValueError` whose message names the
    file and says how to fix it (the caller raises it as its own error type).

    Every way a file can fail to be TOML ends here: unreadable (missing, a folder, a name too
    long), too large, not UTF-8, not TOML, nested deeper than the parser can go.
    """
    path = Path(path)
    return parse_toml(path, read_toml_bytes(path, what), what)


def read_toml_bytes(path: Path, what: str) -> bytes:
    """A TOML file's bytes, read within bounds (see :func:`read_toml`)."""
    try:
        return read_input(Path(path), MAX_TOML_BYTES, what)
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None


def parse_toml(path: Path, data: bytes, what: str) -> tuple[str, dict[str, Any]]:
    """The text and document of ``data``, the bytes of the TOML file ``path`` (see :func:`read_toml`)."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data[: error.start].count(b"\n") + 1
        raise ValueError(
            f"{path}:{line}: the {what} is not UTF-8 text (byte 0x{data[error.start]:02x} at offset "
            f"{error.start}); save it as UTF-8"
        ) from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path}: not valid TOML: {error}") from None
    except RecursionError:
        raise ValueError(f"{path}: not valid TOML for crackle: arrays or tables nested too deeply to read") from None
    return text, document


def did_you_mean(word: Any, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices``, or an empty string."""
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def shown(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters: a message must stay readable whatever the input."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


class Problems:
    """Collects problems of one source (a file, or the command line).

    Args:
        source: printed first on every line (a path, or e.g. ``"--frames"``).
        text: the source's text, to find the line of a dotted field in TOML (optional).
    """

    def __init__(self, source: str, text: str | None = None) -> None:
        self.source = source
        self._lines = text.splitlines() if text is not None else []
        self.items: list[str] = []

    def __bool__(self) -> bool:
        return bool(self.items)

    def line_of(self, where: str) -> int | None:
        """Best-effort line number of a dotted field like ``objects[1].cracks[0].at`` in TOML text."""
        if not self._lines:
            return None
        parts = re.findall(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?", where)
        start, table, found = 0, "", None
        for name, index in parts:
            if index:
                table = f"{table}.{name}" if table else name
                header = re.compile(rf"^\s*\[\[\s*{re.escape(table)}\s*\]\]")
                hits = [k for k, line in enumerate(self._lines) if header.match(line) and k >= start]
                if len(hits) <= int(index):
                    return found
                start = hits[int(index)]
                found = start + 1
                continue
            dotted = (table + "." if table else "") + name
            key = re.compile(rf"^\s*{re.escape(name)}\s*=|^\s*\[\s*{re.escape(dotted)}\s*\]")
            line = next((k for k in range(start, len(self._lines)) if key.match(self._lines[k])), None)
            if line is None:
                return found
            start, found = line, line + 1
        return found

    def add(self, where: str, message: str) -> None:
        """Record a problem of field ``where`` (dotted path; empty for the whole source)."""
        line = self.line_of(where) if where else None
        place = f"{self.source}:{line}" if line else self.source
        self.items.append(f"{place}: {where}: {message}" if where else f"{place}: {message}")

    def extend(self, where: str, messages: Iterable[str]) -> None:
        for message in messages:
            self.add(where, message)

    def unknown(self, where: str, table: Mapping[str, Any], known: Iterable[str]) -> None:
        """Record every key of ``table`` that is not one of ``known``."""
        known = tuple(known)
        for key in table:
            if key not in known:
                self.add(
                    f"{where}.{key}" if where else str(key),
                    f"unknown field{did_you_mean(key, known)}; known fields: {', '.join(known)}",
                )

    def raise_if_any(self, error: Callable[[list[str]], Exception]) -> None:
        if self.items:
            raise error(self.items)


def _where(base: str, key: str) -> str:
    return f"{base}.{key}" if base else key


def table(problems: Problems, where: str, value: Any, example: str = "") -> dict | None:
    """A TOML table (dict)."""
    if isinstance(value, dict):
        return value
    problems.add(where, f"must be a table{(' like ' + example) if example else ''}, got {shown(value)}")
    return None


def table_list(problems: Problems, where: str, value: Any, what: str) -> list[dict] | None:
    """A list of tables (``[[what]]``); items that are not tables are reported and dropped."""
    if not isinstance(value, list):
        problems.add(where, f"must be a list of [[{what}]] tables, got {shown(value)}")
        return None
    items = []
    for k, item in enumerate(value):
        if isinstance(item, dict):
            items.append(item)
        else:
            problems.add(f"{where}[{k}]", f"must be a table, got {shown(item)}")
            items.append(None)
    return items


def integer(
    problems: Problems, where: str, value: Any, minimum: int | None = None, maximum: int | None = INT32_MAX
) -> int | None:
    """A whole number within ``[minimum, maximum]`` (bounds may be None)."""
    if is_int(value) and (minimum is None or value >= minimum) and (maximum is None or value <= maximum):
        return int(value)
    bounds = _bounds(minimum, maximum)
    problems.add(where, f"must be a whole number{bounds}, got {shown(value)}")
    return None


#: Largest magnitude of any number a scene gives without a bound of its own (positions, sizes,
#: speeds, times): beyond it float32 geometry in the renderer has no precision left, and squares
#: overflow (1e308 ** 2).
MAX_MAGNITUDE = 1e9
#: Smallest positive number a field that must be > 0 takes (denormals like 5e-324 divide to inf).
MIN_POSITIVE = 1e-9


def number(
    problems: Problems,
    where: str,
    value: Any,
    minimum: float | None = None,
    maximum: float | None = None,
    above: float | None = None,
    below: float | None = None,
) -> float | None:
    """A finite number; ``minimum``/``maximum`` are inclusive bounds, ``above``/``below`` exclusive.

    Without an upper bound a number is at most :data:`MAX_MAGNITUDE` in magnitude; one that must
    be > 0 is at least :data:`MIN_POSITIVE`: every number a user gives is one the code can honour.
    """
    ok = is_number(value)
    ok = ok and (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
    ok = ok and (above is None or value > above) and (below is None or value < below)
    if ok:
        if abs(value) > MAX_MAGNITUDE and maximum is None and below is None:
            problems.add(where, f"must be a finite number of magnitude at most {MAX_MAGNITUDE:g}, got {shown(value)}")
            return None
        if above == 0 and (minimum is None or minimum < MIN_POSITIVE) and value < MIN_POSITIVE:
            problems.add(
                where, f"must be at least {MIN_POSITIVE:g} (a smaller number cannot be computed with), got {shown(value)}"
            )
            return None
        return float(value)
    parts = []
    if above is not None:
        parts.append(f"> {above:g}")
    if minimum is not None:
        parts.append(f">= {minimum:g}")
    if below is not None:
        parts.append(f"< {below:g}")
    if maximum is not None:
        parts.append(f"<= {maximum:g}")
    problems.add(where, f"must be a finite number{(' ' + ' and '.join(parts)) if parts else ''}, got {shown(value)}")
    return None


def _bounds(minimum: int | None, maximum: int | None) -> str:
    if minimum is not None and maximum is not None:
        return f" in {minimum}..{maximum}"
    if minimum is not None:
        return f" >= {minimum}"
    if maximum is not None:
        return f" <= {maximum}"
    return ""


def boolean(problems: Problems, where: str, value: Any) -> bool | None:
    if isinstance(value, bool):
        return value
    problems.add(where, f"must be true or false, got {shown(value)}")
    return None


def string(
    problems: Problems, where: str, value: Any, pattern: str | None = None, hint: str = "", max_length: int = 255
) -> str | None:
    """A string, optionally matching ``pattern`` (a regular expression) and at most ``max_length`` long."""
    if isinstance(value, str) and len(value) <= max_length and (pattern is None or re.fullmatch(pattern, value)):
        return value
    if isinstance(value, str) and len(value) > max_length:
        problems.add(where, f"is {len(value)} characters long; at most {max_length}")
    else:
        problems.add(where, f"must be {hint or 'a string'}, got {shown(value)}")
    return None


def choice(problems: Problems, where: str, value: Any, choices: Iterable[str], what: str = "value") -> str | None:
    choices = tuple(choices)
    if isinstance(value, str) and value in choices:
        return value
    problems.add(where, f"unknown {what} {shown(value)}{did_you_mean(value, choices)}; known: {', '.join(choices)}")
    return None


def vector(problems: Problems, where: str, value: Any, size: int = 3, nonzero: bool = False) -> tuple[float, ...] | None:
    """``size`` finite numbers (a non-zero vector when ``nonzero``)."""
    if isinstance(value, list) and len(value) == size and all(is_number(v) and abs(v) <= MAX_MAGNITUDE for v in value):
        # hypot: no overflow or underflow on the way (1e308 squared is inf, 1e-200 squared is 0).
        if nonzero and math.hypot(*(float(v) for v in value)) < 1e-12:
            problems.add(where, f"must not be the zero vector, got {shown(value)}")
            return None
        return tuple(float(v) for v in value)
    problems.add(where, f"must be a list of {size} finite numbers of magnitude at most {MAX_MAGNITUDE:g}, got {shown(value)}")
    return None


def colour(problems: Problems, where: str, value: Any, maximum: float | None = None) -> tuple[float, float, float] | None:
    """A colour: one number >= 0 (grey) or three ``[r, g, b]`` (at most ``maximum`` when given)."""

    def ok(v: Any) -> bool:
        return is_number(v) and v >= 0 and v <= (MAX_MAGNITUDE if maximum is None else maximum)

    if ok(value):
        return (float(value),) * 3
    if isinstance(value, list) and len(value) == 3 and all(ok(v) for v in value):
        return tuple(float(v) for v in value)
    limit = f" in 0..{maximum:g}" if maximum is not None else f" in 0..{MAX_MAGNITUDE:g}"
    problems.add(where, f"must be a number{limit} or three of them [r, g, b], got {shown(value)}")
    return None


def get(
    problems: Problems,
    base: str,
    document: Mapping[str, Any],
    key: str,
    reader: Callable[..., Any],
    default: Any = None,
    **options: Any,
) -> Any:
    """``reader`` applied to ``document[key]`` when present (with the dotted path), else ``default``.
    A value that fails its check also gives ``default``, after the problem is recorded."""
    if key not in document:
        return default
    value = reader(problems, _where(base, key), document[key], **options)
    return default if value is None else value
