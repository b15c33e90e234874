"""Carving volumes (paper, Sections 3.2-3.4): chains, tubes, end volumes, adaptive resampling."""

from __future__ import annotations

import manifold3d
import numpy as np
import pytest
from conftest import V_PROFILE
from test_skeleton import grid, sphere

from pipeline.crack.pattern import Arc, CrackPattern
from pipeline.crack.profile import ProfileCurve
from pipeline.crack.template import CrackTemplate, NodeProfiles
from pipeline.geometry.skeleton import anchor_at, map_pattern
from pipeline.geometry.volume import (
    build_chains,
    carving_volume,
    chain_tube,
    folded_segments,
    resample_chain,
)


def solid(vertices: np.ndarray, faces: np.ndarray) -> manifold3d.Manifold:
    return manifold3d.Manifold(manifold3d.Mesh64(np.array(vertices, order="C"), np.array(faces, dtype=np.uint64, order="C")))


def uniform_template(pattern: CrackPattern, profile: ProfileCurve, material: str = "stone") -> CrackTemplate:
    return CrackTemplate("t", material, pattern, tuple(NodeProfiles.uniform(pattern.ways(n), profile) for n in range(pattern.node_count)))


@pytest.mark.parametrize("key", ["glass/star", "ice/impact", "stone/eggshell", "wood/grain", "clay/network", "metal/branching"])
def test_every_tube_is_a_valid_outward_solid(key: str, shipped_templates: dict) -> None:
    template = shipped_templates[key]
    mesh = sphere(3)
    skeleton = map_pattern(mesh, template.pattern, anchor_at(mesh, [0, 0, 1.0], tolerance=0.02), np.array([1.0, 0, 0]), 0.4)
    volume = carving_volume(skeleton, template, 0.4)
    assert volume.folds == 0
    for vertices, faces in volume.tubes:
        tube = solid(vertices, faces)
        assert tube.status() == manifold3d.Error.NoError
        assert tube.volume() > 0


def test_chains_run_through_binary_nodes(y_pattern: CrackPattern, square_pattern: CrackPattern) -> None:
    mesh = grid()
    anchor = anchor_at(mesh, [0.0, 0.0, 0.0])
    template = uniform_template(y_pattern, V_PROFILE)
    chains = build_chains(map_pattern(mesh, y_pattern, anchor, np.array([1.0, 0, 0]), 1.0), template, 1.0)
    # The crack runs straight on through the Y's n-ary node (turning 45 degrees at most): two chains.
    assert len(chains) == 2 and sorted(len(c.points) for c in chains)[1] > sorted(len(c.points) for c in chains)[0]
    sharp = CrackPattern(4, (Arc(0, 1, 1.0, 0.0), Arc(1, 2, 0.5, 1.2), Arc(1, 3, 0.5, -1.2)))
    chains = build_chains(map_pattern(mesh, sharp, anchor, np.array([1.0, 0, 0]), 1.0), uniform_template(sharp, V_PROFILE), 1.0)
    assert len(chains) == 3  # no branch continues within 45 degrees: three chains meet there
    straight = CrackPattern(4, (Arc(0, 1, 0.5, 0.0), Arc(1, 2, 0.5, 0.2), Arc(2, 3, 0.5, -0.2)))
    chains = build_chains(map_pattern(mesh, straight, anchor, np.array([1.0, 0, 0]), 1.0), uniform_template(straight, V_PROFILE), 1.0)
    assert len(chains) == 1 and not chains[0].loop
    loop = build_chains(map_pattern(mesh, square_pattern, anchor, np.array([1.0, 0, 0]), 0.5),
                        uniform_template(square_pattern, V_PROFILE), 0.5)
    assert len(loop) == 1 and loop[0].loop
    vertices, faces = chain_tube(loop[0])
    assert solid(vertices, faces).status() == manifold3d.Error.NoError


def test_open_profiles_get_a_lid_above_the_surface(y_pattern: CrackPattern) -> None:
    mesh = grid()
    template = uniform_template(y_pattern, V_PROFILE)
    chains = build_chains(map_pattern(mesh, y_pattern, anchor_at(mesh, [0, 0, 0]), np.array([1.0, 0, 0]), 1.0), template, 1.0)
    rings = chains[0].rings()
    assert rings[..., 2].max() > 0.0  # the lid pokes out of the surface
    assert rings[..., 2].min() == pytest.approx(-V_PROFILE.depth, rel=0.05)


def test_a_crack_that_shrinks_to_a_point_ends_in_an_apex() -> None:
    pattern = CrackPattern(2, (Arc(0, 1, 1.0, 0.0),))
    point = ProfileCurve.point()
    template = CrackTemplate("t", "stone", pattern, (NodeProfiles.uniform(pattern.ways(0), V_PROFILE),
                                                     NodeProfiles.uniform(pattern.ways(1), point)))
    mesh = grid()
    volume = carving_volume(map_pattern(mesh, pattern, anchor_at(mesh, [0, 0, 0]), np.array([1.0, 0, 0]), 1.0), template, 1.0)
    tube = solid(*volume.tubes[0])
    assert tube.status() == manifold3d.Error.NoError and tube.volume() > 0


def sharp_turn() -> tuple:
    """A hairpin with a big profile on a small sphere: the paper's Fig. 7 case."""
    pattern = CrackPattern(3, (Arc(0, 1, 0.6, 0.0), Arc(1, 2, 0.6, np.radians(150))))
    wide = V_PROFILE.scaled(8.0)
    template = uniform_template(pattern, wide)
    mesh = sphere(4)
    skeleton = map_pattern(mesh, pattern, anchor_at(mesh, [0, 0, 1.0], tolerance=0.01), np.array([1.0, 0, 0]), 1.0)
    return skeleton, template


def test_resampling_removes_the_self_intersection_of_a_sharp_turn() -> None:
    skeleton, template = sharp_turn()
    raw = build_chains(skeleton, template, 1.0)
    assert sum(folded_segments(chain) for chain in raw) > 0
    unresampled = carving_volume(skeleton, template, 1.0, resample=False)
    assert unresampled.folds > 0
    resampled = carving_volume(skeleton, template, 1.0, resample=True)
    assert resampled.folds == 0
    for chain in resampled.chains:
        gaps = np.linalg.norm(np.diff(chain.points, axis=0), axis=1)
        reach = chain.radii[:-1] + chain.radii[1:]
        assert np.all(gaps[1:-1] >= reach[1:-1] - 1e-12)  # merged where sections could meet
        assert np.all(gaps <= 2 * reach + 1e-12)           # split where too long
    for vertices, faces in resampled.tubes:
        assert solid(vertices, faces).status() == manifold3d.Error.NoError


def test_resampling_splits_long_segments_and_keeps_the_ends() -> None:
    pattern = CrackPattern(2, (Arc(0, 1, 2.0, 0.0),))
    template = uniform_template(pattern, V_PROFILE)
    mesh = grid(n=2)
    chain = build_chains(map_pattern(mesh, pattern, anchor_at(mesh, [-1.0, 0.1, 0]), np.array([1.0, 0, 0]), 1.0), template, 1.0)[0]
    resampled = resample_chain(chain)
    assert len(resampled.points) > len(chain.points)
    np.testing.assert_allclose(resampled.points[0], chain.points[0])
    np.testing.assert_allclose(resampled.points[-1], chain.points[-1])



def test_the_sweep_cache_reuses_unchanged_chains_and_forgets_old_ones(shipped_templates: dict) -> None:
    from pipeline.geometry.volume import SweepCache

    template = shipped_templates["stone/branching"]
    mesh = sphere(3)
    skeleton = map_pattern(mesh, template.pattern, anchor_at(mesh, [0, 0, 1.0], tolerance=0.02), np.array([1.0, 0, 0]), 0.4)
    cache = SweepCache()
    first = carving_volume(skeleton, template, 0.4, cache=cache)
    cache.next_frame()
    again = carving_volume(skeleton, template, 0.4, cache=cache)
    assert all(a[0] is b[0] for a, b in zip(first.tubes, again.tubes))  # reused, not recomputed
    plain = carving_volume(skeleton, template, 0.4)
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(first.tubes, plain.tubes))
    cache.next_frame()
    cache.next_frame()
    assert len(cache) == 0
