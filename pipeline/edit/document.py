"""The scene file as ``crackle edit`` changes it: a style-preserving TOML document and its history.

An edit is a new document (the old one is never changed), made from the text with tomlkit so
that the file's comments, order and layout survive: only the values the user changed are
rewritten. :class:`EditHistory` keeps the texts for undo and redo; consecutive changes of one
field (a slider being dragged) are one step.

Nothing here knows about the browser or the renderer: the editor's server calls these.
"""

from __future__ import annotations

import copy
import functools
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomlkit
import tomlkit.items

from pipeline.errors import CrackleError

#: A field's place in the document: keys and list indices, e.g. ``("objects", 1, "cracks", 0, "depth")``.
FieldPath = tuple[str | int, ...]


#: Fields that may name a table of presets (``material = "glass"``): setting one of their fields
#: turns the name into ``{ type = name, ... }``.
NAMED_TABLES = ("material", "crack_material")


class EditError(CrackleError):
    """An edit cannot be applied (no such object or crack, a value of the wrong kind) or saved."""


def field_name(path: FieldPath) -> str:
    """``objects[1].cracks[0].depth``: the field as crackle's messages name it."""
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else part)
    return text


def _plain(value: Any) -> Any:
    """``value`` as TOML can hold it: floats rounded to 9 significant digits (a drag's float noise
    would otherwise write 0.30000000000000004), tuples as lists."""
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise EditError(f"{value} is not a finite number")
        return float(f"{value:.9g}")
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if hasattr(value, "tolist"):  # numpy
        return _plain(value.tolist())
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    raise EditError(f"cannot write {value!r} into a scene file")


def inline_value(value: Any) -> Any:
    """A plain value as tomlkit writes it on one line: a dict an inline table
    (``material = { type = "glass", ior = 1.5 }``), a list an array of such values."""
    if isinstance(value, dict):
        table = tomlkit.inline_table()
        for key, item in value.items():
            table[key] = inline_value(item)
        return table
    if isinstance(value, list):
        array = tomlkit.array()
        for item in value:
            array.append(inline_value(item))
        return array
    return value


@dataclass(frozen=True)
class SceneDocument:
    """One state of a scene file.

    Attributes:
        path: the file it was read from (and is saved to); relative paths in it resolve from its folder.
        text: the TOML text of this state.
    """

    path: Path
    text: str

    @classmethod
    def read(cls, path: Path) -> SceneDocument:
        """The document of the scene file ``path``.

        Raises:
            EditError: the file cannot be read or is not TOML.
        """
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as error:
            raise EditError(f"{path}: cannot read the scene: {error}") from None
        try:
            tomlkit.parse(text)
        except tomlkit.exceptions.ParseError as error:
            raise EditError(f"{path}: not valid TOML: {error}") from None
        return cls(path, text)

    def _parsed(self) -> tomlkit.TOMLDocument:
        return tomlkit.parse(self.text)

    @functools.cached_property
    def _plain_document(self) -> dict[str, Any]:
        # Read once per state with the standard library: the page reads a dozen fields after every
        # change, and a tomlkit parse (kept for edits, which must keep the layout) is ten times slower.
        return tomllib.loads(self.text)

    def value(self, path: FieldPath, default: Any = None) -> Any:
        """The plain value at ``path`` (``default`` when it is not there); a copy."""
        node: Any = self._plain_document
        for part in path:
            try:
                node = node[part]
            except (KeyError, IndexError, TypeError):
                return default
        return copy.deepcopy(node)

    def objects(self) -> list[dict[str, Any]]:
        """The ``[[objects]]`` tables, plain."""
        objects = self.value(("objects",), [])
        return objects if isinstance(objects, list) else []

    def with_value(self, path: FieldPath, value: Any) -> SceneDocument:
        """A document with ``path`` set to ``value`` (``None`` removes the field). A table on the
        way that is missing is made; a material given by name (``material = "glass"``, see
        :data:`NAMED_TABLES`) becomes a table of that type when one of its fields is set.

        Raises:
            EditError: ``path`` runs through something that is not a table or a list, or an index
                past a list's end.
        """
        if not path:
            raise EditError("an edit needs a field")
        document = self._parsed()
        node: Any = document
        for depth, part in enumerate(path[:-1]):
            following = path[depth + 1]
            try:
                child = node[part]
            except (KeyError, IndexError):
                if isinstance(part, int):
                    raise EditError(f"{field_name(path[: depth + 1])}: there is no such entry") from None
                child = None
            if isinstance(child, str) and part in NAMED_TABLES and not isinstance(following, int):
                # ``material = "glass"``: the named material becomes ``{ type = "glass", ... }``.
                table = tomlkit.inline_table()
                table["type"] = child
                node[part] = table
                child = node[part]
            elif child is None:
                node[part] = tomlkit.inline_table() if _is_inline(node) else tomlkit.table()
                child = node[part]
            elif not isinstance(child, (dict, list)):
                raise EditError(f"{field_name(path[: depth + 1])}: is a {type(child).__name__}, not a table")
            node = child
        last = path[-1]
        if value is None:
            if isinstance(node, dict) and last in node:
                del node[last]
        else:
            if isinstance(last, int) and not (isinstance(node, list) and 0 <= last < len(node)):
                raise EditError(f"{field_name(path)}: there is no such entry")
            node[last] = inline_value(_plain(value))
        return SceneDocument(self.path, tomlkit.dumps(document))

    def with_crack(self, object_index: int, crack: dict[str, Any]) -> tuple[SceneDocument, int]:
        """A document with ``crack`` (a crack table's fields) added to object ``object_index``,
        and the new crack's index among the object's cracks.

        Raises:
            EditError: there is no such object, or its ``cracks`` is not a list.
        """
        document = self._parsed()
        objects = document.get("objects")
        if not isinstance(objects, list) or not 0 <= object_index < len(objects):
            raise EditError(f"objects[{object_index}]: there is no such object")
        target = objects[object_index]
        table = tomlkit.table()
        for key, item in crack.items():
            if item is not None:
                table[key] = inline_value(_plain(item))
        cracks = target.get("cracks")
        if cracks is None:
            target["cracks"] = tomlkit.aot()
            cracks = target["cracks"]
        if not isinstance(cracks, list):
            raise EditError(f"objects[{object_index}].cracks: is not a list of cracks; fix the file by hand")
        if isinstance(cracks, tomlkit.items.Array):
            inline = tomlkit.inline_table()
            inline.update(table)
            cracks.append(inline)
        else:
            cracks.append(table)
        return SceneDocument(self.path, tomlkit.dumps(document)), len(cracks) - 1

    def without_crack(self, object_index: int, crack_index: int) -> SceneDocument:
        """A document without crack ``crack_index`` of object ``object_index``.

        Raises:
            EditError: there is no such crack.
        """
        document = self._parsed()
        try:
            cracks = document["objects"][object_index]["cracks"]
            del cracks[crack_index]
        except (KeyError, IndexError, TypeError):
            raise EditError(f"objects[{object_index}].cracks[{crack_index}]: there is no such crack") from None
        if len(cracks) == 0:
            del document["objects"][object_index]["cracks"]
        return SceneDocument(self.path, tomlkit.dumps(document))


def _is_inline(node: Any) -> bool:
    return isinstance(node, tomlkit.items.InlineTable)


@dataclass
class EditHistory:
    """The states of an editing session, for undo and redo (mutable: the session's one log).

    ``apply`` adds a state; a change of the same field as the previous change (a slider drag, a
    handle being turned) replaces that state instead, so one gesture is one undo step.
    """

    states: list[SceneDocument]
    fields: list[FieldPath | None] = field(default_factory=list)
    position: int = 0
    saved: int = 0

    @classmethod
    def start(cls, document: SceneDocument) -> EditHistory:
        return cls([document], [None], 0, 0)

    @property
    def current(self) -> SceneDocument:
        return self.states[self.position]

    @property
    def unsaved(self) -> bool:
        """Whether the current state differs from the file as last read or saved."""
        return self.states[self.position].text != self.states[self.saved].text

    def apply(self, document: SceneDocument, changed: FieldPath | None = None) -> SceneDocument:
        """Make ``document`` current; ``changed`` names the field this step changed (None: a step
        of its own, such as a new crack)."""
        del self.states[self.position + 1 :]
        del self.fields[self.position + 1 :]
        merge = changed is not None and self.fields[self.position] == changed and self.position > self.saved
        if merge:
            self.states[self.position] = document
        else:
            self.states.append(document)
            self.fields.append(changed)
            self.position += 1
        return document

    def undo(self) -> SceneDocument | None:
        if self.position == 0:
            return None
        self.position -= 1
        return self.current

    def redo(self) -> SceneDocument | None:
        if self.position + 1 >= len(self.states):
            return None
        self.position += 1
        return self.current

    def mark_saved(self) -> None:
        self.saved = self.position
        # A change after the save is a new step, never merged into the saved one.
        self.fields[self.position] = None


def ray_text(origin: Sequence[float], direction: Sequence[float]) -> list[float]:
    """A crack's ``ray`` field: six numbers, the direction normalized (world space)."""
    norm = math.sqrt(sum(float(d) ** 2 for d in direction))
    if not norm > 0:
        raise EditError("a click ray needs a direction")
    return [float(v) for v in origin] + [float(d) / norm for d in direction]
