"""The independent validity check of carving volumes: exact triangle-triangle crossings and the
generalized winding number, tested on cases whose answer is known by construction."""

from __future__ import annotations

from fractions import Fraction
from unittest import mock

import manifold3d
import numpy as np
import pytest
import trimesh
from helpers.templates import sharp_turn
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.geometry import solid_check, surface
from pipeline.geometry.solid_check import (
    candidate_pairs,
    crossing_pairs,
    free_heights,
    opened_fraction,
    triangles_cross,
    winding_numbers,
)
from pipeline.geometry.surface import _ray_triangle, ray_hits

FLAT = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

PAIRS = {
    # name: (second triangle, crosses?)
    "pierces": (np.array([[0.2, 0.2, -0.5], [0.2, 0.2, 0.5], [0.6, 0.3, 0.0]]), True),
    "above": (FLAT + [0.0, 0.0, 0.1], False),
    "touches at a corner": (np.array([[0.0, 0.0, 0.0], [-1.0, 0.0, 0.5], [0.0, -1.0, 0.5]]), False),
    "touches along an edge": (np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 1.0]]), False),
    "rests on the face": (np.array([[0.2, 0.2, 0.0], [0.3, 0.2, 1.0], [0.2, 0.3, 1.0]]), False),
    "coplanar, same way": (FLAT * 0.5 + [0.1, 0.1, 0.0], True),
    "coplanar, opposite way": ((FLAT * 0.5 + [0.1, 0.1, 0.0])[::-1], False),
    "coplanar, apart": (FLAT + [2.0, 0.0, 0.0], False),
}


@pytest.mark.parametrize("name", PAIRS)
def test_triangle_pairs_with_a_known_answer(name: str) -> None:
    second, expected = PAIRS[name]
    assert triangles_cross(FLAT[None], second[None], 1e-12)[0] == expected
    assert triangles_cross(second[None], FLAT[None], 1e-12)[0] == expected  # symmetric


#: A face and a sliver of the fandisk's glass/star carving volume (object units, size 0.58): they
#: meet at nearly one point (two vertices 2e-11 apart) and, in exact rational arithmetic, the
#: segments where each meets the other's plane are 2.9e-9 apart: they do not cross. The sliver's
#: corner at that point is 6e-11 off the face's plane, at the end of an edge that meets the plane
#: 3e-9 from it; snapped onto the plane (the tolerance is 5.8e-10 for a mesh of that size) it
#: stretched the sliver's interval past the face's, and the check found a crossing.
NEAR_MISS = (
    np.array(
        [
            [-0.0021709920399978237, -0.16775078181871753, 0.4379076391091538],
            [-0.002107486903135882, -0.17856857019554445, 0.44072254083728984],
            [-0.0015614443661448906, -0.16775078181871753, 0.43790763910915387],
        ]
    ),
    np.array(
        [
            [-0.0021085923606100196, -0.17874637460509052, 0.44077274396756594],
            [-0.0021074869125297722, -0.17856856860209733, 0.440722540360083],
            [-0.0021074865355475893, -0.17857021344420138, 0.4407164827648602],
        ]
    ),
)


#: Drawn by the property below's construction (1 in 3,000 draws): the second triangle's first
#: corner 7e-10 off the first's plane, its edge to the second corner 2.8e-9 off on the other side:
#: that edge meets the plane a fifth of the way along it. The exact segments miss by 0.15; with
#: the corner snapped onto the plane (tolerance 1e-9) the check found them crossing.
GRAZING = (
    np.array(
        [
            [-0.8634066129091817, -0.01519778234497604, 0.1268377027735912],
            [0.1458401701745129, -0.9330092400530188, -0.8351070512098726],
            [-0.9302277380549056, -0.04116237499005382, 0.027865717338756202],
        ]
    ),
    np.array(
        [
            [-0.5492647266913955, -0.32978979853495766, -0.22680121068277473],
            [0.008388901455939322, -0.29283199377447955, 0.26209390802024796],
            [-0.4943774205583776, 0.4835469359046883, -0.9147773802990853],
        ]
    ),
)


@pytest.mark.parametrize("tolerance", [0.0, 4.5e-11, 5.8e-10, 1e-9, 1e-8])
@pytest.mark.parametrize("pair", ["near miss", "grazing"])
def test_triangles_that_miss_in_exact_arithmetic_do_not_cross_at_any_tolerance(pair: str, tolerance: float) -> None:
    first, second = {"near miss": NEAR_MISS, "grazing": GRAZING}[pair]
    assert exact_overlap(first, second) < 0
    assert not triangles_cross(first[None], second[None], tolerance)[0]
    assert not triangles_cross(second[None], first[None], tolerance)[0]


@pytest.mark.parametrize("tolerance", [0.0, 4.5e-11, 5.8e-10, 1e-8])
def test_the_near_miss_slid_into_the_face_crosses(tolerance: float) -> None:
    """The fandisk pair a hair further in: the sliver slid 1e-7 along the line where the two planes
    meet (each still straddles the other's plane) one way overlaps the face's segment by about that."""
    face, sliver = NEAR_MISS
    line = np.cross(np.cross(face[1] - face[0], face[2] - face[0]), np.cross(sliver[1] - sliver[0], sliver[2] - sliver[0]))
    line *= 1e-7 / np.linalg.norm(line)
    crossing = [bool(triangles_cross(face[None], (sliver + sign * line)[None], tolerance)[0]) for sign in (1.0, -1.0)]
    assert sorted(crossing) == [False, True]


def exact_overlap(first: np.ndarray, second: np.ndarray) -> Fraction | None:
    """In exact rational arithmetic on the floats given: the length (in units of the planes' line
    direction, unnormalized) by which the segments where each triangle meets the other's plane
    overlap; negative where they miss, None where a triangle lies wholly on one side of the other's
    plane or both are coplanar (no segments)."""

    def sub(a, b):
        return [x - y for x, y in zip(a, b)]

    def cross(a, b):
        return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]

    def dot(a, b):
        return sum(x * y for x, y in zip(a, b))

    a = [[Fraction(float(x)) for x in p] for p in first]
    b = [[Fraction(float(x)) for x in p] for p in second]
    na, nb = cross(sub(a[1], a[0]), sub(a[2], a[0])), cross(sub(b[1], b[0]), sub(b[2], b[0]))
    da, db = [dot(sub(p, b[0]), nb) for p in a], [dot(sub(p, a[0]), na) for p in b]
    if min(da) >= 0 or max(da) <= 0 or min(db) >= 0 or max(db) <= 0:
        return None
    line = cross(na, nb)

    def segment(t: list, d: list) -> tuple:
        ends = [dot(t[i], line) for i in range(3) if d[i] == 0]
        for i in range(3):
            j = (i + 1) % 3
            if d[i] * d[j] < 0:
                w = d[i] / (d[i] - d[j])
                ends.append(dot([t[i][k] + w * (t[j][k] - t[i][k]) for k in range(3)], line))
        return min(ends), max(ends)

    (a0, a1), (b0, b1) = segment(a, da), segment(b, db)
    return (min(a1, b1) - max(a0, b0)) / Fraction(float(np.sqrt(float(dot(line, line)))))


@settings(max_examples=300, deadline=None)
@given(
    corners=st.lists(st.floats(-1.0, 1.0), min_size=12, max_size=12),
    offset=st.floats(-14.0, -6.0),
    graze=st.floats(-9.0, -3.0),
    side=st.sampled_from([-1.0, 1.0]),
    at_corner=st.booleans(),
    tolerance=st.sampled_from([0.0, 1e-12, 1e-10, 1e-9]),
)
def test_the_crossing_check_agrees_with_exact_arithmetic(
    corners: list, offset: float, graze: float, side: float, at_corner: bool, tolerance: float
) -> None:
    """Pairs built like the near misses a Boolean leaves: a corner of the second triangle a hair
    (1e-14 to 1e-6) off the first's plane, at one of the first's corners or inside it, with an
    edge from it nearly in that plane (its other end 1e-9 to 1e-3 off on the other side). Where
    the exact segments miss, the check says they do not cross, whatever its tolerance; where they
    overlap by more than the tolerance and no corner lies within it of the other plane, it says
    they do. (Before the intervals were taken from unsnapped distances, 1 in 3,000 such draws was
    found crossing where the exact segments missed: GRAZING, kept above as a known answer.)"""
    first = np.array(corners[:9]).reshape(3, 3)
    normal = np.cross(first[1] - first[0], first[2] - first[0])
    if np.linalg.norm(normal) < 1e-3:
        return  # a degenerate first triangle: no plane to be near
    normal /= np.linalg.norm(normal)
    base = first[0] if at_corner else first.mean(axis=0)
    near = base + side * 10.0**offset * normal
    step = np.array(corners[9:12])
    along = step - (step @ normal) * normal  # in the first's plane
    if np.linalg.norm(along) < 1e-3:
        return
    grazing = near + along - side * 10.0**graze * normal
    far = base - 0.5 * along + side * normal
    second = np.array([near, grazing, far])
    overlap = exact_overlap(first, second)
    if overlap is None:
        return
    found = bool(triangles_cross(first[None], second[None], tolerance)[0])
    if overlap < -1e-12:
        assert not found
    distances = np.concatenate(
        [(first - second[0]) @ np.cross(second[1] - second[0], second[2] - second[0]), (second - first[0]) @ normal]
    )
    if overlap > tolerance + 1e-12 and np.abs(distances).min() > 10 * tolerance + 1e-15:
        assert found


def rotation(angles: tuple[float, float, float]) -> np.ndarray:
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rx @ ry @ rz


@settings(max_examples=60, deadline=None)
@given(
    angles=st.tuples(*[st.floats(-np.pi, np.pi)] * 3),
    shift=st.tuples(*[st.floats(-100, 100)] * 3),
    scale=st.floats(1e-3, 1e3),
    name=st.sampled_from(sorted(PAIRS)),
)
def test_crossing_does_not_depend_on_placement(angles: tuple, shift: tuple, scale: float, name: str) -> None:
    second, expected = PAIRS[name]
    r = rotation(angles)
    move = lambda t: (t @ r.T) * scale + np.array(shift)  # noqa: E731
    tolerance = 1e-9 * scale * 4 + 1e-12 * max(np.abs(shift))
    assert triangles_cross(move(FLAT)[None], move(second)[None], tolerance)[0] == expected


def torus() -> trimesh.Trimesh:
    return trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=48, minor_sections=16)


@pytest.mark.parametrize("shape", ["icosphere", "torus", "box"])
def test_valid_solids_have_no_crossings(shape: str) -> None:
    mesh = {"icosphere": lambda: trimesh.creation.icosphere(3), "torus": torus, "box": lambda: trimesh.creation.box()}[shape]()
    report = crossing_pairs(mesh.vertices, mesh.faces)
    assert report.valid and report.summary()["crossing_triangle_pairs"] == 0


def test_overlapping_parts_and_folds_are_told_apart() -> None:
    a = trimesh.creation.box()
    b = trimesh.creation.box()
    b.apply_translation([0.5, 0.3, 0.2])
    vertices = np.vstack([a.vertices, b.vertices])
    faces = np.vstack([a.faces, b.faces + len(a.vertices)])
    parts = np.repeat([0, 1], [len(a.faces), len(b.faces)])
    report = crossing_pairs(vertices, faces, parts)
    assert not report.valid and len(report.overlaps) > 0 and len(report.self_intersections) == 0
    assert report.overlapping_parts().tolist() == [[0, 1]]
    # The same two boxes as one part: a self-intersection of that part.
    single = crossing_pairs(vertices, faces)
    assert len(single.self_intersections) == len(report.pairs) and single.folded_parts().tolist() == [0]
    # Apart, they are valid.
    b.apply_translation([5.0, 0.0, 0.0])
    apart = crossing_pairs(np.vstack([a.vertices, b.vertices]), faces, parts)
    assert apart.valid


@pytest.mark.parametrize("chunk", [1, 7, 1 << 23])
def test_candidate_pairs_are_every_pair_of_overlapping_boxes(chunk: int) -> None:
    """Made a few pairs at a time or all at once, the candidates are exactly the pairs of triangles
    whose boxes overlap (every pair tested): 200 scattered triangles and a crowded cell of 60
    thin ones through one point."""
    rng = np.random.default_rng(5)
    scattered = rng.uniform(0.0, 1.0, (200, 1, 3)) + rng.normal(0.0, 0.03, (200, 3, 3))
    angles = rng.uniform(0.0, np.pi, 60)
    spoke = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(60)]) * 0.2
    crowded = np.stack([0.5 - spoke, 0.5 + spoke, 0.5 + spoke + [0.0, 0.0, 1e-3]], axis=1)
    corners = np.concatenate([scattered, crowded])
    with mock.patch.object(solid_check, "PAIR_CHUNK", chunk):
        pairs = candidate_pairs(corners)
    low, high = corners.min(axis=1), corners.max(axis=1)
    i, j = np.triu_indices(len(corners), 1)
    overlap = np.all((low[i] <= high[j]) & (low[j] <= high[i]), axis=1)
    assert np.array_equal(pairs, np.column_stack([i[overlap], j[overlap]]))


def test_crossings_found_a_few_pairs_at_a_time_are_the_same() -> None:
    a, b = trimesh.creation.box(), trimesh.creation.box()
    b.apply_translation([0.5, 0.3, 0.2])
    vertices = np.vstack([a.vertices, b.vertices])
    faces = np.vstack([a.faces, b.faces + len(a.vertices)])
    whole = crossing_pairs(vertices, faces)
    with mock.patch.object(solid_check, "PAIR_CHUNK", 3):
        chunked = crossing_pairs(vertices, faces)
    assert len(whole.pairs) > 0 and np.array_equal(chunked.pairs, whole.pairs)


def test_a_folded_sweep_is_found() -> None:
    """The paper's Fig. 7 case swept without resampling folds; with resampling it does not."""

    from pipeline.geometry.cutter.volume import carving_volume
    from pipeline.geometry.sweep.tubes import chain_tube

    skeleton, template = sharp_turn()
    folded = carving_volume(skeleton, template, 1.0, resample=False)
    assert folded.folds > 0
    assert any(not crossing_pairs(*chain_tube(chain)).valid for chain in folded.chains)
    resampled = carving_volume(skeleton, template, 1.0)
    assert crossing_pairs(resampled.vertices, resampled.faces, resampled.parts).valid


def test_winding_numbers_inside_outside_and_overlap() -> None:
    sphere = trimesh.creation.icosphere(3)
    points = np.array([[0.0, 0.0, 0.0], [0.5, 0.2, -0.3], [2.0, 0.0, 0.0], [0.0, -1.5, 0.4]])
    np.testing.assert_allclose(winding_numbers(sphere.vertices, sphere.faces, points), [1, 1, 0, 0], atol=1e-9)
    # Turned inside out: -1 inside.
    assert winding_numbers(sphere.vertices, sphere.faces[:, ::-1], points[:1])[0] == pytest.approx(-1.0)
    # Two overlapping spheres as one mesh: 2 where they overlap (what a Boolean engine gets wrong).
    other = sphere.vertices + [0.8, 0.0, 0.0]
    both_v = np.vstack([sphere.vertices, other])
    both_f = np.vstack([sphere.faces, sphere.faces + len(sphere.vertices)])
    w = winding_numbers(both_v, both_f, np.array([[0.4, 0.0, 0.0], [-0.5, 0.0, 0.0], [1.5, 0.0, 0.0]]), chunk=1000)
    np.testing.assert_allclose(w, [2, 1, 1], atol=1e-9)


def test_the_torus_hole_is_outside() -> None:
    mesh = torus()
    w = winding_numbers(mesh.vertices, mesh.faces, np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.1]]))
    np.testing.assert_allclose(w, [0, 1, 1], atol=1e-9)


def test_rays_meet_the_first_face_within_their_reach() -> None:
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    origins = np.array([[0.2, 0.3, 5.0], [0.2, 0.3, 5.0], [3.0, 3.0, 5.0], [0.0, 0.0, 0.0], [0.1, 0.1, 5.0]])
    directions = np.array([[0, 0, -1.0], [0, 0, -1.0], [0, 0, -1.0], [1.0, 0, 0], [0, 0, 1.0]])
    reach = np.array([10.0, 3.0, 10.0, 10.0, 10.0])
    faces, distances = ray_hits(np.asarray(box.vertices)[np.asarray(box.faces)], origins, directions, reach)
    assert np.allclose(distances[[0, 3]], [4.0, 1.0])
    normals = np.asarray(box.face_normals)
    assert np.allclose(normals[faces[0]], [0, 0, 1.0]) and np.allclose(normals[faces[3]], [1.0, 0, 0])
    # Too short, beside the box, pointing away.
    assert (faces[[1, 2, 4]] == -1).all() and np.isinf(distances[[1, 2, 4]]).all()


def every_ray_against_every_face(
    corners: np.ndarray, origins: np.ndarray, directions: np.ndarray, reach: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The reference for :func:`ray_hits`: no grouping, no boxes; the nearest hit, the lowest face on a tie."""
    a = corners[:, 0]
    u, v, t, usable = _ray_triangle(origins[:, None], directions[:, None], a, corners[:, 1] - a, corners[:, 2] - a)
    hit = usable & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= reach[:, None])
    t = np.where(hit, t, np.inf)
    nearest = np.argmin(t, axis=1)
    best = t[np.arange(len(t)), nearest]
    return np.where(np.isfinite(best), nearest, -1), best


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), count=st.integers(20, 400), reach=st.floats(0.3, 3.0), spread=st.floats(0.0, 1.5))
def test_grouped_rays_meet_what_every_ray_against_every_face_meets(seed: int, count: int, reach: float, spread: float) -> None:
    """Grouping rays by cells and looking a short reach first changes nothing: each ray meets the
    face, at the distance, that testing it against every face gives (a bumpy sphere, rays from
    near its surface in and out, of mixed reaches, some along its faces' edges)."""
    rng = np.random.default_rng(seed)
    ball = trimesh.creation.icosphere(subdivisions=3)
    vertices = np.asarray(ball.vertices) * (1.0 + 0.05 * rng.standard_normal((len(ball.vertices), 1)))
    corners = vertices[np.asarray(ball.faces)]
    on_edges = corners[rng.integers(0, len(corners), count), 0]  # through a vertex: faces tie there
    points = rng.standard_normal((count, 3))
    points = np.where(rng.random((count, 1)) < 0.2, on_edges, points / np.linalg.norm(points, axis=1, keepdims=True))
    directions = -points + spread * rng.standard_normal((count, 3))
    directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-12)
    origins = points * (1.0 + 0.1 * rng.random((count, 1))) - 0.05 * directions
    reaches = reach * (0.2 + 0.8 * rng.random(count))
    expected_faces, expected_distances = every_ray_against_every_face(corners, origins, directions, reaches)
    # The default batch tests these few pairs plainly; a small one groups them and batches each group.
    for batch in (surface.RAY_FACE_BATCH, 500):
        with mock.patch.object(surface, "RAY_FACE_BATCH", batch):
            faces, distances = ray_hits(corners, origins, directions, reaches)
        np.testing.assert_array_equal(faces, expected_faces)
        np.testing.assert_array_equal(distances, expected_distances)
    assert (faces >= 0).any()


def test_a_slot_is_open_along_its_line_and_shut_beside_it() -> None:
    """A box with a slot cut in its top: rays down the slot's middle meet its walls first; rays
    beside it meet the top; a slot under a skin of the top is shut all along."""
    block = manifold3d.Manifold.cube([4.0, 4.0, 1.0], center=True)
    slot = manifold3d.Manifold.cube([3.0, 0.02, 0.5], center=True).translate([0.0, 0.0, 0.4])
    buried = manifold3d.Manifold.cube([3.0, 0.02, 0.3], center=True).translate([0.0, 1.0, 0.2])
    cut = block - slot - buried
    mesh = cut.to_mesh()
    vertices, faces = (np.asarray(mesh.vert_properties)[:, :3].astype(np.float64), np.asarray(mesh.tri_verts).astype(np.int64))
    normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    centres = vertices[faces].mean(axis=1)
    # Crack walls: every face that is not on the box's own outside.
    crack = ~(
        (np.abs(normals).max(axis=1) > 0.999)
        & (np.abs(centres).max(axis=1) >= 0.5 - 1e-9)
        & ((np.abs(centres[:, 2]) > 0.5 - 1e-9) | (np.abs(centres[:, :2]).max(axis=1) > 2.0 - 1e-9))
    )
    along = np.linspace(-1.4, 1.4, 29)
    up = np.tile([0, 0, 1.0], (29, 1))
    line = np.column_stack([along, np.zeros(29), np.full(29, 0.5)])
    assert opened_fraction(vertices, faces, crack, line, up, 0.01, 1.0).all()
    assert not opened_fraction(vertices, faces, crack, line + [0, 0.2, 0], up, 0.01, 1.0).any()
    assert not opened_fraction(vertices, faces, crack, line + [0, 1.0, 0], up, 0.01, 1.0).any()


@pytest.mark.parametrize("under", [False, True])
def test_a_slot_under_an_overhang_is_measured_from_the_air_between(under: bool) -> None:
    """The slotted box of the test above, with a plate hanging 0.004 over its top (another part
    of the object, like an ear over a head): a ray from 0.01 above the slot would start inside
    the plate and meet its underside. Started from :func:`free_heights`, halfway up the gap, the
    open slot is open and the buried one and the top beside them still shut; a point 0.001 under
    the top counts from where it leaves the block. Without the plate every height is 0.01."""
    block = manifold3d.Manifold.cube([4.0, 4.0, 1.0], center=True)
    slot = manifold3d.Manifold.cube([3.0, 0.02, 0.352], center=True).translate([0.0, 0.0, 0.326])  # up into the gap
    buried = manifold3d.Manifold.cube([3.0, 0.02, 0.3], center=True).translate([0.0, 1.0, 0.2])
    plate = manifold3d.Manifold.cube([4.0, 4.0, 0.05]).translate([-2.0, -2.0, 0.504])
    whole = (block + plate) if under else block
    carved = whole - slot - buried

    def arrays(solid: manifold3d.Manifold) -> tuple[np.ndarray, np.ndarray]:
        mesh = solid.to_mesh()
        return np.asarray(mesh.vert_properties)[:, :3].astype(np.float64), np.asarray(mesh.tri_verts).astype(np.int64)

    vertices, faces = arrays(carved)
    normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    centres = vertices[faces].mean(axis=1)
    # Crack walls: every face that is not on the box's or the plate's outside.
    crack = ~(
        (np.abs(normals).max(axis=1) > 0.999)
        & (np.abs(centres).max(axis=1) >= 0.5 - 1e-9)
        & ((np.abs(centres[:, 2]) > 0.5 - 1e-9) | (np.abs(centres[:, :2]).max(axis=1) > 2.0 - 1e-9))
    )
    original = arrays(whole)
    corners = original[0][original[1]]
    along = np.linspace(-1.4, 1.4, 29)
    up = np.tile([0, 0, 1.0], (29, 1))
    line = np.column_stack([along, np.zeros(29), np.full(29, 0.5)])
    heights, depths = free_heights(corners, line, up, 0.01)
    assert np.allclose(heights, 0.002 if under else 0.01) and np.all(depths == 0)
    heights, depths = free_heights(corners, line + [0, 0.5, -0.001], up, 0.01)
    assert np.allclose(heights, 0.003 if under else 0.01) and np.allclose(depths, 0.001)
    assert opened_fraction(vertices, faces, crack, line, up, heights, 1.0).all()
    for beside in ([0, 0.2, 0], [0, 1.0, 0]):
        beside_heights, beside_depths = free_heights(corners, line + beside, up, 0.01)
        assert not opened_fraction(vertices, faces, crack, line + beside, up, beside_heights, 1.0, beside_depths).any()
    # Started inside the plate, the open slot looks shut: what the fixed height measured.
    assert opened_fraction(vertices, faces, crack, line, up, 0.01, 1.0).all() != under


def test_a_cut_through_a_thin_part_is_open() -> None:
    """A plate 0.05 thick over a floor (another part of the object), one slot cut through the
    plate and one buried in it. Down the through slot a ray meets the floor, not a crack wall;
    it reached the slot's path 0.01 under the plate's top before meeting anything, so the slot is
    open there. The buried slot stays shut, and without the depths the through slot looks shut."""
    plate = manifold3d.Manifold.cube([4.0, 4.0, 0.05]).translate([-2.0, -2.0, 0.0])
    floor = manifold3d.Manifold.cube([4.0, 4.0, 0.1]).translate([-2.0, -2.0, -0.5])
    through = manifold3d.Manifold.cube([3.0, 0.02, 0.2], center=True).translate([0.0, 0.0, 0.025])
    buried = manifold3d.Manifold.cube([3.0, 0.02, 0.02], center=True).translate([0.0, 1.0, 0.02])
    whole = plate + floor

    def arrays(solid: manifold3d.Manifold) -> tuple[np.ndarray, np.ndarray]:
        mesh = solid.to_mesh()
        return np.asarray(mesh.vert_properties)[:, :3].astype(np.float64), np.asarray(mesh.tri_verts).astype(np.int64)

    vertices, faces = arrays(whole - through - buried)
    centres = vertices[faces].mean(axis=1)
    # Crack walls: the faces on the slots' boxes.
    crack = np.zeros(len(faces), dtype=bool)
    for low, high in (([-1.5, -0.01, -0.075], [1.5, 0.01, 0.125]), ([-1.5, 0.99, 0.01], [1.5, 1.01, 0.03])):
        crack |= np.all((centres >= np.array(low) - 1e-6) & (centres <= np.array(high) + 1e-6), axis=1)
    original = arrays(whole)
    corners = original[0][original[1]]
    up = np.tile([0, 0, 1.0], (29, 1))
    along = np.linspace(-1.4, 1.4, 29)
    for y, z, expected in ((0.0, 0.04, True), (1.0, 0.02, False)):
        path = np.column_stack([along, np.full(29, y), np.full(29, z)])
        heights, depths = free_heights(corners, path, up, 0.05)
        assert np.allclose(depths, 0.05 - z)
        assert np.all(opened_fraction(vertices, faces, crack, path, up, heights, 1.0, depths) == expected)
        assert not opened_fraction(vertices, faces, crack, path, up, heights, 1.0).any()
