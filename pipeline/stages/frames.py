"""Per-frame geometry of a scene's objects: their growing cracks, carved, in world space.

Renderer-agnostic (numpy only). :func:`prepared_object` holds an object's per-sequence work
(mesh, every crack's whole pattern mapped and swept, the object's solid); :func:`object_at`
gives it at one time. :mod:`pipeline.stages.graph` runs these as cached stages;
:func:`prepare` and :func:`frame_geometry` are the uncached whole-scene forms.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import manifold3d
import numpy as np

from pipeline.crack.atlas import Atlas
from pipeline.geometry.carve import CrackedMesh, carve, cutter_solid, object_solid
from pipeline.geometry.object_frame import ObjectFrame, posed
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.sweep.cache import SweepCache
from pipeline.scene.model import Material, Scene, SceneObject
from pipeline.stages.cracking import GrowingCrack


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


def prepared_object(
    spec: SceneObject, mesh: SurfaceMesh, cracks: tuple[GrowingCrack, ...], solid: manifold3d.Manifold | None = None
) -> PreparedObject:
    """An object ready to be carved at any time: its mesh (object space), mapped cracks and solid
    (``solid``: ``object_solid(mesh)`` made before, e.g. by an editor that keeps it)."""
    if solid is None and cracks:
        solid = object_solid(mesh)
    return PreparedObject(spec, mesh, spec.to_world(), solid, cracks, tuple(SweepCache() for _ in cracks))


def prepare(scene: Scene, atlas: Atlas | None = None) -> tuple[PreparedObject, ...]:
    """Load meshes, map every crack once and build the solids (no disk cache; see
    :class:`pipeline.stages.graph.SceneGraph` for the cached path the commands take).

    Raises:
        SceneError: every geometry problem, each with the scene path and the field.
    """
    from pipeline.stages.cache import StageCache
    from pipeline.stages.graph import SceneGraph

    graph = SceneGraph(scene, atlas or Atlas.default(), StageCache(None))
    graph.validate()
    return tuple(graph.prepared(index) for index in range(len(scene.objects)))


def object_at(item: PreparedObject, time: float) -> ObjectFrame:
    """One object at ``time`` (seconds), carved by its cracks as grown then, world space."""
    volumes = []
    zones = []
    for crack, cache in zip(item.cracks, item.caches):
        cache.next_frame(time)
        volumes.extend(crack.cutters_at(time, cache))
        zone = crack.impact_at(time)
        if zone is not None:
            zones.append(zone)
    identity = tuple(hashlib.blake2b(v.vertices.tobytes() + v.faces.tobytes(), digest_size=16).digest() for v in volumes)
    if item.last.get("identity") == identity and "posed" in item.last:
        return item.last["posed"]  # nothing changed since the last frame
    cracked = (
        carve(item.mesh, volumes, item.solid, [cutter_solid(v) for v in volumes]) if volumes else CrackedMesh.untouched(item.mesh)
    )
    pose = posed(
        item.spec.name,
        cracked,
        item.to_world,
        item.spec.smooth,
        item.spec.crease_angle,
        uv_scale(item.spec.material, item.spec.scale),
        uv_scale(item.spec.crack_material, item.spec.scale, walls=True),
        tuple(zones),
    )
    item.last.update(identity=identity, posed=pose)
    return pose


def frame_geometry(prepared: tuple[PreparedObject, ...], time: float) -> list[ObjectFrame]:
    """Every object at ``time`` (seconds), carved by its cracks as grown then."""
    return [object_at(item, time) for item in prepared]


def uv_scale(material: Material, object_scale: float, walls: bool = False) -> float | None:
    """Object units per texture repeat (see :meth:`Material.texture_repeat`; None: no UVs)."""
    repeat = material.texture_repeat(walls)
    return repeat / object_scale if repeat is not None else None
