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
    """One ``--set``: the dotted path and its values, in order."""

    text: str
    path: tuple[str, ...]
    values: tuple[Any, ...]


@dataclass(frozen=True)
class Variation:
    """One combination: ``(field, value)`` pairs, its label and the scene it makes."""

    index: int
    settings: tuple[tuple[str, Any], ...]
    scene: Scene

    @property
    def label(self) -> str:
        return " ".join(f"{path.rsplit('.', 1)[-1]}={_shown(value)}" for path, value in self.settings)

    @property
    def folder_name(self) -> str:
        slug = re.sub(r"[^A-Za-z0-9._=-]+", "_", "_".join(f"{p.rsplit('.', 1)[-1]}={_shown(v)}" for p, v in self.settings))
        return f"{self.index:02d}_{slug}"[:120]


def _shown(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value).replace(" ", "")


def parse_set(text: str) -> FieldValues:
    """``"objects.vase.material.ior=1.4,1.5"`` as a path and values.

    Raises:
        WedgeError: no ``=``, an empty path segment, or no values.
    """
    field, sep, values_text = text.partition("=")
    path = tuple(field.strip().split("."))
    if not sep or not field.strip() or any(not part for part in path):
        raise WedgeError(f"--set {text!r}: write FIELD=V1,V2,... with a dotted scene path, "
                         "e.g. objects.vase.material.ior=1.4,1.5,1.6")
    if not values_text.strip():
        raise WedgeError(f"--set {text!r}: give at least one value after '='")
    try:
        values = tomllib.loads(f"values = [{values_text}]")["values"]
    except tomllib.TOMLDecodeError:
        values = [part.strip() for part in values_text.split(",")]  # bare words: strings
    if not values or any(value == "" for value in values):
        raise WedgeError(f"--set {text!r}: an empty value; separate values by single commas")
    return FieldValues(text, path, tuple(values))


def with_value(document: dict, field: FieldValues, value: Any) -> dict:
    """A copy of the scene ``document`` with ``field`` set to ``value``.

    Raises:
        WedgeError: a segment of the path is not in the document (the message lists what is).
    """
    edited = copy.deepcopy(document)
    node: Any = edited
    where = ""
    for depth, part in enumerate(field.path):
        last = depth == len(field.path) - 1
        here = f"{where}.{part}" if where else part
        if isinstance(node, list):
            name_key = NAMED_ARRAYS.get(field.path[depth - 1]) if depth else None
            index = _index_of(node, part, name_key)
            if index is None:
                names = [str(item.get(name_key)) for item in node if isinstance(item, dict)] if name_key else []
                known = f"indices 0..{len(node) - 1}" + (f" or names {', '.join(names)}" if names else "")
                raise WedgeError(f"--set {field.text!r}: {here}: not in the scene ({where} has {known})")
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
                    raise WedgeError(f"--set {field.text!r}: {here}: not in the scene "
                                     f"({where or 'the scene'} has {', '.join(map(str, node)) or 'nothing'})")
                if isinstance(node[part], str) and part in ("material", "crack_material"):
                    node[part] = {"type": node[part]}  # a material by name takes keys as its table
                node = node[part]
        else:
            raise WedgeError(f"--set {field.text!r}: {where} is a value ({node!r}), not a table: {here} cannot be set")
        where = here
    return edited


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
    from pipeline import validation as check
    from pipeline.scene.loader import scene_from_document

    if not fields:
        raise WedgeError("give at least one --set FIELD=V1,V2,...")
    try:
        _, document = check.read_toml(Path(scene_path), "scene")
    except ValueError as error:
        raise SceneError(str(error)) from None
    made: list[Variation] = []
    problems: list[str] = []
    for index, combination in enumerate(itertools.product(*(f.values for f in fields))):
        edited = document
        for field, value in zip(fields, combination):
            edited = with_value(edited, field, value)
        settings = tuple((".".join(f.path), v) for f, v in zip(fields, combination))
        origin = "wedge " + ", ".join(f"{p}={_shown(v)}" for p, v in settings)
        try:
            made.append(Variation(index, settings, scene_from_document(edited, Path(scene_path), atlas, origin)))
        except SceneError as error:
            problems.extend(error.problems)
    if problems:
        raise SceneError(problems)
    return made
