"""Cross sections along the skeleton (paper, Section 3.2), as the sweep computes them."""

from __future__ import annotations

import numpy as np
from conftest import V_PROFILE
from helpers.meshes import grid, sphere

from pipeline.crack.pattern import Arc, CrackPattern
from pipeline.crack.profile import matched_samples
from pipeline.crack.template import CrackTemplate, NodeProfiles
from pipeline.geometry.skeleton import anchor_at, map_pattern
from pipeline.geometry.sweep.building import build_chains


def straight_template() -> CrackTemplate:
    pattern = CrackPattern(2, (Arc(0, 1, 1.0, 0.0),))
    wide, narrow = V_PROFILE.scaled(2.0), V_PROFILE.scaled(0.5)
    profiles = (NodeProfiles(pattern.ways(0), (wide, wide)), NodeProfiles(pattern.ways(1), (narrow, narrow)))
    return CrackTemplate("line", "stone", pattern, profiles)


def test_sections_interpolate_by_arc_length_in_the_local_frame() -> None:
    template = straight_template()
    mesh = grid()
    skeleton = map_pattern(mesh, template.pattern, anchor_at(mesh, [-0.5, 0.05, 0]), np.array([1.0, 0, 0]), 2.0)
    chain = build_chains(skeleton, template, 2.0, count=16)[0]
    arc = skeleton.arcs[0]
    rings = chain.rings()
    assert rings.shape == (len(arc.points), 18, 3)  # 16 samples of the open profile + 2 lid points
    start, end = matched_samples(*template.arc_profiles(0), 16)
    # Travel is +x, so t = n x d = +y (across) and depth goes along -z; the curve part of each
    # ring (all but the lid) is X_k = (1 - λ_k) C_i + λ_k C_j scaled to object units.
    lam = arc.arc_lengths / arc.arc_lengths[-1]
    for k in range(len(arc.points)):
        expected = 2.0 * ((1 - lam[k]) * start + lam[k] * end)
        curve = np.column_stack([rings[k, :, 1] - arc.points[k][1], -rings[k, :, 2]])
        for point in expected:  # the ring may run either way round: compare as point sets
            assert np.min(np.linalg.norm(curve - point, axis=1)) < 1e-12
    # Every section lies in the plane through its vertex orthogonal to the direction of travel.
    np.testing.assert_allclose(rings[..., 0], np.broadcast_to(arc.points[:, None, 0], rings.shape[:2]), atol=1e-12)
    widths = np.ptp(rings[..., 1], axis=1)
    np.testing.assert_allclose(widths, 2.0 * ((1 - lam) * V_PROFILE.width * 2.0 + lam * V_PROFILE.width * 0.5), rtol=1e-6)


def test_sections_go_into_a_curved_surface(shipped_templates: dict) -> None:
    template = shipped_templates["stone/branching"]
    mesh = sphere()
    skeleton = map_pattern(mesh, template.pattern, anchor_at(mesh, [0, 0, 1.0], tolerance=0.01), np.array([1.0, 0, 0]), 0.5)
    chains = build_chains(skeleton, template, 0.5)
    deepest = min(float(np.linalg.norm(c.rings(), axis=2).min()) for c in chains)
    assert deepest < 1.0 - 0.5 * 0.5 * template.profiles[0].curves[0].depth  # reaches inside the sphere
    lid_top = max(float(np.linalg.norm(c.rings(), axis=2).max()) for c in chains)
    assert lid_top > 1.0  # the lid pokes out of the surface
