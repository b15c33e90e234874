"""The template editor's model (paper, Section 2.3): a coarse pattern of control nodes and arcs in
the plane, one profile curve of control points, the material's perturb and smooth steps, and the
template they synthesize.

A :class:`TemplateDraft` is immutable: every edit returns a new draft. :meth:`TemplateDraft.recipe`
is an atlas recipe (``generator = "coarse"``, the points and edges as its parameters), so a saved
draft is rebuilt by ``crackle atlas build`` like every shipped template; its profile is a
``profile = { points, closed, corners }`` table (see :mod:`pipeline.crack.synthesis`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import tomlkit

from pipeline.atomic import write_atomically
from pipeline.crack.atlas import Atlas
from pipeline.crack.synthesis import MATERIAL_STYLES, synthesize
from pipeline.crack.template import CrackTemplate
from pipeline.edit.document import EditError, inline_value

#: The steps a new draft starts with: the material's perturbation (jagged, finer arcs), then its smoothing.
DEFAULT_STEPS: tuple[dict[str, Any], ...] = ({"op": "perturb", "segment_length": 0.05}, {"op": "smooth"})


@dataclass(frozen=True)
class TemplateDraft:
    """A template being drawn.

    Attributes:
        name, material: where it is saved (``<atlas>/<material>/<name>.toml``).
        points: control nodes ``(x, y)`` in pattern units; node 0 is the root (the impact point).
        edges: arcs as node index pairs.
        profile: the profile curve's control points ``(u, v)`` (pattern units, ``v`` into the surface).
        closed: whether the profile is a loop.
        steps: the perturb and smooth steps, with their parameters.
        seed: the steps' seed.
    """

    name: str = "drawn"
    material: str = "stone"
    points: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.5, 0.1), (1.0, 0.0), (0.4, -0.45))
    edges: tuple[tuple[int, int], ...] = ((0, 1), (1, 2), (1, 3))
    profile: tuple[tuple[float, float], ...] = ((-0.01, 0.0), (0.0, 0.03), (0.01, 0.0))
    closed: bool = False
    steps: tuple[dict[str, Any], ...] = DEFAULT_STEPS
    seed: int = 1

    @classmethod
    def for_material(cls, material: str) -> TemplateDraft:
        """A small draft with ``material``'s own profile."""
        if material not in MATERIAL_STYLES:
            raise EditError(f"material: unknown material {material!r}; known: {', '.join(MATERIAL_STYLES)}")
        profile = MATERIAL_STYLES[material].profile
        return cls(material=material, profile=tuple(map(tuple, profile.points.tolist())), closed=profile.closed)

    # --- the pattern ----------------------------------------------------------------------------

    def with_point(self, position: tuple[float, float], connect_to: int | None) -> TemplateDraft:
        """A node added at ``position`` and joined to node ``connect_to`` (None: not joined)."""
        point = (float(position[0]), float(position[1]))
        edges = self.edges
        if connect_to is not None:
            self._node(connect_to)
            edges = edges + ((connect_to, len(self.points)),)
        return replace(self, points=self.points + (point,), edges=edges)

    def moved(self, node: int, position: tuple[float, float]) -> TemplateDraft:
        self._node(node)
        points = list(self.points)
        points[node] = (float(position[0]), float(position[1]))
        return replace(self, points=tuple(points))

    def without_point(self, node: int) -> TemplateDraft:
        """Node ``node`` and its arcs removed (the root stays: a pattern starts there)."""
        self._node(node)
        if node == 0:
            raise EditError("node 0 is the root, where the crack starts: move it instead")
        points = self.points[:node] + self.points[node + 1 :]

        def renumber(i: int) -> int:
            return i - 1 if i > node else i

        edges = tuple((renumber(a), renumber(b)) for a, b in self.edges if node not in (a, b))
        return replace(self, points=points, edges=edges)

    def connected(self, a: int, b: int) -> TemplateDraft:
        """An arc between nodes ``a`` and ``b`` (closing a cycle when both are already reached)."""
        self._node(a)
        self._node(b)
        if a == b:
            raise EditError(f"an arc needs two nodes, got node {a} twice")
        if (a, b) in self.edges or (b, a) in self.edges:
            raise EditError(f"nodes {a} and {b} are already joined")
        return replace(self, edges=self.edges + ((a, b),))

    def disconnected(self, a: int, b: int) -> TemplateDraft:
        edges = tuple(e for e in self.edges if set(e) != {a, b})
        if len(edges) == len(self.edges):
            raise EditError(f"nodes {a} and {b} are not joined")
        return replace(self, edges=edges)

    def _node(self, node: int) -> None:
        if not 0 <= node < len(self.points):
            raise EditError(f"node {node}: no such node (0..{len(self.points) - 1})")

    # --- the profile and the steps -----------------------------------------------------------------

    def with_profile_point(self, index: int, position: tuple[float, float]) -> TemplateDraft:
        if not 0 <= index < len(self.profile):
            raise EditError(f"profile point {index}: no such point (0..{len(self.profile) - 1})")
        profile = list(self.profile)
        profile[index] = (float(position[0]), float(position[1]))
        return replace(self, profile=tuple(profile))

    def with_step(self, op: str, **parameters: Any) -> TemplateDraft:
        """The ``op`` step's parameters set (the step added when missing); ``None`` values are
        removed (the material's default applies)."""
        if op not in ("perturb", "smooth"):
            raise EditError(f"step {op!r}: known steps are perturb and smooth")
        steps = [dict(step) for step in self.steps]
        found = next((step for step in steps if step["op"] == op), None)
        if found is None:
            found = {"op": op}
            steps.append(found)
        for key, value in parameters.items():
            if value is None:
                found.pop(key, None)
            else:
                found[key] = value
        return replace(self, steps=tuple(steps))

    def without_step(self, op: str) -> TemplateDraft:
        return replace(self, steps=tuple(step for step in self.steps if step["op"] != op))

    # --- what it makes ----------------------------------------------------------------------------

    def recipe(self) -> dict[str, Any]:
        """The atlas recipe of this draft (``crackle atlas build`` rebuilds the template from it)."""

        def number(value: float) -> float:
            return float(f"{value:.6g}")

        return {
            "name": self.name,
            "material": self.material,
            "description": "Drawn in crackle edit's template editor",
            "seed": int(self.seed),
            "generator": "coarse",
            "parameters": {
                "points": [[number(x), number(y)] for x, y in self.points],
                "edges": [[int(a), int(b)] for a, b in self.edges],
            },
            "steps": [dict(step) for step in self.steps],
            "profile": {"points": [[number(u), number(v)] for u, v in self.profile], "closed": self.closed},
        }

    def template(self) -> CrackTemplate:
        """The template the recipe synthesizes.

        Raises:
            SynthesisError: the draft is not a pattern yet (a node not joined to the root, a bad
                profile), each problem named.
        """
        return synthesize(self.recipe())

    def save(self, atlas: Atlas) -> tuple[Path, Path]:
        """Write the template into ``atlas`` and its recipe into the atlas's ``recipes.toml``
        (replacing a recipe of the same material and name; the file's comments kept); both
        files whole or not at all. Returns both paths.

        Raises:
            SynthesisError: as :meth:`template`.
            AtlasError: an invalid name.
            EditError: the atlas's ``recipes.toml`` is not a list of ``[[template]]`` recipes.
        """
        template = self.template()
        recipes = atlas.root / "recipes.toml"
        document = tomlkit.parse(recipes.read_text(encoding="utf-8")) if recipes.is_file() else tomlkit.document()
        entries = document.get("template")
        if entries is None:
            document["template"] = tomlkit.aot()
            entries = document["template"]
        if not isinstance(entries, list):
            raise EditError(f"{recipes}: template: must be a list of [[template]] recipes")
        table = tomlkit.table()
        for key, value in self.recipe().items():
            table[key] = inline_value(value)
        for index, entry in enumerate(entries):
            if entry.get("name") == self.name and entry.get("material") == self.material:
                entries[index] = table
                break
        else:
            entries.append(table)
        path = atlas.save(template)
        # One blank line before each recipe, as the shipped recipes.toml has them.
        text = re.sub(r"(?<=[^\n])\n\[\[template\]\]", "\n\n[[template]]", tomlkit.dumps(document))
        write_atomically(recipes, text)
        return path, recipes


def ground_point(origin: tuple[float, float, float], direction: tuple[float, float, float]) -> tuple[float, float] | None:
    """Where a click's ray meets the pattern's plane ``z = 0`` (None: it never does)."""
    if abs(direction[2]) < 1e-12:
        return None
    t = -origin[2] / direction[2]
    if t <= 0 or not math.isfinite(t):
        return None
    return (origin[0] + t * direction[0], origin[1] + t * direction[1])
