"""One crack on one object, stage by stage: template -> skeleton -> carving volume -> cracked mesh.

:func:`crack_mesh` is pure (arrays in, new arrays out); :func:`crack_object` adds the file and
atlas lookups the command line needs.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.crack.atlas import Atlas
from pipeline.crack.synthesis import synthesize
from pipeline.crack.template import CrackTemplate
from pipeline.errors import MeshError
from pipeline.geometry.carrier import carrier_surface, surface_gaps
from pipeline.geometry.carve import CarveError, CrackedMesh, carve, object_solid
from pipeline.geometry.mesh_files import load_mesh
from pipeline.geometry.propagation import (
    TimedTemplate,
    TimingError,
    grown_chains,
    instance,
    instance_skeleton,
    timed,
)
from pipeline.geometry.skeleton import (
    Skeleton,
    SurfacePoint,
    anchor_at,
    anchor_by_ray,
    map_pattern,
)
from pipeline.geometry.surface import SurfaceMesh, signed_volume
from pipeline.geometry.carving_volume import CarvingVolume, SweepCache, carving_volume, joined_volume, swept_chains
from pipeline.geometry.volume import Chain

#: Default crack size: object units per pattern unit, relative to the bounding-box diagonal.
DEFAULT_SCALE = 0.25
#: Share of folded skeleton segments (before resampling) above which the carrier is suggested:
#: smooth meshes fold at a few percent of segments (where crossings bunch up), rough ones far more.
FOLD_NOTICE_FRACTION = 0.05
#: Share of the object's volume above which a crack's removal is reported (a crack is thin).
REMOVED_NOTICE_FRACTION = 0.25


@dataclass(frozen=True)
class CrackRequest:
    """Where and how to crack an object.

    Attributes:
        template: ``"material/name"`` in the atlas.
        at: ``(3,)`` anchor on the surface, or None when ``ray`` is given.
        ray: ``(6,)`` origin and direction of a ray cast onto the surface, or None.
        toward: ``(3,)`` the pattern's reference direction ``u0``.
        scale: object units per pattern unit; None for :data:`DEFAULT_SCALE` of the mesh's size.
        seed: re-synthesize the template from its recipe with this seed (None: as stored).
        carrier: map onto a smooth carrier surface (Section 3.5).
        resample: adaptive resampling of the skeleton (Section 3.4).
        time: carve the crack as grown at this time, seconds (``F(t0)``); None for all of it.
        speed: propagation speed, object units per second (None: see :func:`default_timing`).
        growth_time: growth time of a cross section, seconds (None: see :func:`default_timing`).
    """

    template: str
    at: np.ndarray | None = None
    ray: np.ndarray | None = None
    toward: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    scale: float | None = None
    seed: int | None = None
    carrier: bool = False
    resample: bool = True
    time: float | None = None
    speed: float | None = None
    growth_time: float | None = None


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
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
        }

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


def crack_mesh(mesh: SurfaceMesh, template: CrackTemplate, anchor: SurfacePoint, toward: np.ndarray, scale: float,
               carrier: bool = False, resample: bool = True) -> CrackResult:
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
    notices: list[str] = []
    started = time.perf_counter()
    surface, start = mesh, anchor
    if carrier:
        surface = carrier_surface(mesh)
        start = anchor_at(surface, anchor.position(mesh), tolerance=np.inf)
    skeleton = map_pattern(surface, template.pattern, start, toward, scale)
    gaps = surface_gaps(surface, mesh, skeleton) if carrier else None
    mapped = time.perf_counter()
    volume = carving_volume(skeleton, template, scale, resample=resample, gaps=gaps)
    swept = time.perf_counter()
    segments = sum(len(arc.points) - 1 for arc in skeleton.arcs)
    if not carrier and volume.raw_folds > FOLD_NOTICE_FRACTION * segments:
        notices.append(
            f"the mapped skeleton folds at {volume.raw_folds} of {segments} segments: the surface is rough at the "
            "crack's scale" + ("; resampling removed the folds, --carrier would give a smoother crack"
                               if resample else "; resampling or --carrier would help")
        )
    cracked = carve(mesh, volume)
    finished = time.perf_counter()
    volume_in = signed_volume(mesh.vertices, mesh.faces)
    if cracked.triangle_count == 0 or cracked.volume <= 1e-9 * volume_in:
        raise CarveError("the crack removes the whole object: lower the scale (or the depth) so that something is left")
    removed = 1.0 - cracked.volume / volume_in
    if removed > REMOVED_NOTICE_FRACTION:
        notices.append(f"the crack removes {100 * removed:.1f} % of the object's volume: a crack this large breaks it "
                       "apart rather than cracking it; a smaller scale or depth keeps it whole")
    if any(arc.truncated for arc in skeleton.arcs):
        notices.append("the crack reached an open boundary and stops there")
    seconds = {"map": mapped - started, "sweep": swept - mapped, "boolean": finished - swept, "total": finished - started}
    return CrackResult(mesh, skeleton, volume, cracked, seconds, tuple(notices))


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
    """

    timing: TimedTemplate
    surface: SurfaceMesh
    skeleton: Skeleton
    chains: tuple[Chain, ...]
    folds: int
    raw_folds: int

    def chains_at(self, t: float) -> list[Chain]:
        """The chains of the crack as grown at ``t`` seconds (none before it starts)."""
        return grown_chains(self.chains, self.timing, t)

    def volume_at(self, t: float, cache: SweepCache | None = None) -> CarvingVolume:
        """The carving volume at ``t``: contains every earlier time's (see :mod:`propagation`)."""
        return joined_volume(self.chains_at(t), cache, self.folds, self.raw_folds)


def growing_crack(mesh: SurfaceMesh, timing: TimedTemplate, anchor: SurfacePoint, toward: np.ndarray, scale: float,
                  carrier: bool = False, resample: bool = True) -> GrowingCrack:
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


def swept_crack(mesh: SurfaceMesh, surface: SurfaceMesh, start: SurfacePoint, timing: TimedTemplate, toward: np.ndarray,
                scale: float, resample: bool = True) -> GrowingCrack:
    """:func:`growing_crack` on a surface already chosen: ``mesh`` itself, or its carrier
    (``surface is not mesh``) with ``start`` on it."""
    skeleton = map_pattern(surface, timing.template.pattern, start, toward, scale)
    gaps = surface_gaps(surface, mesh, skeleton) if surface is not mesh else None
    chains, raw_folds, folds = swept_chains(skeleton, timing.template, scale, resample, gaps=gaps)
    return GrowingCrack(timing, surface, skeleton, tuple(chains), folds, raw_folds)


def grow(mesh: SurfaceMesh, timing: TimedTemplate, anchor: SurfacePoint, toward: np.ndarray, scale: float,
         times: list[float], carrier: bool = False, resample: bool = True) -> Iterator[GrowthFrame]:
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
    crack = growing_crack(mesh, timing, anchor, toward, scale, carrier, resample)
    solid = object_solid(mesh)
    untouched = CrackedMesh.untouched(mesh)
    tubes_cache = SweepCache()  # tubes and junctions that stopped changing are built once per sequence
    for t in times:
        tubes_cache.next_frame()
        began = time.perf_counter()
        chains = crack.chains_at(t)
        cut = time.perf_counter()
        volume = joined_volume(chains, tubes_cache, crack.folds, crack.raw_folds)
        swept = time.perf_counter()
        cracked = carve(mesh, volume, solid) if len(volume.faces) else untouched
        done = time.perf_counter()
        yield GrowthFrame(t, cracked, volume, sum(len(chain.points) for chain in chains),
                          {"instance": cut - began, "sweep": swept - cut, "boolean": done - swept, "total": done - began})


def load_template(atlas: Atlas, key: str, seed: int | None) -> CrackTemplate:
    """An atlas template, re-synthesized from its recipe with ``seed`` when one is given."""
    template = atlas.load(key)
    if seed is None:
        return template
    recipe = dict(template.synthesis)
    if "generator" not in recipe:
        raise MeshError(f"template {key} has no recipe to re-synthesize with --seed; leave --seed out")
    recipe.update(name=template.name, material=template.material, description=template.description, seed=seed)
    return synthesize(recipe)


def _untouched(mesh: SurfaceMesh, seconds: float, notices: tuple[str, ...]) -> CrackResult:
    """The result of a crack that has not started: the object as it was."""
    cracked = CrackedMesh.untouched(mesh)
    skeleton = Skeleton(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=bool), ())
    return CrackResult(mesh, skeleton, CarvingVolume.empty(), cracked,
                       {"map": 0.0, "sweep": 0.0, "boolean": 0.0, "total": seconds}, notices)


def crack_object(path: Path, request: CrackRequest, atlas: Atlas, repair: bool = False) -> CrackResult:
    """Load a mesh file and crack it as ``request`` says."""
    started = time.perf_counter()
    template = load_template(atlas, request.template, request.seed)
    loaded = load_mesh(path, repair=repair)
    anchor = resolve_anchor(loaded.mesh, request.at, request.ray)
    scale = DEFAULT_SCALE * loaded.mesh.scale if request.scale is None else request.scale
    if not (np.isfinite(scale) and scale > 0):
        raise MeshError(f"--scale must be a number > 0, got {scale}")
    if request.time is not None:
        # The same path as a growing crack's frames (``crackle grow``, scenes): what a frame shows.
        timing = default_timing(template, scale, request.speed, request.growth_time)
        began = time.perf_counter()
        crack = growing_crack(loaded.mesh, timing, anchor, request.toward, scale, request.carrier, request.resample)
        mapped = time.perf_counter()
        volume = crack.volume_at(request.time)
        if not len(volume.faces):
            return _untouched(loaded.mesh, time.perf_counter() - started,
                              (f"at t = {request.time} s the crack has not started: the object is unchanged",))
        swept = time.perf_counter()
        cracked = carve(loaded.mesh, volume)
        skeleton = instance_skeleton(crack.surface, crack.skeleton, instance(timing, request.time), scale)
        result = CrackResult(loaded.mesh, skeleton, volume, cracked,
                             {"map": mapped - began, "sweep": swept - mapped, "boolean": time.perf_counter() - swept}, ())
    else:
        result = crack_mesh(loaded.mesh, template, anchor, request.toward, scale, request.carrier, request.resample)
    notices = list(result.notices)
    if loaded.flipped:
        notices.insert(0, f"{path}: the mesh was inside out; it has been turned the right way")
    if loaded.holes:
        notices.insert(0, f"{path}: --repair capped {loaded.holes} hole(s) with flat fans")
    seconds = dict(result.seconds)
    seconds["total"] = time.perf_counter() - started
    return CrackResult(result.mesh, result.skeleton, result.volume, result.cracked, seconds, tuple(notices))
