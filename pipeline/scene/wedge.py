"""Wedges for look development: a scene rendered once per combination of field values (issue 13, part 3).

``--set objects.vase.material.ior=1.4,1.5,1.6 --set objects.vase.cracks.0.seed=1,2`` makes six
variations. A field is a dotted path into the scene file's document: table keys; in an array of
tables (``objects``, ``lights``, ``cracks``) an index, or for ``objects`` an object's ``name``; a
material given by its name alone (``material = "ice"``) takes keys as if it were
``{ type = "ice" }``. Values are TOML values (``1.4``, ``true``, ``"glass/star"``, ``[1, 2]``); a
list that is not TOML is read as bare strings (``template=glass/star,ice/impact``).

Every variation is edited and validated (the scene file's checks, then the render's own geometry
preparation) before anything renders: a bad path or value is reported like any scene error,
naming the file and the variation. Variations render through one stage cache, so what a value does
not touch (a material does not touch the geometry) is computed once.
"""

from __future__ import annotations

import copy
import itertools
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.errors import CrackleError
from pipeline.scene.model import Scene, SceneError

#: Arrays of tables a path may index, and the key that names their items (None: by index only).
NAMED_ARRAYS = {"objects": "name", "lights": None, "cracks": None, "keys": None, "edits": None}


class WedgeError(CrackleError):
    """A ``--set`` that cannot be applied (bad syntax, a path that is not in the scene)."""


@dataclass(frozen=True)
class FieldValues:
    """One ``--set`` (one field) or ``--link`` (fields that take each value together): the dotted
    paths and the values, in order."""

    text: str
    paths: tuple[tuple[str, ...], ...]
    values: tuple[Any, ...]
    option: str = "--set"

    @property
    def path(self) -> tuple[str, ...]:
        """The first (for ``--set`` the only) field's path."""
        return self.paths[0]


@dataclass(frozen=True)
class Variation:
    """One combination: for each ``--set`` or ``--link``, its fields and the value they take."""

    index: int
    groups: tuple[tuple[tuple[str, ...], Any], ...]
    scene: Scene

    @property
    def settings(self) -> tuple[tuple[str, Any], ...]:
        """``(dotted field, value)`` for every field set."""
        return tuple((path, value) for paths, value in self.groups for path in paths)

    def _named(self) -> list[str]:
        short = iter(_short_names([path for path, _ in self.settings]))
        return [f"{'+'.join(next(short) for _ in paths)}={toml_value(value)}" for paths, value in self.groups]

    @property
    def label(self) -> str:
        """``ior=1.5 seed=2``: each field by its last name (or more of its path where two would read
        the same), linked fields joined by ``+``, values as TOML writes them."""
        return " ".join(self._named())

    @property
    def short_label(self) -> str:
        """The label a contact sheet's narrow tile can show: each ``--set`` or ``--link`` by the last
        names of its fields (linked fields of one name once: ``ior=1.5``), then its value."""
        parts = []
        for paths, value in self.groups:
            names = list(dict.fromkeys(path.rsplit(".", 1)[-1] for path in paths))
            parts.append(f"{'+'.join(names)}={toml_value(value)}")
        return " ".join(parts)

    @property
    def folder_name(self) -> str:
        slug = re.sub(r"[^A-Za-z0-9._=+-]+", "_", "_".join(self._named()))
        return f"{self.index:02d}_{slug}"[:120]


def _short_names(paths: Sequence[str]) -> list[str]:
    """Each dotted path by its last part, or as many last parts as tell it from the others."""
    names = []
    for path in paths:
        parts = path.split(".")
        for count in range(1, len(parts) + 1):
            name = ".".join(parts[-count:])
            if sum(".".join(other.split(".")[-count:]) == name for other in paths) == 1 or count == len(parts):
                break
        names.append(name)
    return names


def toml_value(value: Any) -> str:
    """``value`` as TOML writes it on the right of ``=`` (``true``, ``1.5``, ``"glass/star"``, ``[1, 2]``)."""
    import tomli_w

    return tomli_w.dumps({"v": value}).strip().partition("=")[2].strip()


def parse_set(text: str, option: str = "--set") -> FieldValues:
    """``"objects.vase.material.ior=1.4,1.5"`` as a path and values; with ``option="--link"``,
    ``"FIELD,FIELD=V1,V2"``: fields that take each value together.

    Raises:
        WedgeError: no ``=``, an empty path segment, a field linked twice, or no values.
    """
    field, sep, values_text = text.partition("=")
    names = [name.strip() for name in field.split(",")] if option == "--link" else [field.strip()]
    paths = tuple(tuple(name.split(".")) for name in names)
    if not sep or not field.strip() or any(not part for path in paths for part in path):
        example = (
            "objects.bear.material.ior,objects.bear.crack_material.ior=1.33,1.5"
            if option == "--link"
            else "objects.vase.material.ior=1.4,1.5,1.6"
        )
        raise WedgeError(
            f"{option} {text!r}: write {'FIELD,FIELD' if option == '--link' else 'FIELD'}=V1,V2,... with "
            f"dotted scene paths, e.g. {example}"
        )
    if option == "--link" and len(paths) < 2:
        raise WedgeError(f"{option} {text!r}: link two or more fields (FIELD,FIELD=V1,V2,...); one field is --set")
    if len(set(paths)) < len(paths):
        raise WedgeError(f"{option} {text!r}: a field is named twice")
    if not values_text.strip():
        raise WedgeError(f"{option} {text!r}: give at least one value after '='")
    try:
        values = tomllib.loads(f"values = [{values_text}]")["values"]
    except tomllib.TOMLDecodeError:
        values = [part.strip() for part in values_text.split(",")]  # bare words: strings
    if not values or any(value == "" for value in values):
        raise WedgeError(f"{option} {text!r}: an empty value; separate values by single commas")
    return FieldValues(text, paths, tuple(values), option)


def with_value(document: dict, field: FieldValues, value: Any) -> dict:
    """A copy of the scene ``document`` with ``field`` (each of its linked paths) set to ``value``.

    Raises:
        WedgeError: a segment of a path is not in the document (the message lists what is).
    """
    edited = copy.deepcopy(document)
    for path in field.paths:
        _set_path(edited, field, path, value)
    return edited


def _set_path(edited: dict, field: FieldValues, path: tuple[str, ...], value: Any) -> None:
    node: Any = edited
    where = ""
    for depth, part in enumerate(path):
        last = depth == len(path) - 1
        here = f"{where}.{part}" if where else part
        if isinstance(node, list):
            name_key = NAMED_ARRAYS.get(path[depth - 1]) if depth else None
            index = _index_of(node, part, name_key)
            if index is None:
                names = [str(item.get(name_key)) for item in node if isinstance(item, dict)] if name_key else []
                known = f"indices 0..{len(node) - 1}" + (f" or names {', '.join(names)}" if names else "")
                raise WedgeError(f"{field.option} {field.text!r}: {here}: not in the scene ({where} has {known})")
            if last:
                node[index] = value
            else:
                if isinstance(node[index], str):  # `material = "ice"` inside an array: never, but be safe
                    node[index] = {"type": node[index]}
                node = node[index]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                if part not in node:
                    raise WedgeError(
                        f"{field.option} {field.text!r}: {here}: not in the scene "
                        f"({where or 'the scene'} has {', '.join(map(str, node)) or 'nothing'})"
                    )
                if isinstance(node[part], str) and part in ("material", "crack_material"):
                    node[part] = {"type": node[part]}  # a material by name takes keys as its table
                node = node[part]
        else:
            raise WedgeError(f"{field.option} {field.text!r}: {where} is a value ({node!r}), not a table: {here} cannot be set")
        where = here


def _index_of(items: list, part: str, name_key: str | None) -> int | None:
    if re.fullmatch(r"\d+", part) and int(part) < len(items):
        return int(part)
    if name_key:
        for index, item in enumerate(items):
            if isinstance(item, dict) and str(item.get(name_key)) == part:
                return index
    return None


def variations(scene_path: Path, fields: Sequence[FieldValues], atlas=None) -> list[Variation]:
    """Every combination of the fields' values as a validated scene (file checks only; the
    geometry is checked by :func:`pipeline.stages.graph.SceneGraph.validate`).

    Raises:
        SceneError: every problem of every variation at once (each line names the variation).
        WedgeError: a path that is not in the scene.
    """
    from pipeline import validation
    from pipeline.scene.loader import scene_from_document

    if not fields:
        raise WedgeError("give at least one --set FIELD=V1,V2,... or --link FIELD,FIELD=V1,V2,...")
    try:
        _, document = validation.read_toml(Path(scene_path), "scene")
    except ValueError as error:
        raise SceneError(str(error)) from None
    made: list[Variation] = []
    problems: list[str] = []
    for index, combination in enumerate(itertools.product(*(f.values for f in fields))):
        edited = document
        for field, value in zip(fields, combination):
            edited = with_value(edited, field, value)
        groups = tuple((tuple(".".join(path) for path in f.paths), v) for f, v in zip(fields, combination))
        origin = "wedge " + ", ".join(f"{p}={toml_value(v)}" for paths, v in groups for p in paths)
        try:
            made.append(Variation(index, groups, scene_from_document(edited, Path(scene_path), atlas, origin)))
        except SceneError as error:
            problems.extend(error.problems)
    if problems:
        raise SceneError(problems)
    return made
