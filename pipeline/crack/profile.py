"""Crack profile curves: the cross sections of a crack (paper, Section 2.2).

A profile lives in the cross-section plane of a skeleton vertex. Coordinates are ``(u, v)``:
``u`` runs across the crack (positive to the left of the direction of travel, along ``t_k``)
and ``v`` runs into the surface (positive inward, along ``-n_k``); the skeleton vertex is the
origin. Units are those of the pattern (relative to the template's scale).

A profile is a piecewise cubic spline through its control points: a centripetal Catmull-Rom
spline, which interpolates every control point and has neither cusps nor self-intersections
inside a segment. Control points listed in ``corners`` get a zero tangent, which makes a sharp
corner (the glass templates' very thin rectangles need four). An *open* profile is a curve whose
ends lie on (or above) the surface line ``v = 0``; a *closed* one is a loop. A profile with a
single point is the degenerate profile that leaves of animated patterns carry (paper, Section 4.2).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pipeline.errors import ProfileError

#: Samples per spline segment used to evaluate a profile densely before arc-length resampling.
DENSE_SAMPLES_PER_SEGMENT = 24


@dataclass(frozen=True, eq=False)
class ProfileCurve:
    """One cross section: a cubic spline through ``points``.

    Attributes:
        points: ``(n, 2)`` float64 control points ``(u, v)``, read-only.
        closed: whether the spline is a loop.
    """

    points: np.ndarray
    closed: bool = False
    corners: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        corners = tuple(sorted({int(c) for c in self.corners}))
        object.__setattr__(self, "corners", corners)
        points = np.array(self.points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2:
            raise ProfileError(f"points must be a list of [u, v] pairs, got shape {points.shape}")
        if len(points) == 0:
            raise ProfileError("needs at least 2 points (or exactly 1 for a single-point profile)")
        if not np.all(np.isfinite(points)):
            raise ProfileError("points must be finite numbers (found NaN or infinity)")
        if len(points) > 1:
            if self.closed and len(points) < 3:
                raise ProfileError(f"a closed profile needs at least 3 points, got {len(points)}")
            steps = np.diff(points if not self.closed else np.vstack([points, points[:1]]), axis=0)
            repeated = np.flatnonzero(np.all(steps == 0.0, axis=1))
            if len(repeated):
                raise ProfileError(f"points[{repeated[0]}] and the point after it are equal; remove the duplicate")
        outside = [c for c in corners if not 0 <= c < len(points)]
        if outside:
            raise ProfileError(f"corners: index {outside[0]} is not a point index (0..{len(points) - 1})")
        points.setflags(write=False)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "closed", bool(self.closed))
        if len(points) > 2 and not _shape_is_simple((points / np.max(np.abs(points))).tobytes(), self.closed, corners):
            raise ProfileError("the spline through these points crosses itself; reorder or move points")

    @classmethod
    def _trusted(cls, points: np.ndarray, closed: bool, corners: tuple[int, ...] = ()) -> ProfileCurve:
        """A profile from points known to be valid (a scaled or mirrored valid profile):
        skips the self-intersection check, which dominates the cost of large patterns."""
        curve = object.__new__(cls)
        points = np.array(points, dtype=np.float64)
        points.setflags(write=False)
        object.__setattr__(curve, "points", points)
        object.__setattr__(curve, "closed", bool(closed))
        object.__setattr__(curve, "corners", tuple(corners))
        return curve

    @classmethod
    def point(cls, u: float = 0.0, v: float = 0.0) -> ProfileCurve:
        """The single-point profile at ``(u, v)`` (leaves of animated patterns)."""
        return cls(np.array([[u, v]]), closed=False)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ProfileCurve):
            return NotImplemented
        return self.closed == other.closed and self.corners == other.corners and np.array_equal(self.points, other.points)

    def __hash__(self) -> int:
        return hash((self.closed, self.corners, self.points.tobytes()))

    def __repr__(self) -> str:
        return f"ProfileCurve(points={self.points.tolist()!r}, closed={self.closed}, corners={self.corners})"

    @property
    def is_point(self) -> bool:
        """True for the single-point profile."""
        return len(self.points) == 1

    @cached_property
    def radius(self) -> float:
        """Radius of the circle centred on the skeleton vertex (the origin) that encloses the
        profile; Section 3.4 merges and splits skeleton vertices with it."""
        return float(np.max(np.linalg.norm(self.polyline(), axis=1)))

    @cached_property
    def width(self) -> float:
        """Extent across the crack (``u``), in pattern units."""
        curve = self.polyline()
        return float(np.ptp(curve[:, 0]))

    @cached_property
    def depth(self) -> float:
        """Deepest point below the surface (largest ``v``), in pattern units."""
        return float(np.max(self.polyline()[:, 1]))

    def scaled(self, factor: float) -> ProfileCurve:
        """This profile scaled about the skeleton vertex; ``factor == 0`` gives the single point."""
        if not np.isfinite(factor) or factor < 0:
            raise ProfileError(f"scale factor must be finite and >= 0, got {factor}")
        if factor == 0.0 or self.is_point:
            return ProfileCurve.point()
        return ProfileCurve._trusted(self.points * factor, self.closed, self.corners)

    def leaned(self, angle: float) -> ProfileCurve:
        """This profile tilted by ``angle`` (radians) about the skeleton vertex, the crack's plane
        leaning towards ``+u`` as it goes down (paper, Section 3.2: sections live in local frames).

        A shear ``u -> u + v tan(angle)`` rather than a rotation: every point keeps its depth, so
        an open profile's ends stay on the surface (``v = 0``) and a section keeps its depth; for
        a glass or ice blade (far deeper than wide) it is the rotation of its plane. Shearing the
        control points shears the spline (Catmull-Rom is affine invariant), so a valid profile
        stays valid.
        """
        if not np.isfinite(angle) or abs(angle) >= 0.5 * np.pi:
            raise ProfileError(f"lean angle must be finite and within (-90, 90) degrees, got {np.degrees(angle)}")
        if angle == 0.0 or self.is_point:
            return self
        shear = np.array([[1.0, 0.0], [np.tan(angle), 1.0]])  # (u, v) @ shear = (u + v tan, v)
        return ProfileCurve._trusted(self.points @ shear, self.closed, self.corners)

    def mirrored(self) -> ProfileCurve:
        """The profile seen when travelling the other way along the crack (``u -> -u``)."""
        return ProfileCurve._trusted(self.points * np.array([-1.0, 1.0]), self.closed, self.corners)

    def polyline(self, samples_per_segment: int = DENSE_SAMPLES_PER_SEGMENT) -> np.ndarray:
        """The spline evaluated densely: ``(m, 2)`` points from the first control point on.

        A closed profile does not repeat its first point at the end.
        """
        return catmull_rom(self.points, self.closed, samples_per_segment, self.corners)

    def resample(self, count: int) -> np.ndarray:
        """``count`` points spaced evenly by arc length along the spline between its corners,
        which are samples themselves (when ``count`` allows): ``(count, 2)``.

        Starts at the first control point; an open profile ends at its last one, a closed one
        stops one step short of its start.
        """
        if count < 2:
            raise ProfileError(f"resample needs count >= 2, got {count}")
        # Memoized per curve, and per shape: arc-length resampling commutes with scaling, so the
        # tapered copies of one profile in a large template share one evaluation.
        cache = self.__dict__.setdefault("_resampled", {})
        if count not in cache:
            if self.is_point:
                samples = np.repeat(self.points, count, axis=0)
            else:
                key, size = self._shape_key()
                samples = _unit_resample(key, self.closed, self.corners, count) * size
            samples.setflags(write=False)
            cache[count] = samples
        return cache[count]

    def _shape_key(self) -> tuple[bytes, float]:
        """Control points scaled to unit size (as bytes) and the size they were divided by."""
        size = float(np.max(np.abs(self.points)))
        return (self.points / size).tobytes(), size

    def signed_area(self) -> float:
        """Signed area of the closed profile (counter-clockwise positive); 0 for open ones."""
        if not self.closed or self.is_point:
            return 0.0
        key, size = self._shape_key()
        return _unit_area(key, self.corners) * size * size


@functools.lru_cache(maxsize=4096)
def _shape_is_simple(normalized_points: bytes, closed: bool, corners: tuple[int, ...]) -> bool:
    """Memoized simplicity check of a spline given by its control points scaled to unit size:
    the tapered copies of one profile in a large pattern share the answer (a positive scale
    keeps a curve simple)."""
    points = np.frombuffer(normalized_points, dtype=np.float64).reshape(-1, 2)
    if len(corners) == len(points):
        # Every point a corner: each spline segment is the straight chord (zero end tangents), so
        # the curve is its control polygon (a glass blade; leaned, every node's is another shape,
        # and the dense check cost 1 ms each, 8 s over the pan glass's 6,670 nodes).
        return polygon_is_simple(points, closed=closed) and not _folds_back(points, closed)
    return polygon_is_simple(catmull_rom(points, closed, DENSE_SAMPLES_PER_SEGMENT, corners), closed=closed)


def _folds_back(points: np.ndarray, closed: bool) -> bool:
    """Whether two consecutive edges of the polyline ``(m, 2)`` run back along each other (collinear,
    opposite): they overlap, which :func:`polygon_is_simple` does not see between adjacent edges."""
    edges = np.diff(np.vstack([points, points[:1]]) if closed else points, axis=0)
    first, second = edges, np.roll(edges, -1, axis=0)
    if not closed:
        first, second = edges[:-1], edges[1:]
    cross = first[:, 0] * second[:, 1] - first[:, 1] * second[:, 0]
    dot = np.einsum("ij,ij->i", first, second)
    scale = np.linalg.norm(first, axis=1) * np.linalg.norm(second, axis=1)
    return bool(np.any((np.abs(cross) <= 64.0 * np.finfo(np.float64).eps * scale) & (dot < 0)))


@functools.lru_cache(maxsize=4096)
def _unit_resample(normalized_points: bytes, closed: bool, corners: tuple[int, ...], count: int) -> np.ndarray:
    points = np.frombuffer(normalized_points, dtype=np.float64).reshape(-1, 2)
    # Corners are samples: resampled evenly round a thin rectangle, the samples miss its short
    # sides and each end of the ring becomes a 1-degree sliver that any twist of the sweep folds
    # over (glass blades on the eight: the wall and end strips crossed).
    if len(corners) == len(points):
        # Every point a corner: the curve is its control polygon (see _shape_is_simple). A leaned
        # blade is another shape at every node, so this is done per node: 6,670 dense evaluations
        # cost the pan glass's sweep 2 s.
        samples = resample_polyline(points, count, closed, tuple(range(len(points))))
        samples.setflags(write=False)
        return samples
    keep = tuple(int(c) * DENSE_SAMPLES_PER_SEGMENT for c in corners)
    samples = resample_polyline(catmull_rom(points, closed, DENSE_SAMPLES_PER_SEGMENT, corners), count, closed, keep)
    samples.setflags(write=False)
    return samples


@functools.lru_cache(maxsize=4096)
def _unit_area(normalized_points: bytes, corners: tuple[int, ...]) -> float:
    points = np.frombuffer(normalized_points, dtype=np.float64).reshape(-1, 2)
    if len(corners) == len(points):
        return float(polygon_area(points))  # its control polygon
    return polygon_area(catmull_rom(points, True, DENSE_SAMPLES_PER_SEGMENT, corners))


def polygon_area(ring: np.ndarray) -> np.ndarray | float:
    """Signed area (counter-clockwise positive) of closed polygons ``(..., p, 2)``."""
    x, y = ring[..., 0], ring[..., 1]
    inner = np.sum(x[..., :-1] * y[..., 1:] - x[..., 1:] * y[..., :-1], axis=-1)
    return 0.5 * (inner + x[..., -1] * y[..., 0] - x[..., 0] * y[..., -1])


def catmull_rom(points: np.ndarray, closed: bool, samples_per_segment: int, corners: tuple[int, ...] = ()) -> np.ndarray:
    """Centripetal Catmull-Rom spline through ``points``.

    Args:
        points: ``(n, 2)`` control points.
        closed: whether the curve wraps from the last point back to the first.
        samples_per_segment: evaluation points per segment (the segment's end excluded).
        corners: indices of sharp control points: their tangent is zero, so the curve has a
            corner there and a segment between two corners is straight (a rectangle stays a
            rectangle instead of bulging into an ellipse).

    Returns:
        ``(m, 2)`` points; ``m = n * samples`` for closed curves, ``(n - 1) * samples + 1``
        for open ones. One or two points come back unchanged (a point, a line).
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n < 3 and not closed:
        if n == 1:
            return points.copy()
        s = np.linspace(0.0, 1.0, samples_per_segment + 1)[:, None]
        return points[0] + s * (points[1] - points[0])
    if closed:
        ext = np.vstack([points[-1:], points, points[:2]])
    else:
        # Reflect the end points so that the first and last segments have neighbours.
        ext = np.vstack([2 * points[0] - points[1], points, 2 * points[-1] - points[-2]])
    p0, p1, p2, p3 = ext[:-3], ext[1:-2], ext[2:-1], ext[3:]
    # Centripetal knots: t_{i+1} - t_i = |p_{i+1} - p_i|^0.5.
    d01 = np.sqrt(np.linalg.norm(p1 - p0, axis=1))[:, None]
    d12 = np.sqrt(np.linalg.norm(p2 - p1, axis=1))[:, None]
    d23 = np.sqrt(np.linalg.norm(p3 - p2, axis=1))[:, None]
    d01 = np.where(d01 < 1e-300, d12, d01)
    d23 = np.where(d23 < 1e-300, d12, d23)
    # Hermite tangents of the centripetal Catmull-Rom segment (Barry-Goldman, rescaled to [0, 1]).
    m1 = d12 * ((p1 - p0) / d01 - (p2 - p0) / (d01 + d12) + (p2 - p1) / d12)
    m2 = d12 * ((p2 - p1) / d12 - (p3 - p1) / (d12 + d23) + (p3 - p2) / d23)
    if corners:
        sharp = np.zeros(n, dtype=bool)
        sharp[list(corners)] = True
        m1 = m1 * ~sharp[: len(m1), None]
        m2 = m2 * ~np.roll(sharp, -1)[: len(m2), None]
    s = np.linspace(0.0, 1.0, samples_per_segment, endpoint=False)[None, :, None]
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    curve = (h00 * p1[:, None] + h10 * m1[:, None] + h01 * p2[:, None] + h11 * m2[:, None]).reshape(-1, 2)
    if not closed:
        curve = np.vstack([curve, points[-1:]])
    return curve


def resample_polyline(polyline: np.ndarray, count: int, closed: bool, keep: tuple[int, ...] = ()) -> np.ndarray:
    """Points evenly spaced by arc length along a polyline, or along each stretch between the
    vertices in ``keep``, which are then samples themselves.

    Args:
        polyline: ``(m, 2)`` vertices.
        count: number of points wanted.
        closed: treat the polyline as a loop (the closing edge counts, the start is not repeated).
        keep: indices of vertices to sample exactly (a profile's corners). Each stretch between
            two of them (and the start, and an open polyline's end) gets at least one step, the
            rest go where the steps are longest; with fewer points than stretches, ``keep`` is
            ignored.

    Returns:
        ``(count, 2)`` points.
    """
    path = np.vstack([polyline, polyline[:1]]) if closed else polyline
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = cum[-1]
    if total == 0.0:
        return np.repeat(path[:1], count, axis=0)
    targets = _kept_targets(cum, count, closed, keep) if keep else None
    if targets is None:
        targets = np.linspace(0.0, total, count, endpoint=not closed)
    u = np.interp(targets, cum, path[:, 0])
    v = np.interp(targets, cum, path[:, 1])
    return np.column_stack([u, v])


def _kept_targets(cum: np.ndarray, count: int, closed: bool, keep: tuple[int, ...]) -> np.ndarray | None:
    """Arc-length positions ``(count,)`` for :func:`resample_polyline` with kept vertices, or None
    when there are more stretches than steps."""
    last = len(cum) - 1
    marks = sorted({0, last} | {int(k) for k in keep if 0 <= int(k) <= last})
    stops = cum[marks]
    steps = count if closed else count - 1
    # Greedy: each further step to the stretch whose steps are longest (ties: the first). In plain
    # Python over a handful of stretches: numpy's per-call overhead was 60 % of a resample, paid
    # once per node where every node's section is its own shape (a leaned glass blade).
    spans = [float(x) for x in np.diff(stops)]
    counts = [1 if x > 0 else 0 for x in spans]
    if sum(counts) > steps:
        return None
    for _ in range(steps - sum(counts)):
        best, best_step = 0, -2.0
        for j, (span, n) in enumerate(zip(spans, counts)):
            step = span / (n if n > 1 else 1) if span > 0 else -1.0
            if step > best_step:
                best, best_step = j, step
        counts[best] += 1
    starts = [float(x) for x in stops]
    targets = [start + span * k / n for start, span, n in zip(starts, spans, counts) for k in range(n)]
    if not closed:
        targets.append(starts[-1])
    return np.array(targets)


def polygon_is_simple(polygon: np.ndarray, closed: bool) -> bool:
    """Whether a polyline (or polygon) has no two non-adjacent edges that touch or cross.

    Args:
        polygon: ``(m, 2)`` vertices.
        closed: include the edge from the last vertex back to the first.
    """
    polygon = np.asarray(polygon, dtype=np.float64)
    a = polygon
    b = np.roll(polygon, -1, axis=0) if closed else polygon[1:]
    if not closed:
        a = polygon[:-1]
    if len(a) < 3:
        return True
    # Drop zero-length edges: they cannot cross anything that their neighbours do not.
    keep = np.any(a != b, axis=1)
    a, b = a[keep], b[keep]
    m = len(a)
    index = np.arange(m)  # consecutive kept edges share an end point
    if m < 3:
        return True

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    ai, bi = a[:, None, :], b[:, None, :]
    aj, bj = a[None, :, :], b[None, :, :]
    o1 = orient(ai, bi, aj)
    o2 = orient(ai, bi, bj)
    o3 = orient(aj, bj, ai)
    o4 = orient(aj, bj, bi)
    crossing = (o1 * o2 < 0) & (o3 * o4 < 0)  # proper crossings

    def on_segment(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        # r lies in the bounding box of segment pq (used where p, q, r are collinear).
        return (
            (np.minimum(p[..., 0], q[..., 0]) <= r[..., 0])
            & (r[..., 0] <= np.maximum(p[..., 0], q[..., 0]))
            & (np.minimum(p[..., 1], q[..., 1]) <= r[..., 1])
            & (r[..., 1] <= np.maximum(p[..., 1], q[..., 1]))
        )

    # Touching counts too: an end point of one edge lying exactly on a non-adjacent edge.
    crossing |= (o1 == 0) & on_segment(ai, bi, aj)
    crossing |= (o2 == 0) & on_segment(ai, bi, bj)
    crossing |= (o3 == 0) & on_segment(aj, bj, ai)
    crossing |= (o4 == 0) & on_segment(aj, bj, bi)
    i, j = np.meshgrid(index, index, indexing="ij")
    gap = np.abs(i - j)
    adjacent = gap <= 1
    if closed:
        adjacent |= gap == m - 1
    return not bool(np.any(crossing & ~adjacent & (i < j)))


def interpolate(start: ProfileCurve, end: ProfileCurve, s: float, count: int = 48) -> np.ndarray:
    """The cross section a fraction ``s`` of the way from ``start`` to ``end``.

    Both profiles are resampled to ``count`` points by arc length with consistent start points
    (closed ones are turned to the same orientation and the end loop is rotated to the start
    that best matches the start loop), then blended point by point. A single-point profile
    blends with anything, so cracks taper to a point at leaves.

    Args:
        start, end: the profiles at ``s = 0`` and ``s = 1``.
        s: in ``[0, 1]``.
        count: points in the result.

    Returns:
        ``(count, 2)`` cross-section polygon (closed when either profile is closed).
    """
    if not 0.0 <= s <= 1.0:
        raise ProfileError(f"interpolation parameter must lie in [0, 1], got {s}")
    a, b = matched_samples(start, end, count)
    return (1.0 - s) * a + s * b


def matched_samples(start: ProfileCurve, end: ProfileCurve, count: int) -> tuple[np.ndarray, np.ndarray]:
    """``start`` and ``end`` resampled to ``count`` corresponding points: two ``(count, 2)`` arrays."""
    if not start.is_point and not end.is_point and start.closed != end.closed:
        raise ProfileError("cannot interpolate an open profile with a closed one; make both open or both closed")
    a = start.resample(count)
    b = end.resample(count)
    closed = start.closed if not start.is_point else end.closed
    if not closed and not start.is_point and not end.is_point:
        # Both open curves must run the same way across the crack, or the blend folds over.
        if np.dot(a[-1] - a[0], b[-1] - b[0]) < 0:
            b = b[::-1]
    if closed and not start.is_point and not end.is_point:
        if np.sign(start.signed_area()) != np.sign(end.signed_area()):
            b = b[::-1]
        # The cyclic shift of b closest to a: the morph then neither twists nor folds.
        b = rolled(b, best_cyclic_shift(a, b))
    return a, b


def best_cyclic_shift(reference: np.ndarray, ring: np.ndarray) -> int:
    """The ``k`` for which ``np.roll(ring, -k, axis=0)`` is closest to ``reference`` (both ``(p, 2)``
    or ``(p, 3)``), in the sum of squared distances."""
    index = _cyclic_index(len(ring))
    return int(np.argmin(np.sum((ring[index] - reference[None]) ** 2, axis=(1, 2))))


def rolled(ring: np.ndarray, k: int) -> np.ndarray:
    """``np.roll(ring, -k, axis=0)`` for a ``(p, ...)`` ring, by a cached index (a large template
    rolls thousands of 16-point rings, where ``np.roll``'s own overhead was most of the cost)."""
    return ring[_cyclic_index(len(ring))[k % len(ring)]] if len(ring) else ring.copy()


@functools.lru_cache(maxsize=64)
def _cyclic_index(p: int) -> np.ndarray:
    """``(p, p)`` indices: row ``k`` is ``roll(arange(p), -k)``. Read-only (shared)."""
    index = (np.arange(p)[None, :] + np.arange(p)[:, None]) % p
    index.setflags(write=False)
    return index
