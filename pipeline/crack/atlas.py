"""The atlas: template crack models stored by material, ``atlas/<material>/<name>.toml``.

File format ``crackle.template``, version 1 (documented in ``atlas/README.md``)::

    format = "crackle.template"
    version = 1
    name = "star"                 # the file's stem
    material = "glass"            # the file's folder
    description = "..."
    nodes = [                     # node 0 is the root; one profile per way through a node
      { profiles = [ { way = [-1, 1], closed = true, points = [[u, v], ...] }, ... ] },
    ]
    arcs = [                      # in traversal order
      { tail = 0, head = 1, length = 0.04, angle = 0.1 },
      { tail = 9, head = 3, closes = true },   # closing arc: length and angle are measured
    ]
    [synthesis]                   # optional provenance: the recipe that made it
    generator = "radial_star"

Loading validates everything and reports every problem at once with its file and field
(``atlas/glass/star.toml: nodes[3].profiles[0].points: needs at least 2 points``).
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from pipeline.atomic import write_atomically
from pipeline.crack.pattern import Arc, CrackPattern
from pipeline.crack.profile import ProfileCurve
from pipeline.crack.synthesis import synthesize
from pipeline.crack.template import MATERIALS, CrackTemplate, NodeProfiles
from pipeline.errors import AtlasError, CrackleError, CrackSetupError
from pipeline.validation import Problems, did_you_mean, is_int, is_number, parse_toml, read_toml, read_toml_bytes

FORMAT = "crackle.template"
VERSION = 1
NAME_PATTERN = re.compile(r"^[a-z0-9][a-z0-9_-]*$")

TOP_FIELDS = ("format", "version", "name", "material", "description", "nodes", "arcs", "synthesis")
NODE_FIELDS = ("profiles",)
PROFILE_FIELDS = ("way", "points", "closed", "corners")
ARC_FIELDS = ("tail", "head", "length", "angle", "closes")


def default_atlas_root() -> Path:
    """The atlas to use: ``$CRACKLE_ATLAS`` if set, else the repository's ``atlas/``."""
    configured = os.environ.get("CRACKLE_ATLAS")
    return Path(configured) if configured else Path(__file__).resolve().parents[2] / "atlas"


# --- reading ------------------------------------------------------------------------------


def template_from_document(
    document: Mapping[str, Any], source: str, expected_key: str | None = None, text: str | None = None
) -> CrackTemplate:
    """Validate a parsed template file and build the template.

    Args:
        document: the parsed TOML.
        source: the file's path, for messages.
        expected_key: ``"material/name"`` that the file's place in the atlas implies.
        text: the file's text, so that messages give the line of a field (optional).

    Raises:
        AtlasError: listing every problem found.
    """
    problems = Problems(source, text)
    problems.unknown("", document, TOP_FIELDS)
    if document.get("format") != FORMAT:
        problems.add("format", f"must be {FORMAT!r}, got {document.get('format')!r}")
    version = document.get("version")
    if not is_int(version):
        problems.add("version", f"must be a whole number, got {version!r}")
    elif version != VERSION:
        problems.add("version", f"version {version} is not supported; this crackle reads version {VERSION}")
    name = document.get("name")
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        problems.add("name", f"must be lower-case letters, digits, '-' or '_', got {name!r}")
    material = document.get("material")
    if material not in MATERIALS:
        hint = did_you_mean(material, MATERIALS) if isinstance(material, str) else ""
        problems.add("material", f"unknown material {material!r}{hint}; known: {', '.join(MATERIALS)}")
    if expected_key is not None and isinstance(name, str) and isinstance(material, str):
        if f"{material}/{name}" != expected_key:
            problems.add(
                "name", f"the file says {material}/{name} but its place in the atlas says {expected_key}; make them agree"
            )
    description = document.get("description", "")
    if not isinstance(description, str):
        problems.add("description", "must be a string")
    synthesis = document.get("synthesis", {})
    if not isinstance(synthesis, dict):
        problems.add("synthesis", "must be a table")

    node_profiles = _read_nodes(document.get("nodes"), problems)
    arcs = _read_arcs(document.get("arcs"), problems)
    if problems or node_profiles is None or arcs is None:
        raise AtlasError(problems.items)
    try:
        pattern = CrackPattern.measured(len(node_profiles), tuple(arcs))
        return CrackTemplate(
            name=name,
            material=material,
            pattern=pattern,
            profiles=tuple(NodeProfiles(ways, curves) for ways, curves in node_profiles),
            description=description,
            synthesis=synthesis,
        )
    except CrackleError as error:
        raise AtlasError([f"{source}: {problem}" for problem in error.problems]) from None


def _read_nodes(nodes: Any, problems: Problems) -> list[tuple[tuple[tuple[int, int], ...], tuple[ProfileCurve, ...]]] | None:
    if not isinstance(nodes, list) or not nodes:
        problems.add("nodes", "needs a list with at least one node (node 0 is the root)")
        return None
    result = []
    for i, node in enumerate(nodes):
        where = f"nodes[{i}]"
        if not isinstance(node, dict):
            problems.add(where, "must be a table like { profiles = [...] }")
            continue
        problems.unknown(where, node, NODE_FIELDS)
        entries = node.get("profiles")
        if not isinstance(entries, list) or not entries:
            problems.add(f"{where}.profiles", "needs a list with one profile per way through the node")
            continue
        ways, curves = [], []
        for j, entry in enumerate(entries):
            at = f"{where}.profiles[{j}]"
            if not isinstance(entry, dict):
                problems.add(at, "must be a table like { way = [-1, 1], points = [[u, v], ...] }")
                continue
            problems.unknown(at, entry, PROFILE_FIELDS)
            way = entry.get("way")
            if not (isinstance(way, list) and len(way) == 2 and all(is_int(w) for w in way)):
                problems.add(f"{at}.way", f"must be two node indices [from, to] (-1 for none), got {way!r}")
                way = [-2, -2]
            closed = entry.get("closed", False)
            if not isinstance(closed, bool):
                problems.add(f"{at}.closed", f"must be true or false, got {closed!r}")
                closed = False
            points = entry.get("points")
            if not isinstance(points, list) or not all(
                isinstance(p, list) and len(p) == 2 and all(is_number(c) for c in p) for p in points
            ):
                problems.add(f"{at}.points", "must be a list of [u, v] pairs of finite numbers")
                continue
            if not points:
                problems.add(f"{at}.points", "needs at least 2 points (or exactly 1 for a single-point profile)")
                continue
            corners = entry.get("corners", [])
            if not (isinstance(corners, list) and all(is_int(c) for c in corners)):
                problems.add(f"{at}.corners", f"must be a list of point indices, got {corners!r}")
                corners = []
            try:
                curve = ProfileCurve(points, closed, tuple(corners))
            except CrackleError as error:
                problems.add(f"{at}.points", str(error))
                continue
            ways.append(tuple(way))
            curves.append(curve)
        result.append((tuple(ways), tuple(curves)))
    return result


def _read_arcs(arcs: Any, problems: Problems) -> list[Arc] | None:
    if not isinstance(arcs, list):
        problems.add("arcs", "needs a list of arcs (it may be empty only for a single-node pattern)")
        return None
    result = []
    for k, arc in enumerate(arcs):
        where = f"arcs[{k}]"
        if not isinstance(arc, dict):
            problems.add(where, "must be a table like { tail = 0, head = 1, length = 0.1, angle = 0.0 }")
            continue
        problems.unknown(where, arc, ARC_FIELDS)
        fields_ok = True
        for field in ("tail", "head"):
            if not is_int(arc.get(field)):
                problems.add(f"{where}.{field}", f"must be a node index, got {arc.get(field)!r}")
                fields_ok = False
        closes = arc.get("closes", False)
        if not isinstance(closes, bool):
            problems.add(f"{where}.closes", f"must be true or false, got {closes!r}")
            fields_ok = False
        if closes is True:
            for field in ("length", "angle"):
                if field in arc:
                    problems.add(f"{where}.{field}", "a closing arc's length and angle are measured from the layout; remove it")
                    fields_ok = False
            length, angle = 1.0, 0.0
        else:
            length, angle = arc.get("length"), arc.get("angle")
            if not (is_number(length) and length > 0):
                problems.add(f"{where}.length", f"must be a number > 0 (δ, pattern units), got {length!r}")
                fields_ok = False
            if not is_number(angle):
                problems.add(f"{where}.angle", f"must be a finite number of radians (α), got {angle!r}")
                fields_ok = False
        if fields_ok:
            result.append(Arc(arc["tail"], arc["head"], float(length), float(angle), closing=bool(closes)))
    return result


def read_template(path: Path, expected_key: str | None = None) -> CrackTemplate:
    """Load and validate one template file.

    Raises:
        AtlasError: unreadable file, invalid TOML, or any validation problem.
    """
    try:
        data = read_toml_bytes(Path(path), "template")
    except ValueError as error:
        raise AtlasError(str(error)) from None
    # A render asks for a template three times (validation, its cache key, preparation), and the
    # pan glass's 4.4 MB file takes 2-4 s to parse: parsed once per content in a process.
    memo = (hashlib.sha256(data).digest(), str(path), expected_key)
    if memo in _PARSED:
        _PARSED[memo] = _PARSED.pop(memo)  # most recently used last
        return _PARSED[memo]
    try:
        text, document = parse_toml(Path(path), data, "template")
    except ValueError as error:
        raise AtlasError(str(error)) from None
    template = template_from_document(document, str(path), expected_key, text)
    _PARSED[memo] = template
    while len(_PARSED) > PARSED_TEMPLATES:
        _PARSED.pop(next(iter(_PARSED)))
    return template


#: Templates kept parsed in a process (templates are immutable; least recently used dropped first).
PARSED_TEMPLATES = 32
_PARSED: dict[tuple[bytes, str, str | None], CrackTemplate] = {}


# --- writing ------------------------------------------------------------------------------


def _number(value: float) -> str:
    # repr() round-trips every float exactly, and TOML reads it.
    return repr(float(value))


def template_to_toml(template: CrackTemplate) -> str:
    """The template as a version-1 TOML document (deterministic: same template, same bytes)."""
    lines = [
        f"# crackle template {template.key}; format described in atlas/README.md",
        f'format = "{FORMAT}"',
        f"version = {VERSION}",
        f"name = {tomli_w.dumps({'x': template.name})[4:].strip()}",
        f"material = {tomli_w.dumps({'x': template.material})[4:].strip()}",
        f"description = {tomli_w.dumps({'x': template.description})[4:].strip()}",
        "nodes = [",
    ]
    for node_profiles in template.profiles:
        entries = []
        for (a, b), curve in zip(node_profiles.ways, node_profiles.curves):
            points = ", ".join(f"[{_number(u)}, {_number(v)}]" for u, v in curve.points)
            corners = f", corners = [{', '.join(str(c) for c in curve.corners)}]" if curve.corners else ""
            entries.append(
                f"{{ way = [{a}, {b}], closed = {'true' if curve.closed else 'false'}{corners}, points = [{points}] }}"
            )
        lines.append(f"  {{ profiles = [{', '.join(entries)}] }},")
    lines.append("]")
    lines.append("arcs = [")
    for arc in template.pattern.arcs:
        if arc.closing:
            lines.append(f"  {{ tail = {arc.tail}, head = {arc.head}, closes = true }},")
        else:
            lines.append(
                f"  {{ tail = {arc.tail}, head = {arc.head}, length = {_number(arc.length)}, angle = {_number(arc.angle)} }},"
            )
    lines.append("]")
    text = "\n".join(lines) + "\n"
    if template.synthesis:
        text += "\n" + tomli_w.dumps({"synthesis": dict(template.synthesis)})
    return text


# --- the atlas ----------------------------------------------------------------------------


@dataclass(frozen=True)
class AtlasEntry:
    """One row of :meth:`Atlas.entries`."""

    material: str
    name: str
    path: Path
    node_count: int
    arc_count: int
    description: str

    @property
    def key(self) -> str:
        return f"{self.material}/{self.name}"


@dataclass(frozen=True)
class Atlas:
    """Templates stored under ``root/<material>/<name>.toml``."""

    root: Path

    @classmethod
    def default(cls) -> Atlas:
        return cls(default_atlas_root())

    def path_of(self, material: str, name: str) -> Path:
        return self.root / material / f"{name}.toml"

    def keys(self) -> list[str]:
        """``material/name`` of every template file, materials in atlas order."""
        keys = []
        for material in MATERIALS:
            folder = self.root / material
            if folder.is_dir():
                keys.extend(f"{material}/{p.stem}" for p in sorted(folder.glob("*.toml")))
        return keys

    def resolve(self, key: str) -> Path:
        """The file of ``"material/name"``, with did-you-mean hints when there is none."""
        if not isinstance(key, str) or key.count("/") != 1:
            raise AtlasError(f"template {key!r}: template names look like MATERIAL/NAME, e.g. glass/star")
        material, name = key.split("/")
        if material not in MATERIALS:
            raise AtlasError(
                f"template {key!r}: unknown material {material!r}{did_you_mean(material, MATERIALS)}; "
                f"known: {', '.join(MATERIALS)}"
            )
        path = self.path_of(material, name)
        if not path.is_file():
            keys = self.keys()
            names = [k.split("/")[1] for k in keys if k.startswith(f"{material}/")]
            hint = did_you_mean(name, names)
            if not hint:
                hint = did_you_mean(key, keys)
            listed = ", ".join(keys) if keys else f"none: the atlas at {self.root} is empty"
            raise AtlasError(f"template {key!r}: not in the atlas{hint}; templates: {listed}")
        return path

    def load(self, key: str) -> CrackTemplate:
        """The template ``"material/name"``, validated."""
        return read_template(self.resolve(key), expected_key=key)

    def entries(self) -> list[AtlasEntry]:
        """Every template, loaded and validated (an invalid file raises)."""
        rows = []
        for key in self.keys():
            template = self.load(key)
            rows.append(
                AtlasEntry(
                    template.material,
                    template.name,
                    self.path_of(template.material, template.name),
                    template.pattern.node_count,
                    template.pattern.arc_count,
                    template.description,
                )
            )
        return rows

    def save(self, template: CrackTemplate) -> Path:
        """Write ``template`` to its place in the atlas (atomically) and return the path."""
        if not NAME_PATTERN.match(template.name):
            raise AtlasError(f"template name {template.name!r}: use lower-case letters, digits, '-' or '_'")
        path = self.path_of(template.material, template.name)
        write_atomically(path, template_to_toml(template))
        return path


# --- recipes: how the shipped atlas is made -------------------------------------------------------


def read_recipes(path: Path) -> list[dict[str, Any]]:
    """The ``[[template]]`` recipes of ``atlas/recipes.toml``."""
    try:
        _, document = read_toml(Path(path), "recipe file")
    except ValueError as error:
        raise AtlasError(str(error)) from None
    recipes = document.get("template")
    if not isinstance(recipes, list) or not recipes:
        raise AtlasError(f"{path}: template: needs a list of [[template]] recipes")
    return recipes


def reseeded(template: CrackTemplate, seed: int) -> CrackTemplate:
    """``template`` synthesized again from its recipe with another ``seed``."""
    recipe = dict(template.synthesis)
    if "generator" not in recipe:
        raise AtlasError(f"template {template.key} has no recipe to re-synthesize with a seed; leave the seed out")
    recipe.update(name=template.name, material=template.material, description=template.description, seed=seed)
    return synthesize(recipe)


def crack_template(atlas: Atlas, key: str | None, file: Path | None, seed: int | None) -> CrackTemplate:
    """The template a crack uses: ``key`` from ``atlas`` or the template ``file``, re-synthesized
    with ``seed`` when one is given. The one place this is decided: validation and preparation
    both call it, so the node indices a scene's edits are checked against are the rendered ones.

    Raises:
        CrackSetupError: field ``template``, ``template_file`` or ``seed``.
    """
    field = "template" if file is None else "template_file"
    try:
        template = atlas.load(key) if file is None else read_template(file)
        if seed is None:
            return template
        field = "seed"
        return reseeded(template, seed)
    except CrackleError as error:
        raise CrackSetupError(field, error.problems) from None


def build_atlas(recipes: list[Mapping[str, Any]], atlas: Atlas) -> list[Path]:
    """Synthesize every recipe and save it into ``atlas``; returns the paths written."""
    return [atlas.save(synthesize(recipe)) for recipe in recipes]
