"""Template crack models F = {P, C}: profiles per way through every node."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import V_PROFILE, template_of

from pipeline.crack.pattern import CrackPattern
from pipeline.crack.profile import ProfileCurve
from pipeline.crack.template import CrackTemplate, NodeProfiles
from pipeline.errors import TemplateError

RECTANGLE = ProfileCurve(np.array([[-1e-3, -1e-3], [1e-3, -1e-3], [1e-3, 1e-2], [-1e-3, 1e-2]]), closed=True)


def test_arc_profiles_follow_the_ways(y_pattern: CrackPattern) -> None:
    template = template_of(y_pattern)
    wide = V_PROFILE.scaled(2.0)
    node1 = NodeProfiles(((3, 2), (2, 0), (0, 3)), (V_PROFILE, wide, V_PROFILE.scaled(0.5)))
    template = CrackTemplate("y", "stone", y_pattern, (template.profiles[0], node1) + template.profiles[2:])
    start, end = template.arc_profiles(0)  # arc 0 -> 1 arrives at node 1 by the way (0, 3)
    assert start == V_PROFILE and end == V_PROFILE.scaled(0.5)
    start, end = template.arc_profiles(1)  # arc 1 -> 2 leaves node 1 by the way (3, 2)
    assert start == V_PROFILE
    assert template.key == "stone/y"
    assert template.max_radius() == pytest.approx(wide.radius)
    assert node1.curve((2, 0)) == wide


def _with_node_profiles(pattern: CrackPattern, node: int, profiles: NodeProfiles) -> tuple[NodeProfiles, ...]:
    base = list(template_of(pattern).profiles)
    base[node] = profiles
    return tuple(base)


@pytest.mark.parametrize(
    "node,ways,message",
    [
        (1, ((3, 2), (2, 0)), "needs 3 profile"),
        (1, ((3, 2), (3, 2), (0, 3)), "listed twice"),
        (1, ((3, 2), (2, 0), (0, 2)), "must pair the node's neighbours"),
        (0, ((1, -1), (1, -1)), "listed twice"),
        (0, ((1, -1), (-1, 2)), "ways must be"),
    ],
)
def test_wrong_ways_are_rejected(y_pattern: CrackPattern, node: int, ways: tuple, message: str) -> None:
    profiles = _with_node_profiles(y_pattern, node, NodeProfiles.uniform(ways, V_PROFILE))
    with pytest.raises(TemplateError, match=rf"nodes\[{node}\]\.profiles: .*{message}"):
        CrackTemplate("y", "stone", y_pattern, profiles)


def test_other_template_errors(y_pattern: CrackPattern) -> None:
    good = template_of(y_pattern).profiles
    with pytest.raises(TemplateError, match="unknown material 'cheese'"):
        CrackTemplate("y", "cheese", y_pattern, good)
    with pytest.raises(TemplateError, match="4 nodes but profiles for 3"):
        CrackTemplate("y", "stone", y_pattern, good[:3])
    mixed = _with_node_profiles(y_pattern, 2, NodeProfiles.uniform(y_pattern.ways(2), RECTANGLE))
    with pytest.raises(TemplateError, match="mix open and closed"):
        CrackTemplate("y", "stone", y_pattern, mixed)
    with pytest.raises(TemplateError, match="2 ways but 1 profile"):
        NodeProfiles(((1, -1), (-1, 1)), (V_PROFILE,))
    with pytest.raises(TemplateError, match="no profile for the way"):
        good[0].curve((5, 5))


def test_single_point_profiles_mix_with_either_kind(y_pattern: CrackPattern) -> None:
    profiles = _with_node_profiles(y_pattern, 2, NodeProfiles.uniform(y_pattern.ways(2), ProfileCurve.point()))
    assert CrackTemplate("y", "stone", y_pattern, profiles).profiles[2].curves[0].is_point
