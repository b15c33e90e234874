"""Profile curves (paper, Section 2.2): splines, radius, scaling, interpolation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.crack.profile import ProfileCurve, interpolate, matched_samples, polygon_is_simple, resample_polyline
from pipeline.crack.synthesis import MATERIAL_STYLES, NAMED_PROFILES
from pipeline.errors import ProfileError

RECTANGLE = ProfileCurve(np.array([[-1.0, -0.5], [1.0, -0.5], [1.0, 4.0], [-1.0, 4.0]]), closed=True, corners=(0, 1, 2, 3))
V = ProfileCurve(np.array([[-1.0, 0.0], [0.0, 2.0], [1.0, 0.0]]))


@pytest.mark.parametrize("curve", [V, RECTANGLE, NAMED_PROFILES["undercut"], MATERIAL_STYLES["wood"].profile])
def test_spline_interpolates_every_control_point(curve: ProfileCurve) -> None:
    dense = curve.polyline(samples_per_segment=8)
    for point in curve.points:
        assert np.min(np.linalg.norm(dense - point, axis=1)) < 1e-12


def test_corners_keep_a_rectangle_rectangular() -> None:
    dense = RECTANGLE.polyline()
    assert dense[:, 0].min() == pytest.approx(-1.0) and dense[:, 0].max() == pytest.approx(1.0)
    assert dense[:, 1].min() == pytest.approx(-0.5) and dense[:, 1].max() == pytest.approx(4.0)
    assert RECTANGLE.width == pytest.approx(2.0)
    assert RECTANGLE.signed_area() == pytest.approx(2.0 * 4.5)


def test_without_corners_the_spline_rounds_the_rectangle() -> None:
    rounded = ProfileCurve(RECTANGLE.points, closed=True)
    assert rounded.width > RECTANGLE.width


def test_radius_encloses_the_profile_around_the_skeleton_vertex() -> None:
    assert V.radius == pytest.approx(2.0)
    assert RECTANGLE.radius == pytest.approx(np.hypot(1.0, 4.0))
    assert np.all(np.linalg.norm(V.resample(200), axis=1) <= V.radius + 1e-12)


@pytest.mark.parametrize("factor", [0.25, 1.0, 3.0])
def test_scaling_scales_points_and_radius(factor: float) -> None:
    scaled = V.scaled(factor)
    np.testing.assert_allclose(scaled.points, V.points * factor)
    assert scaled.radius == pytest.approx(V.radius * factor)
    assert scaled.closed == V.closed


def test_scaling_to_zero_gives_the_single_point_profile() -> None:
    point = V.scaled(0.0)
    assert point.is_point and point == ProfileCurve.point()
    assert point.radius == 0.0
    np.testing.assert_array_equal(point.resample(5), np.zeros((5, 2)))


def test_mirrored_flips_across_the_crack() -> None:
    np.testing.assert_array_equal(NAMED_PROFILES["undercut"].mirrored().points[:, 0], -NAMED_PROFILES["undercut"].points[:, 0])


def test_resample_is_even_by_arc_length() -> None:
    samples = V.resample(50)
    steps = np.linalg.norm(np.diff(samples, axis=0), axis=1)
    assert steps.std() / steps.mean() < 0.02
    np.testing.assert_allclose(samples[0], V.points[0])
    np.testing.assert_allclose(samples[-1], V.points[-1])


@pytest.mark.parametrize("start,end", [(V, V.scaled(0.3)), (RECTANGLE, RECTANGLE.scaled(0.5)), (V, ProfileCurve.point())])
def test_interpolation_end_points_are_the_profiles(start: ProfileCurve, end: ProfileCurve) -> None:
    a, b = matched_samples(start, end, 40)
    np.testing.assert_allclose(interpolate(start, end, 0.0, 40), a)
    np.testing.assert_allclose(interpolate(start, end, 1.0, 40), b)
    np.testing.assert_allclose(a, start.resample(40))
    # The end samples are the end profile's own points, whatever shift aligned them.
    for point in b:
        assert np.min(np.linalg.norm(end.resample(40) - point, axis=1)) < 1e-12


def test_interpolating_to_a_point_shrinks_towards_it() -> None:
    halfway = interpolate(V, ProfileCurve.point(), 0.5, 30)
    np.testing.assert_allclose(halfway, 0.5 * V.resample(30))


def _atlas_profile_pairs() -> list[tuple[ProfileCurve, ProfileCurve]]:
    shapes = list(NAMED_PROFILES.values())
    shapes += [s.scaled(0.4) for s in shapes] + [s.mirrored() for s in shapes]
    return [(a, b) for a, b in itertools.product(shapes, repeat=2) if a.closed == b.closed]


PAIRS = _atlas_profile_pairs()


@settings(max_examples=300, deadline=None)
@given(pair=st.sampled_from(PAIRS), s=st.floats(0.0, 1.0))
def test_interpolants_of_atlas_profiles_never_self_intersect(pair: tuple[ProfileCurve, ProfileCurve], s: float) -> None:
    start, end = pair
    section = interpolate(start, end, s, 48)
    assert polygon_is_simple(section, closed=start.closed)


def test_polygon_is_simple_detects_a_bow_tie() -> None:
    bow_tie = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    assert not polygon_is_simple(bow_tie, closed=True)
    assert polygon_is_simple(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]), closed=True)


@settings(max_examples=40, deadline=None)
@given(width=st.floats(1e-6, 1.0), height=st.floats(1e-3, 10.0), count=st.integers(4, 64))
def test_resampling_keeps_every_corner_of_a_thin_rectangle(width: float, height: float, count: int) -> None:
    # Evenly spaced samples miss a thin rectangle's short sides: its ring then ends in 1-degree
    # slivers that a twisting sweep folds over. Corners are samples, so the ends stay square.
    rectangle = ProfileCurve(
        np.array([[-width, -0.1 * height], [width, -0.1 * height], [width, height], [-width, height]]),
        closed=True,
        corners=(0, 1, 2, 3),
    )
    samples = rectangle.resample(count)
    for corner in rectangle.points:
        assert np.min(np.linalg.norm(samples - corner, axis=1)) <= 1e-12 * height
    assert polygon_is_simple(samples, closed=True)
    steps = np.linalg.norm(samples - np.roll(samples, 1, axis=0), axis=1)
    assert steps.min() > 0.0


def test_resampling_with_kept_vertices_spreads_the_rest_evenly() -> None:
    polyline = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    samples = resample_polyline(polyline, 5, closed=False, keep=(1,))
    np.testing.assert_allclose(samples, [[0, 0], [1, 0], [1, 1], [1, 2], [1, 3]])
    # More stretches than steps: the kept vertices are given up for even spacing.
    np.testing.assert_allclose(resample_polyline(polyline, 2, closed=False, keep=(1,)), [[0, 0], [1, 3]])
    # Without kept vertices the samples are the even ones, bit for bit.
    np.testing.assert_array_equal(
        resample_polyline(polyline, 7, closed=True, keep=()), resample_polyline(polyline, 7, closed=True)
    )


def test_resample_polyline_of_a_point_repeats_it() -> None:
    np.testing.assert_array_equal(resample_polyline(np.array([[1.0, 2.0], [1.0, 2.0]]), 3, closed=False), [[1.0, 2.0]] * 3)


@pytest.mark.parametrize(
    "points,closed,corners,message",
    [
        ([], False, (), "needs at least 2 points"),
        ([[0.0, 0.0, 1.0]], False, (), "list of [u, v] pairs"),
        ([[0.0, 0.0], [1.0, np.nan]], False, (), "finite"),
        ([[0.0, 0.0], [1.0, 1.0]], True, (), "closed profile needs at least 3 points"),
        ([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]], False, (), "are equal"),
        ([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]], True, (0, 1, 2, 3), "crosses itself"),
        ([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]], False, (5,), "corners: index 5"),
    ],
)
def test_invalid_profiles_are_rejected(points: list, closed: bool, corners: tuple, message: str) -> None:
    with pytest.raises(ProfileError, match=message.replace("[", r"\[").replace("]", r"\]")):
        ProfileCurve(np.array(points, dtype=float).reshape(-1, len(points[0]) if points else 2), closed, corners)


@pytest.mark.parametrize("factor", [-1.0, float("inf")])
def test_bad_scale_factors_are_rejected(factor: float) -> None:
    with pytest.raises(ProfileError, match="scale factor"):
        V.scaled(factor)


def test_bad_interpolation_arguments_are_rejected() -> None:
    with pytest.raises(ProfileError, match=r"\[0, 1\]"):
        interpolate(V, V, 1.5)
    with pytest.raises(ProfileError, match="open profile with a closed one"):
        interpolate(V, RECTANGLE, 0.5)
    with pytest.raises(ProfileError, match="count >= 2"):
        V.resample(1)


def test_profiles_are_immutable_and_comparable() -> None:
    with pytest.raises(ValueError):
        V.points[0, 0] = 5.0
    assert V == ProfileCurve(V.points.copy())
    assert V != V.scaled(2.0)
    assert hash(V) == hash(ProfileCurve(V.points.copy()))
    assert "ProfileCurve" in repr(V)


def exactly_simple(points: list[tuple[int, int]], closed: bool) -> bool:
    """An independent check in integers: no two non-adjacent edges meet (cross or touch), and no
    two adjacent ones run back along each other."""

    def orient(p, q, r) -> int:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    def on(p, q, r) -> bool:
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(p[1], q[1])

    def meet(a, b, c, d) -> bool:
        o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
        if o1 * o2 < 0 and o3 * o4 < 0:
            return True
        return (o1 == 0 and on(a, b, c)) or (o2 == 0 and on(a, b, d)) or (o3 == 0 and on(c, d, a)) or (o4 == 0 and on(c, d, b))

    edges = list(zip(points, points[1:] + points[:1])) if closed else list(zip(points, points[1:]))
    m = len(edges)
    for i in range(m):
        for j in range(i + 1, m):
            adjacent = j == i + 1 or (closed and i == 0 and j == m - 1)
            (a, b), (c, d) = edges[i], edges[j]
            if not adjacent and meet(a, b, c, d):
                return False
            if adjacent:
                first, second = (edges[i], edges[j]) if j == i + 1 else (edges[j], edges[i])
                u = (first[1][0] - first[0][0], first[1][1] - first[0][1])
                v = (second[1][0] - second[0][0], second[1][1] - second[0][1])
                if u[0] * v[1] - u[1] * v[0] == 0 and u[0] * v[0] + u[1] * v[1] < 0:
                    return False
    return True


@settings(max_examples=80, deadline=None)
@given(points=st.lists(st.tuples(st.integers(-3, 3), st.integers(-3, 3)), min_size=3, max_size=7), closed=st.booleans())
def test_an_all_corner_profile_is_checked_as_its_control_polygon(points: list, closed: bool) -> None:
    """With every point a corner the spline is its control polygon (issue 36: a leaned glass blade
    is checked that way); on an integer grid the check agrees with an exact one."""
    from pipeline.crack.profile import _shape_is_simple

    steps = np.diff(np.array(points + points[:1] if closed else points), axis=0)
    if np.any(np.all(steps == 0, axis=1)):
        return  # a repeated point: refused before the check
    unit = np.array(points, dtype=np.float64)
    assert _shape_is_simple(unit.tobytes(), closed, tuple(range(len(points)))) == exactly_simple(points, closed)


def _kept_targets_by_numpy(cum: np.ndarray, count: int, closed: bool, keep: tuple[int, ...]) -> np.ndarray | None:
    """The kept-vertex resampling's arc-length targets as first written, in numpy: the oracle."""
    last = len(cum) - 1
    marks = sorted({0, last} | {int(k) for k in keep if 0 <= int(k) <= last})
    stops = cum[marks]
    lengths = np.diff(stops)
    steps = count if closed else count - 1
    real = lengths > 0
    if int(real.sum()) > steps:
        return None
    shares = real.astype(np.int64)
    for _ in range(steps - int(shares.sum())):
        shares[int(np.argmax(np.where(real, lengths / np.maximum(shares, 1), -1.0)))] += 1
    targets = [stops[j] + lengths[j] * np.arange(shares[j]) / shares[j] for j in range(len(lengths)) if shares[j]]
    if not closed:
        targets.append(stops[-1:])
    return np.concatenate(targets)


@given(
    segments=st.lists(st.one_of(st.just(0.0), st.floats(1e-7, 50.0)), min_size=1, max_size=12),
    count=st.integers(2, 40),
    closed=st.booleans(),
    keep_seed=st.integers(0, 2**32 - 1),
)
@settings(max_examples=300, deadline=None)
def test_kept_targets_are_the_numpy_ones_to_the_bit(segments: list[float], count: int, closed: bool, keep_seed: int) -> None:
    """The greedy share of steps between kept vertices, in plain Python (4 times faster per
    resample: issue 36's leaned blades resample every node), gives the same bytes as numpy did."""
    from pipeline.crack.profile import _kept_targets

    cum = np.concatenate([[0.0], np.cumsum(segments)])
    rng = np.random.default_rng(keep_seed)
    keep = tuple(int(k) for k in rng.choice(len(cum), size=int(rng.integers(0, len(cum) + 1)), replace=False))
    ours, oracle = _kept_targets(cum, count, closed, keep), _kept_targets_by_numpy(cum, count, closed, keep)
    assert (ours is None) == (oracle is None)
    if oracle is not None:
        assert ours.dtype == oracle.dtype and ours.tobytes() == oracle.tobytes()
