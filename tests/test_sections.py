"""Cross sections along the skeleton (paper, Section 3.2)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import V_PROFILE
from pipeline.pattern import Arc, CrackPattern
from pipeline.profile import matched_samples
from pipeline.sections import arc_sections, skeleton_sections
from pipeline.skeleton import anchor_at, map_pattern
from pipeline.template import CrackTemplate, NodeProfiles
from test_skeleton import grid, sphere


def straight_template() -> CrackTemplate:
    pattern = CrackPattern(2, (Arc(0, 1, 1.0, 0.0),))
    wide, narrow = V_PROFILE.scaled(2.0), V_PROFILE.scaled(0.5)
    profiles = (NodeProfiles(pattern.ways(0), (wide, wide)), NodeProfiles(pattern.ways(1), (narrow, narrow)))
    return CrackTemplate("line", "stone", pattern, profiles)


def test_sections_interpolate_by_arc_length_in_the_local_frame() -> None:
    template = straight_template()
    mesh = grid()
    skeleton = map_pattern(mesh, template.pattern, anchor_at(mesh, [-0.5, 0.05, 0]), np.array([1.0, 0, 0]), 2.0)
    sections = arc_sections(skeleton.arcs[0], template, scale=2.0, count=16)
    arc = skeleton.arcs[0]
    assert sections.shape == (len(arc.points), 16, 3)
    start, end = matched_samples(*template.arc_profiles(0), 16)
    # Travel is +x, so t = n x d = +y (across) and depth goes along -z.
    np.testing.assert_allclose(sections[0][:, 1] - arc.points[0][1], 2.0 * start[:, 0], atol=1e-12)
    np.testing.assert_allclose(-sections[0][:, 2], 2.0 * start[:, 1], atol=1e-12)
    np.testing.assert_allclose(sections[-1][:, 1] - arc.points[-1][1], 2.0 * end[:, 0], atol=1e-12)
    # Every section lies in the plane through its vertex orthogonal to the direction of travel.
    np.testing.assert_allclose(sections[..., 0], np.broadcast_to(arc.points[:, None, 0], sections.shape[:2]), atol=1e-12)
    widths = np.ptp(sections[..., 1], axis=1)
    lam = arc.arc_lengths / arc.arc_lengths[-1]
    np.testing.assert_allclose(widths, 2.0 * ((1 - lam) * V_PROFILE.width * 2.0 + lam * V_PROFILE.width * 0.5), rtol=1e-6)


def test_sections_go_into_a_curved_surface(shipped_templates: dict) -> None:
    template = shipped_templates["stone/branching"]
    mesh = sphere()
    skeleton = map_pattern(mesh, template.pattern, anchor_at(mesh, [0, 0, 1.0], tolerance=0.01), np.array([1.0, 0, 0]), 0.5)
    sections = skeleton_sections(skeleton, template, 0.5)
    assert len(sections) == len(skeleton.arcs)
    deepest = min(float(np.linalg.norm(s, axis=2).min()) for s in sections)
    assert deepest < 1.0 - 0.5 * 0.5 * template.profiles[0].curves[0].depth  # reaches inside the sphere
