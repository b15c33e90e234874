"""Checking user input: one problem collector and one set of field readers for every file format.

Scenes, atlas templates, recipes and command-line values all report problems the same way:
``<file>[:<line>]: <dotted.field>: <what is wrong and how to fix it>``, every problem of a file at
once. A reader returns the checked value, or None after recording a problem, so a loader can
carry on and report the rest.
"""

from __future__ import annotations

import difflib
import math
import re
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
        return (f"{last - first + 1:,} frames is more than one render takes ({MAX_FRAME_COUNT:,}); "
                "render the sequence in ranges, or check the numbers")
    return None


#: Largest input file read as TOML (a scene or template is a few kB; a recipe atlas a few hundred).
MAX_TOML_BYTES = 64 * 2**20


def read_toml(path: Path, what: str) -> tuple[str, dict[str, Any]]:
    """The text and document of a TOML file, or a :class:`ValueError` whose message names the
    file and says how to fix it (the caller raises it as its own error type).

    Every way a file can fail to be TOML ends here: unreadable (missing, a folder, a name too
    long), too large, not UTF-8, not TOML, nested deeper than the parser can go.
    """
    path = Path(path)
    try:
        if path.stat().st_size > MAX_TOML_BYTES:
            raise ValueError(f"{path}: the {what} is {path.stat().st_size / 2**20:.0f} MiB, more than a {what} can be "
                             f"({MAX_TOML_BYTES // 2**20} MiB); is it the right file?")
        data = path.read_bytes()
    except OSError as error:
        raise ValueError(f"{path}: cannot read the {what}: {error.strerror or error}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data[: error.start].count(b"\n") + 1
        raise ValueError(f"{path}:{line}: the {what} is not UTF-8 text (byte 0x{data[error.start]:02x} at offset "
                         f"{error.start}); save it as UTF-8") from None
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
                self.add(f"{where}.{key}" if where else str(key),
                         f"unknown field{did_you_mean(key, known)}; known fields: {', '.join(known)}")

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


def integer(problems: Problems, where: str, value: Any, minimum: int | None = None,
            maximum: int | None = INT32_MAX) -> int | None:
    """A whole number within ``[minimum, maximum]`` (bounds may be None)."""
    if is_int(value) and (minimum is None or value >= minimum) and (maximum is None or value <= maximum):
        return int(value)
    bounds = _bounds(minimum, maximum)
    problems.add(where, f"must be a whole number{bounds}, got {shown(value)}")
    return None


def number(problems: Problems, where: str, value: Any, minimum: float | None = None, maximum: float | None = None,
           above: float | None = None, below: float | None = None) -> float | None:
    """A finite number; ``minimum``/``maximum`` are inclusive bounds, ``above``/``below`` exclusive."""
    ok = is_number(value)
    ok = ok and (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
    ok = ok and (above is None or value > above) and (below is None or value < below)
    if ok:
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


def string(problems: Problems, where: str, value: Any, pattern: str | None = None, hint: str = "",
           max_length: int = 255) -> str | None:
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
    if isinstance(value, list) and len(value) == size and all(is_number(v) for v in value):
        if nonzero and math.sqrt(sum(float(v) ** 2 for v in value)) < 1e-12:
            problems.add(where, f"must not be the zero vector, got {shown(value)}")
            return None
        return tuple(float(v) for v in value)
    problems.add(where, f"must be a list of {size} finite numbers, got {shown(value)}")
    return None


def colour(problems: Problems, where: str, value: Any, maximum: float | None = None) -> tuple[float, float, float] | None:
    """A colour: one number >= 0 (grey) or three ``[r, g, b]`` (at most ``maximum`` when given)."""
    def ok(v: Any) -> bool:
        return is_number(v) and v >= 0 and (maximum is None or v <= maximum)

    if ok(value):
        return (float(value),) * 3
    if isinstance(value, list) and len(value) == 3 and all(ok(v) for v in value):
        return tuple(float(v) for v in value)
    limit = f" in 0..{maximum:g}" if maximum is not None else " >= 0"
    problems.add(where, f"must be a number{limit} or three of them [r, g, b], got {shown(value)}")
    return None


def get(problems: Problems, base: str, document: Mapping[str, Any], key: str, reader: Callable[..., Any],
        default: Any = None, **options: Any) -> Any:
    """``reader`` applied to ``document[key]`` when present (with the dotted path), else ``default``.
    A value that fails its check also gives ``default``, after the problem is recorded."""
    if key not in document:
        return default
    value = reader(problems, _where(base, key), document[key], **options)
    return default if value is None else value
