"""Template crack models ``F = {P, C}``: a pattern and the profile curves at its nodes (paper, Section 2)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.crack.pattern import CrackPattern
from pipeline.crack.profile import ProfileCurve
from pipeline.errors import TemplateError
from pipeline.materials import ATLAS_MATERIALS

#: The materials of the atlas, in the order the atlas lists them (from the one registry).
MATERIALS: tuple[str, ...] = ATLAS_MATERIALS

Way = tuple[int, int]


@dataclass(frozen=True)
class NodeProfiles:
    """The profile curves at one node, one per way through it (see :meth:`CrackPattern.ways`).

    Attributes:
        ways: ``(arrive_from, leave_to)`` node pairs, -1 for "starts/ends here".
        curves: the profile of each way, in the same order.
    """

    ways: tuple[Way, ...]
    curves: tuple[ProfileCurve, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "ways", tuple((int(a), int(b)) for a, b in self.ways))
        object.__setattr__(self, "curves", tuple(self.curves))
        if len(self.ways) != len(self.curves):
            raise TemplateError(f"{len(self.ways)} ways but {len(self.curves)} profile curves")

    @classmethod
    def uniform(cls, ways: tuple[Way, ...], curve: ProfileCurve) -> NodeProfiles:
        """The same profile on every way."""
        return cls(ways, (curve,) * len(ways))

    def curve(self, way: Way) -> ProfileCurve:
        for candidate, curve in zip(self.ways, self.curves):
            if candidate == way:
                return curve
        raise TemplateError(f"no profile for the way {way}; this node has {list(self.ways)}")

    def arriving_from(self, node: int) -> ProfileCurve:
        """The profile used where an arc from ``node`` ends here."""
        return next(c for (a, _), c in zip(self.ways, self.curves) if a == node)

    def leaving_to(self, node: int) -> ProfileCurve:
        """The profile used where an arc to ``node`` starts here."""
        return next(c for (_, b), c in zip(self.ways, self.curves) if b == node)


def way_problems(pattern: CrackPattern, node: int, ways: tuple[Way, ...]) -> list[str]:
    """What is wrong with ``ways`` as the ways through ``node`` (empty when they are right)."""
    around = sorted(pattern.neighbours[node])
    expected = len(pattern.ways(node))
    problems: list[str] = []
    if len(ways) != expected:
        kind = pattern.node_kind(node)
        problems.append(
            f"a {kind} node (degree {len(around)}) needs {expected} profile(s), one per way through it; got {len(ways)}"
        )
        return problems
    if len(set(ways)) != len(ways):
        problems.append("the same way is listed twice")
    if len(around) >= 2:
        arrivals = sorted(a for a, _ in ways)
        departures = sorted(b for _, b in ways)
        if arrivals != around or departures != around:
            problems.append(
                f"ways must pair the node's neighbours {around}: each once as arrival and once as departure, got {list(ways)}"
            )
    else:
        wanted = set(pattern.ways(node))
        if set(ways) != wanted:
            problems.append(f"ways must be {sorted(wanted)}, got {list(ways)}")
    return problems


@dataclass(frozen=True)
class CrackTemplate:
    """A template crack model of the atlas.

    Attributes:
        name: template name, unique within its material (``"star"``).
        material: one of :data:`MATERIALS`.
        pattern: the crack pattern graph ``P``.
        profiles: the profile curves ``C``, one :class:`NodeProfiles` per node.
        description: one line for people.
        synthesis: how the template was made (generator, parameters, seed), for provenance.
    """

    name: str
    material: str
    pattern: CrackPattern
    profiles: tuple[NodeProfiles, ...]
    description: str = ""
    synthesis: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "profiles", tuple(self.profiles))
        problems = self.problems()
        if problems:
            raise TemplateError(problems)

    @classmethod
    def _trusted(
        cls,
        name: str,
        material: str,
        pattern: CrackPattern,
        profiles: tuple[NodeProfiles, ...],
        description: str = "",
        synthesis: Mapping[str, Any] | None = None,
    ) -> CrackTemplate:
        """A template built by code that guarantees its consistency (an instance F(t0) of a valid
        template): skips the per-node checks, which would dominate a frame's cost."""
        template = object.__new__(cls)
        for key, value in (
            ("name", name),
            ("material", material),
            ("pattern", pattern),
            ("profiles", tuple(profiles)),
            ("description", description),
            ("synthesis", synthesis or {}),
        ):
            object.__setattr__(template, key, value)
        return template

    def problems(self) -> list[str]:
        """Every inconsistency between pattern and profiles, as ``nodes[i].profiles: ...`` lines."""
        problems: list[str] = []
        if self.material not in MATERIALS:
            problems.append(f"material: unknown material {self.material!r}; known: {', '.join(MATERIALS)}")
        if len(self.profiles) != self.pattern.node_count:
            return problems + [f"nodes: {self.pattern.node_count} nodes but profiles for {len(self.profiles)}"]
        closedness: set[bool] = set()
        for node, node_profiles in enumerate(self.profiles):
            for problem in way_problems(self.pattern, node, node_profiles.ways):
                problems.append(f"nodes[{node}].profiles: {problem}")
            closedness.update(c.closed for c in node_profiles.curves if not c.is_point)
        if len(closedness) > 1:
            problems.append("nodes: profiles mix open and closed curves; a template uses one kind so they interpolate")
        return problems

    @property
    def key(self) -> str:
        """``"material/name"``, the name the atlas knows it by."""
        return f"{self.material}/{self.name}"

    def arc_profiles(self, arc_index: int) -> tuple[ProfileCurve, ProfileCurve]:
        """The profiles at the start and the end of arc ``arc_index``, in its direction."""
        arc = self.pattern.arcs[arc_index]
        return self.profiles[arc.tail].leaving_to(arc.head), self.profiles[arc.head].arriving_from(arc.tail)

    def section_leans(self) -> np.ndarray:
        """``(n,)`` the lean (radians) each node's sections were made with: the recipe's ``roll``
        (:func:`~pipeline.crack.synthesis.section_leans`, the same seeded values again), zeros for
        a template made without one."""
        if "roll" not in self.synthesis:
            return np.zeros(self.pattern.node_count)
        from pipeline.crack.synthesis import MATERIAL_STYLES, section_leans, section_shape  # synthesis builds templates

        shape = section_shape(self.synthesis, MATERIAL_STYLES[self.material])
        return section_leans(self.pattern, shape, self.synthesis.get("seed", 0))

    def with_profiles_scaled(self, across: float = 1.0, down: float = 1.0) -> CrackTemplate:
        """The template with every profile's width (``u``) multiplied by ``across`` > 0 and its
        depth (``v``) by ``down`` > 0. A leaned section keeps its lean: its upright shape is scaled
        and leaned again (scaled as it stands, a glass blade made 300 times wider and 3 times deeper,
        as the wine glass's ``width`` and ``depth`` ask, leaned 88 degrees instead of 14)."""
        tangents = np.tan(self.section_leans())
        scaled = tuple(
            NodeProfiles(
                p.ways,
                tuple(
                    c if c.is_point else ProfileCurve._trusted(_scaled_points(c.points, across, down, lean), c.closed, c.corners)
                    for c in p.curves
                ),
            )
            for p, lean in zip(self.profiles, tangents)
        )
        return CrackTemplate(self.name, self.material, self.pattern, scaled, self.description, self.synthesis)

    def max_radius(self) -> float:
        """Largest profile radius in the template (pattern units)."""
        return max(c.radius for p in self.profiles for c in p.curves)


def _scaled_points(points: np.ndarray, across: float, down: float, lean: float) -> np.ndarray:
    """Profile points ``(m, 2)`` leaned by ``lean`` (``du/dv``) scaled ``across`` in ``u`` and
    ``down`` in ``v`` about their upright shape, and leaned by ``lean`` again."""
    if lean == 0.0:
        return points * [across, down]
    upright_u = points[:, 0] - lean * points[:, 1]
    depth = points[:, 1] * down
    return np.column_stack([upright_u * across + lean * depth, depth])
