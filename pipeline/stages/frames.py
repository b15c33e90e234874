"""Per-frame geometry of a scene: objects, their growing cracks, carved, in world space.

Renderer-agnostic (numpy only). :func:`prepare` does the per-sequence work once (meshes loaded,
every crack's whole pattern mapped, object solids built); :func:`frame_geometry` gives one
frame. Geometry problems (an anchor off its mesh, a mesh with holes) are reported with the
scene path and the object's dotted path.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import manifold3d
import numpy as np

from pipeline.crack.atlas import Atlas, read_template
from pipeline.errors import CrackleError, MeshError
from pipeline.geometry.carrier import carrier_surface
from pipeline.geometry.carve import CrackedMesh, carve, cutter_solid, object_solid
from pipeline.geometry.mesh_files import load_mesh
from pipeline.geometry.object_frame import ObjectFrame, apply_transform, posed
from pipeline.geometry.primitives import primitive_mesh
from pipeline.geometry.skeleton import anchor_at, crack_span_problem
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.carving_volume import SweepCache
from pipeline.scene.model import Material, Scene, SceneError, SceneObject
from pipeline.stages.cracking import (
    DEFAULT_SCALE,
    GrowingCrack,
    default_timing,
    load_template,
    resolve_anchor,
    swept_crack,
)


@dataclass(frozen=True)
class PreparedObject:
    spec: SceneObject
    mesh: SurfaceMesh
    to_world: np.ndarray
    solid: manifold3d.Manifold | None
    cracks: tuple[GrowingCrack, ...]
    caches: tuple[SweepCache, ...] = field(default=())
    #: The last frame's tubes and carving: a frame whose tubes are all unchanged (the crack has
    #: finished, or has not started yet) reuses it instead of carving again.
    last: dict = field(default_factory=dict)


def prepare(scene: Scene, atlas: Atlas | None = None) -> tuple[PreparedObject, ...]:
    """Load meshes, map every crack once and build the solids: the per-sequence work.

    Raises:
        SceneError: every geometry problem, each with the scene path and the field.
    """
    atlas = atlas or Atlas.default()
    problems: list[str] = []
    prepared = []
    for index, spec in enumerate(scene.objects):
        where = f"{scene.path}: objects[{index}]"
        try:
            mesh = load_mesh(spec.mesh).mesh if spec.mesh is not None else primitive_mesh(spec.primitive, spec.size)
        except CrackleError as error:
            problems.extend(f"{where}.mesh: {p}" for p in error.problems)
            continue
        to_world = spec.to_world()
        to_object = np.linalg.inv(to_world)
        linear = to_object[:3, :3]
        cracks = []
        for k, crack in enumerate(spec.cracks):
            at = f"{where}.cracks[{k}]"
            # Each step's errors are reported under the field that caused them.
            anchor_field = "at" if crack.at is not None else "ray"
            field_name = "template_file" if crack.template_file else "template"
            try:
                template = read_template(crack.template_file) if crack.template_file else load_template(atlas, crack.template, crack.seed)
                field_name = anchor_field
                point = apply_transform(to_object, np.array(crack.at)) if crack.at is not None else None
                ray = (np.concatenate([apply_transform(to_object, np.array(crack.ray[:3])), linear @ np.array(crack.ray[3:])])
                       if crack.ray is not None else None)
                anchor = resolve_anchor(mesh, point, ray)
                field_name = "scale"
                scale = crack.scale / spec.scale if crack.scale else DEFAULT_SCALE * mesh.scale
                span = crack_span_problem(template.pattern, scale, mesh)
                if span:
                    raise MeshError(span + (" (in world units: divide by the object's scale)" if spec.scale != 1.0 else ""))
                field_name = "depth"
                if crack.depth:
                    # Deepest cross section (at the root) made ``depth`` deep, in world units.
                    root_depth = max(c.depth for c in template.profiles[0].curves) * scale
                    template = template.with_depth_scaled(crack.depth / spec.scale / root_depth)
                field_name = "speed"
                speed = crack.speed / spec.scale if crack.speed else None
                timing = default_timing(template, scale, speed, crack.growth_time)
                field_name = "start_time"
                if not crack.grows:
                    # No timing fields: complete at every frame (finished a moment before t = 0).
                    timing = timing.delayed(0, -timing.end_time - 1.0)
                elif crack.start_time:
                    timing = timing.delayed(0, crack.start_time)
                field_name = "edits"
                for edit in crack.edits:
                    if edit.delay:
                        timing = timing.delayed(edit.node, edit.delay)
                    if edit.growth_scale != 1.0:
                        timing = timing.growth_scaled(edit.node, edit.growth_scale)
                field_name = "carrier"
                surface, start = mesh, anchor
                if crack.carrier:
                    surface = carrier_surface(mesh)
                    start = anchor_at(surface, anchor.position(mesh), tolerance=np.inf)
                field_name = "toward"
                toward = linear @ np.array(crack.toward)
                normal = surface.face_normals[start.face]
                along = toward - (toward @ normal) * normal
                if not np.linalg.norm(along) > 1e-9 * max(np.linalg.norm(toward), 1e-300):
                    raise MeshError(f"toward {list(crack.toward)} is zero or along the surface normal at the anchor "
                                    f"({np.round(normal, 3).tolist()} in object space): give a direction along the surface")
                field_name = anchor_field
                cracks.append(swept_crack(mesh, surface, start, timing, toward, scale))
            except CrackleError as error:
                problems.extend(f"{at}.{field_name}: {p}" for p in error.problems)
        solid = object_solid(mesh) if cracks else None
        prepared.append(PreparedObject(spec, mesh, to_world, solid, tuple(cracks), tuple(SweepCache() for _ in cracks)))
    if problems:
        raise SceneError(problems)
    return tuple(prepared)


def frame_geometry(prepared: tuple[PreparedObject, ...], time: float) -> list[ObjectFrame]:
    """Every object at ``time`` (seconds), carved by its cracks as grown then."""
    frames = []
    for item in prepared:
        volumes = []
        for crack, cache in zip(item.cracks, item.caches):
            cache.next_frame()
            volume = crack.volume_at(time, cache)
            if len(volume.faces):
                volumes.append(volume)
        identity = tuple(hashlib.blake2b(v.vertices.tobytes() + v.faces.tobytes(), digest_size=16).digest() for v in volumes)
        if item.last.get("identity") == identity and "posed" in item.last:
            frames.append(item.last["posed"])  # nothing changed since the last frame
            continue
        cracked = carve(item.mesh, volumes, item.solid, [cutter_solid(v) for v in volumes]) if volumes \
            else CrackedMesh.untouched(item.mesh)
        pose = posed(item.spec.name, cracked, item.to_world, item.spec.smooth, item.spec.crease_angle,
                     _uv_scale(item.spec.material, item.spec.scale), _uv_scale(item.spec.crack_material, item.spec.scale))
        item.last.update(identity=identity, posed=pose)
        frames.append(pose)
    return frames


def _uv_scale(material: Material, object_scale: float) -> float | None:
    """Object units per texture repeat of a textured material (None: no texture, no UVs)."""
    return material.texture.scale / object_scale if material.texture is not None else None
