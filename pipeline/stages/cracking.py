"""One crack on one object, stage by stage: template -> skeleton -> carving volume -> cracked mesh.

:func:`prepare_crack` is the one way a crack given as a :class:`~pipeline.scene.model.CrackSpec`
(a scene's ``[[objects.cracks]]`` table, or ``crackle carve``/``grow``'s options) becomes a
:class:`GrowingCrack` on its object: template, seed, depth, timing and edits, anchor, carrier and
direction are resolved there and nowhere else, and each problem is raised under the field that
caused it. :func:`crack_mesh` is pure (arrays in, new arrays out); :func:`crack_object` adds the
file and atlas lookups the command line needs.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.crack.atlas import Atlas, crack_template
from pipeline.crack.template import CrackTemplate
from pipeline.errors import CrackleError, CrackSetupError, MeshError
from pipeline.geometry.carrier import carrier_surface, surface_gaps
from pipeline.geometry.carve import CarveError, CrackedMesh, carve, object_solid, subtract, weld_safe_result
from pipeline.geometry.cutter.solid import CarvingVolume
from pipeline.geometry.cutter.volume import carving_volume, joined_volume
from pipeline.geometry.impact import ImpactZone, crater_volume, impact_zone
from pipeline.geometry.mesh_files import load_mesh
from pipeline.geometry.object_frame import apply_transform
from pipeline.geometry.placement import off_surface_message, ray_miss_message, toward_message, world_normal
from pipeline.geometry.propagation import (
    TimedTemplate,
    TimingError,
    grown_chains,
    instance,
    instance_skeleton,
    node_growth,
    timed,
)
from pipeline.geometry.skeleton import (
    ANCHOR_TOLERANCE,
    Skeleton,
    SurfacePoint,
    anchor_at,
    anchor_by_ray,
    crack_span_problem,
    map_pattern,
)
from pipeline.geometry.solid_check import free_heights, opened_fraction
from pipeline.geometry.surface import SurfaceMesh, signed_volume
from pipeline.geometry.sweep.cache import SweepCache
from pipeline.geometry.sweep.chain import Chain
from pipeline.geometry.sweep.swept import swept_chains
from pipeline.scene.model import CrackSpec

#: Default crack size: object units per pattern unit, relative to the bounding-box diagonal.
DEFAULT_SCALE = 0.25
#: Share of folded skeleton segments (before resampling) above which the carrier is suggested:
#: smooth meshes fold at a few percent of segments (where crossings bunch up), rough ones far more.
FOLD_NOTICE_FRACTION = 0.05
#: Where the opened share's rays start above the surface and how far they go, as shares of the
#: object's size: close enough that no other part of the object lies between, far enough to
#: pass through a crack's depth.
OPENED_ABOVE, OPENED_REACH = 5e-3, 0.2


#: Where :meth:`CrackResult.opened_share` looks again for a thin blade's opening when the ray at
#: the middle of its section misses: these shares of the section's width to either side.
OPENED_ACROSS = (-0.5, 0.5, -1.0, 1.0)

#: Share of the object's volume above which a crack's removal is reported (a crack is thin).
REMOVED_NOTICE_FRACTION = 0.25
#: Deepest a crack may be, in sizes (bounding-box diagonals) of its object: deeper, it cuts through
#: the whole object (a scene's crack 100 times deeper than its object carved it away without a word).
MAX_DEPTH_SHARE = 0.5


@dataclass(frozen=True)
class CrackResult:
    """Everything a crack produced, with per-stage timings (seconds)."""

    mesh: SurfaceMesh
    skeleton: Skeleton
    volume: CarvingVolume
    cracked: CrackedMesh
    seconds: dict[str, float]
    notices: tuple[str, ...]

    def summary(self) -> dict[str, object]:
        """The ``crackle carve`` JSON line."""
        return {
            "triangles_in": int(len(self.mesh.faces)),
            "triangles_out": int(self.cracked.triangle_count),
            "volume_in": signed_volume(self.mesh.vertices, self.mesh.faces),
            "volume_out": self.cracked.volume,
            "watertight": self.cracked.is_watertight(),
            "skeleton_vertices": int(self.skeleton.vertex_count),
            # Chains whose tubes crossed themselves, carved as the union of their sweep's hulls.
            "chains_swept_as_hulls": int(self.volume.hulled),
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
        }

    def opened_share(self, spacing: float | None = None) -> float:
        """Share of the crack's length along which it breaks the object's surface (1 where the
        carving volume's lid clears the surface everywhere; less where the crack is buried).

        Measured on the output, independently of how the lid was built: a ray down from just
        above each point of every tube's surface trace (:meth:`Chain.surface_trace`, points at
        most ``spacing`` apart, default 1/2000 of the object's size) must meet a crack wall
        first, not the object's surface (:func:`opened_fraction`). It starts
        :data:`OPENED_ABOVE` of the object's size above, or lower where another part of the
        object hangs over the point (:func:`free_heights`); a ray that reaches a point under the
        surface before it meets a face went in through an opening. A ray that misses looks again
        half and one of the section's widths to either side (:data:`OPENED_ACROSS`): a thin
        blade's walls bow off the straight blend of its rings by a fraction of its width.
        """
        spacing = self.mesh.scale / 2000 if spacing is None else spacing
        traces = [chain.surface_trace(spacing) for chain in self.volume.chains]
        points = np.concatenate([np.zeros((0, 3))] + [t[0] for t in traces])
        normals = np.concatenate([np.zeros((0, 3))] + [t[1] for t in traces])
        spans = np.concatenate([np.zeros((0, 3))] + [t[2] for t in traces])
        if len(points) == 0:
            return 0.0
        cracked = self.cracked
        reach = OPENED_REACH * self.mesh.scale
        above, depths = free_heights(self.mesh.corners, points, normals, OPENED_ABOVE * self.mesh.scale, self.mesh.face_bounds)
        opened = opened_fraction(cracked.vertices, cracked.faces, cracked.crack, points, normals, above, reach, depths)
        for share in OPENED_ACROSS:
            missed = np.flatnonzero(~opened)
            if len(missed) == 0:
                break
            opened[missed] = opened_fraction(
                cracked.vertices,
                cracked.faces,
                cracked.crack,
                points[missed] + share * spans[missed],
                normals[missed],
                above[missed],
                reach,
                depths[missed],
            )
        return float(opened.mean())

    def volume_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """The carving volume exactly as it is subtracted: one closed mesh."""
        return self.volume.vertices, self.volume.faces

    def skeleton_mesh(self, width: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The skeleton as thin ribbons lying on the surface (a mesh file cannot hold lines)."""
        width = 2e-3 * self.mesh.scale if width is None else width
        vertices, faces, offset = [], [], 0
        for arc in self.skeleton.arcs:
            side = arc.binormals * (0.5 * width)
            lift = arc.normals * (0.1 * width)
            strip = np.stack([arc.points - side + lift, arc.points + side + lift], axis=1).reshape(-1, 3)
            k = np.arange(len(arc.points) - 1) * 2 + offset
            faces.append(np.concatenate([np.column_stack([k, k + 2, k + 1]), np.column_stack([k + 1, k + 2, k + 3])]))
            vertices.append(strip)
            offset += len(strip)
        return np.concatenate(vertices), np.concatenate(faces)


def resolve_anchor(mesh: SurfaceMesh, at: np.ndarray | None, ray: np.ndarray | None) -> SurfacePoint:
    """The anchor surface point of a request (a point within tolerance, or a ray's first hit)."""
    if (at is None) == (ray is None):
        raise MeshError("give exactly one anchor: a point on the surface (--at) or a ray (--ray)")
    if ray is not None:
        return anchor_by_ray(mesh, ray[:3], ray[3:])
    return anchor_at(mesh, at)


def crack_mesh(
    mesh: SurfaceMesh,
    template: CrackTemplate,
    anchor: SurfacePoint,
    toward: np.ndarray,
    scale: float,
    carrier: bool = False,
    resample: bool = True,
) -> CrackResult:
    """Map, sweep and carve one crack (pure: no files).

    Args:
        mesh: the closed, outward object.
        template: the crack template.
        anchor: the root's place on ``mesh``.
        toward: ``(3,)`` reference direction.
        scale: object units per pattern unit.
        carrier: map and sweep on a smooth carrier surface that embeds ``mesh``.
        resample: adaptive resampling (Section 3.4).
    """
    if not template.pattern.arcs:
        raise MeshError(f"template {template.key} has no arcs: there is nothing to carve")
    started = time.perf_counter()
    surface, start = mesh, anchor
    if carrier:
        surface = carrier_surface(mesh)
        start = anchor_at(surface, anchor.position(mesh), tolerance=np.inf)
    skeleton = map_pattern(surface, template.pattern, start, toward, scale)
    gaps = surface_gaps(surface, mesh, skeleton) if carrier else None
    mapped = time.perf_counter()
    volume = carving_volume(skeleton, template, scale, resample=resample, gaps=gaps, beneath=mesh)
    swept = time.perf_counter()
    solid = object_solid(mesh)
    result = subtract(solid, volume)
    subtracted = time.perf_counter()
    cracked = weld_safe_result(result, solid, mesh)
    finished = time.perf_counter()
    notices = crack_notices(mesh, skeleton, volume, cracked, carrier, resample)
    seconds = {
        "map": mapped - started,
        "sweep": swept - mapped,
        "boolean": subtracted - swept,
        "weld": finished - subtracted,
        "total": finished - started,
    }
    return CrackResult(mesh, skeleton, volume, cracked, seconds, tuple(notices))


def crack_notices(
    mesh: SurfaceMesh, skeleton: Skeleton, volume: CarvingVolume, cracked: CrackedMesh, carrier: bool, resample: bool
) -> list[str]:
    """What a user should hear about a carve (a rough surface, a crack that breaks the object).

    Raises:
        CarveError: the crack removes the whole object.
    """
    notices = []
    segments = sum(len(arc.points) - 1 for arc in skeleton.arcs)
    if not carrier and volume.raw_folds > FOLD_NOTICE_FRACTION * segments:
        notices.append(
            f"the mapped skeleton folds at {volume.raw_folds} of {segments} segments: the surface is rough at the "
            "crack's scale"
            + (
                "; resampling removed the folds, --carrier would give a smoother crack"
                if resample
                else "; resampling or --carrier would help"
            )
        )
    volume_in = signed_volume(mesh.vertices, mesh.faces)
    if cracked.triangle_count == 0 or cracked.volume <= 1e-9 * volume_in:
        raise CarveError("the crack removes the whole object: lower the scale (or the depth) so that something is left")
    removed = 1.0 - cracked.volume / volume_in
    if removed > REMOVED_NOTICE_FRACTION:
        notices.append(
            f"the crack removes {100 * removed:.1f} % of the object's volume: a crack this large breaks it "
            "apart rather than cracking it; a smaller scale or depth keeps it whole"
        )
    if any(arc.truncated for arc in skeleton.arcs):
        notices.append("the crack reached an open boundary and stops there")
    return notices


#: Default growth time τ of a cross section, seconds.
DEFAULT_GROWTH_TIME = 0.25


def default_timing(template: CrackTemplate, scale: float, speed: float | None, growth_time: float | None) -> TimedTemplate:
    """Timing from a speed in object units per second (default: the farthest node is reached
    after one second) and a growth time in seconds (default :data:`DEFAULT_GROWTH_TIME`)."""
    if speed is None:
        distances = template.pattern.distances_from(0)
        speed = float(np.max(distances[np.isfinite(distances)])) * scale or scale
    if not (np.isfinite(speed) and speed > 0):
        raise TimingError(f"--speed must be a number > 0 (object units per second), got {speed}")
    return timed(template, speed / scale, DEFAULT_GROWTH_TIME if growth_time is None else growth_time)


@dataclass(frozen=True)
class GrowthFrame:
    """One frame of a growing crack: the object at ``time`` (unchanged before the crack starts),
    the carving volume subtracted, and the vertices of the swept chains present then."""

    time: float
    cracked: CrackedMesh
    volume: CarvingVolume
    skeleton_vertices: int
    seconds: dict[str, float]


@dataclass(frozen=True)
class GrowingCrack:
    """A crack mapped and swept once, whole (the per-sequence work): each frame cuts and scales it.

    Attributes:
        surface: the surface it was mapped on (the object, or its carrier).
        skeleton: the whole pattern ``F`` mapped on ``surface``.
        chains: ``F`` swept, every decision taken on the full-grown sections.
        folds, raw_folds: as :class:`CarvingVolume` records them.
        scale: object units per pattern unit.
        impact: the crushed zone at the root node, full grown (None: none).
    """

    timing: TimedTemplate
    surface: SurfaceMesh
    skeleton: Skeleton
    chains: tuple[Chain, ...]
    folds: int
    raw_folds: int
    scale: float
    impact: ImpactZone | None = None

    def impact_at(self, t: float) -> ImpactZone | None:
        """The crushed zone at ``t``: opened as far as the root's cross section (None before the
        crack starts, or without one)."""
        if self.impact is None or t < self.timing.start[0]:
            return None
        return self.impact.grown(float(node_growth(self.timing, t)[0]))

    def cutters_at(self, t: float, cache: SweepCache | None = None) -> list[CarvingVolume]:
        """Everything carved at ``t``: the carving volume and the impact's crater, each a closed
        solid (the empty ones left out)."""
        return self.with_crater(self.volume_at(t, cache), t)

    def with_crater(self, volume: CarvingVolume, t: float) -> list[CarvingVolume]:
        """``volume`` (this crack's carving volume at ``t``, however it was joined) and the
        impact's crater then: what is carved (nothing while the volume has no face)."""
        if not len(volume.faces):
            return []  # the crack has not begun: nor has its crater (the root opens with its sections)
        zone = self.impact_at(t)
        crater = crater_volume(zone) if zone is not None else None
        return [volume] + ([crater] if crater is not None else [])

    def chains_at(self, t: float) -> list[Chain]:
        """The chains of the crack as grown at ``t`` seconds (none before it starts)."""
        return grown_chains(self.chains, self.timing, t)

    def volume_at(self, t: float, cache: SweepCache | None = None) -> CarvingVolume:
        """The carving volume at ``t``: contains every earlier time's (see :mod:`propagation`).

        With ``cache``, a time asked for again within its frame (see :meth:`SweepCache.next_frame`)
        gets the volume already joined (``crackle edit`` shows a change's volume, then carves with it)."""
        if cache is None:
            return joined_volume(self.chains_at(t), None, self.folds, self.raw_folds)
        key = ("volume at", float(t))
        volume = cache.get(key)
        if volume is None:
            volume = joined_volume(self.chains_at(t), cache, self.folds, self.raw_folds)
            cache.put(key, volume)
        return volume


def growing_crack(
    mesh: SurfaceMesh,
    timing: TimedTemplate,
    anchor: SurfacePoint,
    toward: np.ndarray,
    scale: float,
    carrier: bool = False,
    resample: bool = True,
) -> GrowingCrack:
    """Map the whole pattern once and sweep it (the per-sequence work of a growing crack).

    Args:
        mesh: the closed, outward object.
        timing: the timed template.
        anchor, toward, scale: as for :func:`crack_mesh`.
        carrier: map onto a smooth carrier surface.
        resample: adaptive resampling.
    """
    if not timing.template.pattern.arcs:
        raise MeshError(f"template {timing.template.key} has no arcs: there is nothing to grow")
    surface, start = mesh, anchor
    if carrier:
        surface = carrier_surface(mesh)
        start = anchor_at(surface, anchor.position(mesh), tolerance=np.inf)
    return swept_crack(mesh, surface, start, timing, toward, scale, resample)


def swept_crack(
    mesh: SurfaceMesh,
    surface: SurfaceMesh,
    start: SurfacePoint,
    timing: TimedTemplate,
    toward: np.ndarray,
    scale: float,
    resample: bool = True,
    impact: tuple[float, float] = (0.0, 0.0),
    seed: int = 0,
) -> GrowingCrack:
    """:func:`growing_crack` on a surface already chosen: ``mesh`` itself, or its carrier
    (``surface is not mesh``) with ``start`` on it; ``impact`` is ``(crushed, crater)`` radii in
    pattern units (see :class:`pipeline.scene.model.Impact`), ``seed`` the crater's."""
    skeleton = map_pattern(surface, timing.template.pattern, start, toward, scale)
    gaps = surface_gaps(surface, mesh, skeleton) if surface is not mesh else None
    chains, raw_folds, folds = swept_chains(skeleton, timing.template, scale, resample, gaps=gaps, beneath=mesh)
    zone = None
    if max(impact) > 0:
        # On the object itself (a carrier's root floats a little above it).
        face, weights, _ = mesh.closest_point(skeleton.nodes[0])
        depth = max(c.depth for c in timing.template.profiles[0].curves) * scale
        centre = weights @ mesh.corners[face]
        zone = impact_zone(mesh, centre, mesh.face_normals[face], impact[0] * scale, impact[1] * scale, depth, seed)
    return GrowingCrack(timing, surface, skeleton, tuple(chains), folds, raw_folds, scale, zone)


def grow(
    mesh: SurfaceMesh,
    timing: TimedTemplate,
    anchor: SurfacePoint,
    toward: np.ndarray,
    scale: float,
    times: list[float],
    carrier: bool = False,
    resample: bool = True,
) -> Iterator[GrowthFrame]:
    """Frames of a growing crack. The whole pattern is mapped and swept once; each frame cuts the
    sweep to ``F(t)`` with its sections grown as then (paper, Section 4), and carves it. Every
    frame's cracked object is contained in the previous frame's.

    Args:
        mesh: the closed, outward object.
        timing: the timed template.
        anchor, toward, scale: as for :func:`crack_mesh`.
        times: seconds, one per frame.
        carrier: map onto a smooth carrier surface.
        resample: adaptive resampling.
    """
    yield from grown_frames(mesh, growing_crack(mesh, timing, anchor, toward, scale, carrier, resample), times)


def grown_frames(mesh: SurfaceMesh, crack: GrowingCrack, times: list[float]) -> Iterator[GrowthFrame]:
    """The frames of a crack already mapped and swept (see :func:`grow`)."""
    solid = object_solid(mesh)
    untouched = CrackedMesh.untouched(mesh)
    tubes_cache = SweepCache()  # tubes and junctions that stopped changing are built once per sequence
    for t in times:
        tubes_cache.next_frame()
        began = time.perf_counter()
        chains = crack.chains_at(t)
        cut = time.perf_counter()
        volume = joined_volume(chains, tubes_cache, crack.folds, crack.raw_folds)
        cutters = crack.with_crater(volume, t)
        swept = time.perf_counter()
        cracked = carve(mesh, cutters, solid) if cutters else untouched
        done = time.perf_counter()
        yield GrowthFrame(
            t,
            cracked,
            volume,
            sum(len(chain.points) for chain in chains),
            {"instance": cut - began, "sweep": swept - cut, "boolean": done - swept, "total": done - began},
        )


def _untouched(mesh: SurfaceMesh, seconds: float, notices: tuple[str, ...]) -> CrackResult:
    """The result of a crack that has not started: the object as it was."""
    cracked = CrackedMesh.untouched(mesh)
    skeleton = Skeleton(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=bool), ())
    return CrackResult(
        mesh,
        skeleton,
        CarvingVolume.empty(),
        cracked,
        {"map": 0.0, "sweep": 0.0, "boolean": 0.0, "weld": 0.0, "total": seconds},
        notices,
    )


def crack_timing(template: CrackTemplate, spec: CrackSpec, scale: float, object_scale: float = 1.0) -> TimedTemplate:
    """The timing of ``spec``'s crack: speed and growth time, start, and the per-node edits.

    Raises:
        CrackSetupError: field ``speed``, ``duration``, ``start_time`` or ``edits``.
    """
    field = "duration" if spec.duration is not None else "speed"
    try:
        speed = spec.speed / object_scale if spec.speed else None
        if spec.duration is not None:
            if spec.speed is not None:
                raise TimingError("give speed or duration, not both")
            if not (np.isfinite(spec.duration) and spec.duration > 0):
                raise TimingError(f"must be a number of seconds > 0, got {spec.duration}")
            # The speed that reaches the farthest node in ``duration``: arcs are mapped onto the
            # surface at their length times the scale, so these are the mapped lengths.
            reached = timed(template, 1.0, 1.0).start  # at unit speed: each node's distance along its arcs
            speed = float(np.max(reached)) * scale / spec.duration
        timing = default_timing(template, scale, speed, spec.growth_time)
        field = "start_time"
        if not spec.grows:
            # No timing fields: complete at every frame (finished a moment before t = 0).
            timing = timing.delayed(0, -timing.end_time - 1.0)
        elif spec.start_time:
            timing = timing.delayed(0, spec.start_time)
        field = "edits"
        for edit in spec.edits:
            if not 0 <= edit.node < template.pattern.node_count:
                raise TimingError(f"node {edit.node} is not a node of {template.key} (0..{template.pattern.node_count - 1})")
            if edit.delay:
                timing = timing.delayed(edit.node, edit.delay)
            if edit.growth_scale != 1.0:
                timing = timing.growth_scaled(edit.node, edit.growth_scale)
        return timing
    except CrackSetupError:
        raise
    except CrackleError as error:
        raise CrackSetupError(field, error.problems) from None


def prepare_crack(
    mesh: SurfaceMesh,
    spec: CrackSpec,
    atlas: Atlas,
    to_object: np.ndarray | None = None,
    object_scale: float = 1.0,
    template: CrackTemplate | None = None,
) -> GrowingCrack:
    """Map and sweep one crack on its object: the per-sequence work, and what validation checks.

    Args:
        mesh: the closed, outward object, object space.
        spec: the crack; positions and directions in world space, lengths in world units.
        atlas: where ``spec.template`` comes from.
        to_object: ``(4, 4)`` world-to-object matrix (None: the identity, as on the command line).
        object_scale: the object's uniform scale (world units per object unit).
        template: the crack's template when the caller has it (the graph's template stage), else
            read through ``atlas``.

    Raises:
        CrackSetupError: with ``field`` the input that caused it (``template``, ``seed``, ``at``,
            ``ray``, ``scale``, ``depth``, ``width``, ``speed``, ``start_time``, ``edits``, ``carrier``, ``toward``).
    """
    to_object = np.eye(4) if to_object is None else np.asarray(to_object, dtype=float)
    linear = to_object[:3, :3]
    if template is None:
        template = crack_template(atlas, spec.template, spec.template_file, spec.seed)
    if not template.pattern.arcs:
        raise CrackSetupError(
            "template_file" if spec.template_file else "template",
            f"template {template.key} has no arcs: there is nothing to carve",
        )
    anchor_field = "at" if spec.at is not None else "ray"
    field = anchor_field
    try:
        anchor = _anchor(mesh, spec, to_object)
        field = "scale"
        scale = spec.scale / object_scale if spec.scale else DEFAULT_SCALE * mesh.scale
        if not (np.isfinite(scale) and scale > 0):
            raise MeshError(f"must be a number > 0, got {scale}")
        span = crack_span_problem(template.pattern, scale, mesh)
        if span:
            raise MeshError(span + (" (in world units: divide by the object's scale)" if object_scale != 1.0 else ""))
        field = "depth"
        if spec.depth or spec.width:
            # The deepest and widest cross section (at the root) made ``depth`` deep and ``width``
            # wide, in world units.
            root = template.profiles[0].curves
            down = spec.depth / object_scale / (max(c.depth for c in root) * scale) if spec.depth else 1.0
            across = spec.width / object_scale / (max(c.width for c in root) * scale) if spec.width else 1.0
            template = template.with_profiles_scaled(across, down)
        deepest = max(c.depth for c in template.profiles[0].curves) * scale
        if not deepest <= MAX_DEPTH_SHARE * mesh.scale:
            raise MeshError(
                f"the crack is {deepest * object_scale:.3g} deep (world units), {deepest / mesh.scale:.3g} times "
                f"the object's size: it would cut through the whole object and leave nothing to render; "
                f"give a depth of at most {MAX_DEPTH_SHARE * mesh.scale * object_scale:.3g}"
            )
        timing = crack_timing(template, spec, scale, object_scale)
        field = "carrier"
        surface, start = mesh, anchor
        if spec.carrier:
            surface = carrier_surface(mesh)
            start = anchor_at(surface, anchor.position(mesh), tolerance=np.inf)
        field = "toward"
        toward = linear @ np.array(spec.toward, dtype=float)
        normal = surface.face_normals[start.face]
        along = toward - (toward @ normal) * normal
        if not np.linalg.norm(along) > 1e-9 * max(np.linalg.norm(toward), 1e-300):
            raise MeshError(toward_message(spec.toward, world_normal(np.linalg.inv(to_object), normal)))
        field = anchor_field
        return swept_crack(
            mesh, surface, start, timing, toward, scale, spec.resample, spec.impact.resolved(template.material), spec.seed or 0
        )
    except CrackSetupError:
        raise
    except CrackleError as error:
        raise CrackSetupError(field, error.problems) from None


def _anchor(mesh: SurfaceMesh, spec: CrackSpec, to_object: np.ndarray) -> SurfacePoint:
    """Where ``spec``'s crack starts on ``mesh`` (object space), from its world-space ``at`` or
    ``ray``; a miss is told in world space, with a hint (:mod:`pipeline.geometry.placement`)."""
    to_world = np.linalg.inv(to_object)
    try:
        if spec.ray is not None:
            origin, direction = np.array(spec.ray[:3], dtype=float), np.array(spec.ray[3:], dtype=float)
            return anchor_by_ray(mesh, apply_transform(to_object, origin), to_object[:3, :3] @ direction)
        return anchor_at(mesh, apply_transform(to_object, np.array(spec.at, dtype=float)))
    except MeshError:
        # anchor_by_ray and anchor_at word it in object space: the scene gave world space.
        if spec.ray is not None:
            raise MeshError(ray_miss_message(mesh, to_world, spec.ray[:3], spec.ray[3:])) from None
        _, _, distance = mesh.closest_point(apply_transform(to_object, np.array(spec.at, dtype=float)))
        raise MeshError(off_surface_message(mesh, to_world, spec.at, distance, ANCHOR_TOLERANCE * mesh.scale)) from None


def crack_object(path: Path, spec: CrackSpec, atlas: Atlas, repair: bool = False, time_s: float | None = None) -> CrackResult:
    """Load a mesh file and crack it as ``spec`` says (``crackle carve``): the whole crack, or as
    grown at ``time_s`` seconds (the same path as a scene's frames, so this is what a frame shows).

    Raises:
        CrackSetupError: a problem of one of ``spec``'s fields.
        MeshError: the mesh file cannot be used.
    """
    started = time.perf_counter()
    loaded = load_mesh(path, repair=repair)
    notices: list[str] = []
    if loaded.repair_notice:
        notices.append(f"{path}: {loaded.repair_notice}")
    if loaded.flipped:
        notices.append(f"{path}: the mesh was inside out; it has been turned the right way")
    crack = prepare_crack(loaded.mesh, spec, atlas)
    mapped = time.perf_counter()
    at = crack.timing.end_time + 1.0 if time_s is None else time_s
    volume = crack.volume_at(at)
    cutters = crack.with_crater(volume, at)
    swept = time.perf_counter()
    if not len(volume.faces):
        notices.append(f"at t = {time_s} s the crack has not started: the object is unchanged")
        return _untouched(loaded.mesh, time.perf_counter() - started, tuple(notices))
    solid = object_solid(loaded.mesh)
    result = subtract(solid, cutters)
    subtracted = time.perf_counter()
    cracked = weld_safe_result(result, solid, loaded.mesh)
    carved = time.perf_counter()
    skeleton = (
        crack.skeleton
        if time_s is None
        else instance_skeleton(crack.surface, crack.skeleton, instance(crack.timing, time_s), crack.scale)
    )
    notices += crack_notices(loaded.mesh, crack.skeleton, volume, cracked, spec.carrier, spec.resample)
    seconds = {
        "map": mapped - started,
        "sweep": swept - mapped,
        "boolean": subtracted - swept,
        "weld": carved - subtracted,
        "total": time.perf_counter() - started,
    }
    return CrackResult(loaded.mesh, skeleton, volume, cracked, seconds, tuple(notices))


#: Below this share of its length opened, :func:`check_carve` says the crack is buried.
OPENED_NOTICE = 0.95


@dataclass(frozen=True)
class CarveCheck:
    """What ``crackle carve --check-volume`` measures of a carve, independently of the code that made it.

    Attributes:
        summary: ``volume_check`` (crossing triangle pairs of the carving volume, exact tests),
            ``opened_share`` (share of the crack's length that breaks the surface) and
            ``output_weld`` (what an importer's weld at 1e-7 of the size would do), for the JSON line.
        notices: what a user should hear (a crack mostly buried).
        problems: what makes the output unsafe (a volume that crosses itself, an output unsafe to weld).
    """

    summary: dict
    notices: list[str]
    problems: list[str]


def check_carve(result: CrackResult) -> CarveCheck:
    """Check a carve's volume and output (issues 9 and 10): see :class:`CarveCheck`."""
    from pipeline.geometry.solid_check import crossing_pairs
    from pipeline.geometry.weld import WELD_TOLERANCE, weld_report

    started = time.perf_counter()
    volume = result.volume
    report = crossing_pairs(volume.vertices, volume.faces, volume.parts)
    volume_check = report.summary(int(volume.parts.max()) + 1 if len(volume.parts) else 0)
    volume_check["seconds"] = round(time.perf_counter() - started, 4)
    summary: dict = {"volume_check": volume_check}
    notices, problems = [], []
    # Where the crack breaks the surface, by rays down its tubes onto the output (issue 9).
    opened = result.opened_share()
    summary["opened_share"] = round(opened, 4)
    if opened < OPENED_NOTICE:
        notices.append(f"the crack breaks the surface along {opened:.1%} of its length only; the rest is buried under it")
    # What an importer's weld (points closer than 1e-7 of the object's size) would do to the
    # output, counted independently of the carve that made it weld-safe (issue 10, section 5).
    cracked = result.cracked
    weld = weld_report(cracked.vertices, cracked.faces, WELD_TOLERANCE * result.mesh.scale)
    summary["output_weld"] = weld.summary()
    if not weld.safe:
        problems.append(
            f"the output is not safe to weld at 1e-7 of the object's size: {weld.close_groups} groups of "
            f"points closer than that, {weld.zero_area_faces} zero-area faces"
        )
    if not report.valid:
        problems.append(
            f"the carving volume is not a valid solid: {volume_check['self_intersecting_parts']} of its "
            f"{volume_check['parts']} parts cross themselves, {volume_check['overlapping_part_pairs']} pairs "
            f"of parts overlap ({volume_check['crossing_triangle_pairs']} crossing triangle pairs); the carved "
            "volume may be wrong there"
        )
    return CarveCheck(summary, notices, problems)
