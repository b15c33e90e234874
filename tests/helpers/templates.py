"""Hand-made templates for tests."""

from __future__ import annotations

import numpy as np
from conftest import V_PROFILE

from helpers.meshes import sphere
from pipeline.crack.pattern import Arc, CrackPattern
from pipeline.crack.profile import ProfileCurve
from pipeline.crack.template import CrackTemplate, NodeProfiles
from pipeline.geometry.skeleton import anchor_at, map_pattern

#: Templates the property tests leave out: the pan glass's 6,670-node star takes ~30 s a carve.
STRESS_TEMPLATES = {"glass/pan"}


def uniform_template(pattern: CrackPattern, profile: ProfileCurve, material: str = "stone") -> CrackTemplate:
    return CrackTemplate(
        "t", material, pattern, tuple(NodeProfiles.uniform(pattern.ways(n), profile) for n in range(pattern.node_count))
    )


def sharp_turn() -> tuple:
    """A hairpin with a big profile on a small sphere: the paper's Fig. 7 case."""
    pattern = CrackPattern(3, (Arc(0, 1, 0.6, 0.0), Arc(1, 2, 0.6, np.radians(150))))
    wide = V_PROFILE.scaled(8.0)
    template = uniform_template(pattern, wide)
    mesh = sphere(4)
    skeleton = map_pattern(mesh, pattern, anchor_at(mesh, [0, 0, 1.0], tolerance=0.01), np.array([1.0, 0, 0]), 1.0)
    return skeleton, template


def unrolled(template: CrackTemplate) -> CrackTemplate:
    """``template`` synthesized again from its recipe without ``roll``: its sections upright.

    For the tests that pinned a sweep mechanism (a frame set back, a tube folding) on a case found
    with upright glass blades before the shipped glass templates leaned theirs (issue 36)."""
    from pipeline.crack.synthesis import synthesize

    recipe = {key: value for key, value in template.synthesis.items() if key != "roll"}
    return synthesize({**recipe, "name": template.name, "material": template.material})
