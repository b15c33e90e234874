"""Per-frame geometry of a scene's objects: their growing cracks, carved, in world space.

Renderer-agnostic (numpy only). :func:`prepared_object` holds an object's per-sequence work
(mesh, every crack's whole pattern mapped and swept, the object's solid); :func:`object_at`
gives it at one time. :mod:`pipeline.stages.graph` runs these as cached stages;
:func:`prepare` and :func:`frame_geometry` are the uncached whole-scene forms.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import manifold3d
import numpy as np

from pipeline.crack.atlas import Atlas
from pipeline.geometry.carve import CrackedMesh, carve, cutter_solid, object_solid
from pipeline.geometry.crack_maps import DEFAULT_MAP_RESOLUTION, CrackMaps, MapSurface, bake, texel_size
from pipeline.geometry.object_frame import ObjectFrame, apply_transform, posed
from pipeline.geometry.pieces import Piece, face_pieces, pieces_of, settle_dust
from pipeline.geometry.pieces import final_markers as markers_of
from pipeline.geometry.rigid_bodies import Body
from pipeline.geometry.solid_check import winding_numbers
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.sweep.cache import SweepCache
from pipeline.geometry.uv_atlas import UVAtlas, gutter_texels, texel_points, uv_atlas
from pipeline.scene.model import Break, Material, Pieces, PieceSelector, Scene, SceneObject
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


def drawn_as(item: PreparedObject, lods: tuple[str, ...] | None) -> tuple[str, ...]:
    """How each of the object's cracks is drawn at a frame: ``lods`` (a plan's, see
    :mod:`pipeline.stages.lod`), else each crack's own ``lod`` (``auto`` as geometry: without a
    camera there is no width on screen to choose by)."""
    if lods is not None:
        return tuple(lods)
    return tuple("maps" if crack.lod == "maps" else "geometry" for crack in item.spec.cracks)


def object_atlas(item: PreparedObject) -> UVAtlas:
    """The UV atlas of the object's mesh (made once per prepared object)."""
    if "atlas" not in item.last:
        item.last["atlas"] = uv_atlas(item.mesh.vertices, item.mesh.faces)
    return item.last["atlas"]


def map_surface(item: PreparedObject, resolution: int) -> MapSurface:
    """The object's atlas and the texels at ``resolution`` its cracks may reach (those near any
    crack's full-grown skeleton that may be drawn as maps: a wall's atlas has millions, a crack
    covers thousands). Made once per resolution."""
    key = ("map surface", int(resolution))
    if key not in item.last:
        atlas = object_atlas(item)
        vertices = item.mesh.vertices[atlas.source]
        size = texel_size(vertices, atlas.faces, atlas.uvs, atlas.faces, resolution)
        chains = [chain for crack, spec in zip(item.cracks, item.spec.cracks) if spec.lod != "geometry" for chain in crack.chains]
        region = None
        if chains:
            points = np.concatenate([chain.points for chain in chains])
            widest = max(float(np.abs(chain.sections).max()) for chain in chains)
            # Past the widest section, room for the bake's antialiasing and its spread into gutters.
            margin = widest + (8 + gutter_texels(resolution)) * size
            region = (points.min(axis=0) - margin, points.max(axis=0) + margin)
        texels = texel_points(atlas.uvs, atlas.faces, resolution, region, vertices)
        item.last[key] = MapSurface(atlas, texels, texels.points(vertices, atlas.faces), size)
    return item.last[key]


def object_at(
    item: PreparedObject,
    time: float,
    lods: tuple[str, ...] | None = None,
    map_resolution: int = DEFAULT_MAP_RESOLUTION,
    cached_maps: Callable[[Callable[[], CrackMaps]], CrackMaps] | None = None,
) -> ObjectFrame:
    """One object at ``time`` (seconds), carved by its cracks as grown then, world space.

    Args:
        lods: how each crack is drawn at this frame (see :func:`drawn_as`): ``maps`` cracks are
            baked into the surface's crack maps instead of carved.
        map_resolution: texels per side of those maps (:func:`pipeline.stages.lod.map_resolution`).
        cached_maps: takes the bake (a function of nothing) and gives its maps, e.g. through the
            stage cache (:data:`pipeline.stages.graph.CRACK_MAPS`); None: bake here.
    """
    drawn = drawn_as(item, lods)
    volumes = []
    zones = []
    mapped = []
    for crack, cache, how in zip(item.cracks, item.caches, drawn):
        cache.next_frame(time)
        if how == "maps":
            mapped.extend(crack.chains_at(time))
            continue
        volumes.extend(crack.cutters_at(time, cache))
        zone = crack.impact_at(time)
        if zone is not None:
            zones.append(zone)
    identity = tuple(hashlib.blake2b(v.vertices.tobytes() + v.faces.tobytes(), digest_size=16).digest() for v in volumes)
    identity += (drawn, float(time) if mapped else None, int(map_resolution))
    if item.last.get("identity") == identity and "posed" in item.last:
        return item.last["posed"]  # nothing changed since the last frame
    cracked = _carved(item, volumes)
    face_labels, pieces = None, ()
    if item.spec.pieces is not None or item.spec.breaking is not None:
        state = piece_state(item, cracked)
        cracked, face_labels, pieces = state.cracked, state.labels, state.pieces
    uncarved = item.spec.has_maps and not volumes
    if uncarved and "uncarved pose" in item.last:
        pose = item.last["uncarved pose"]  # every crack drawn as maps: the surface of every such frame
    else:
        pose = posed(
            item.spec.name,
            cracked,
            item.to_world,
            item.spec.smooth,
            item.spec.crease_angle,
            uv_scale(item.spec.material, item.spec.scale),
            uv_scale(item.spec.crack_material, item.spec.scale, walls=True),
            tuple(zones),
            face_pieces=face_labels,
            pieces=pieces,
            named_pieces=named_pieces(item) if face_labels is not None else (),
            atlas=(item.mesh.vertices, item.mesh.faces, object_atlas(item)) if item.spec.has_maps else None,
        )
        if uncarved:
            item.last["uncarved pose"] = pose
    if item.spec.has_maps:

        def baked() -> CrackMaps:
            surface = map_surface(item, map_resolution)
            return bake(surface.texels, surface.points, mapped, surface.texel)

        pose = replace(pose, maps=baked() if cached_maps is None else cached_maps(baked), drawn=drawn)
    item.last.update(identity=identity, posed=pose)
    return pose


def frame_geometry(prepared: tuple[PreparedObject, ...], time: float) -> list[ObjectFrame]:
    """Every object at ``time`` (seconds), carved by its cracks as grown then."""
    return [object_at(item, time) for item in prepared]


def uv_scale(material: Material, object_scale: float, walls: bool = False) -> float | None:
    """Object units per texture repeat (see :meth:`Material.texture_repeat`; None: no UVs)."""
    repeat = material.texture_repeat(walls)
    return repeat / object_scale if repeat is not None else None


# --- pieces and breaking (issue 38) -------------------------------------------------------------


@dataclass(frozen=True)
class PieceState:
    """An object's carved mesh at one time, split into its pieces, after its ``pieces`` table.

    Attributes:
        cracked: the carved mesh without dropped dust and removed pieces (object space).
        labels: ``(m,)`` int64 the piece id of each of its faces.
        pieces: the pieces that remain, by id (their ``faces`` index ``cracked``).
    """

    cracked: CrackedMesh
    labels: np.ndarray
    pieces: tuple[Piece, ...]


def _carved(item: PreparedObject, volumes: list) -> CrackedMesh:
    """The object with ``volumes`` carved out (object space); as it is without any."""
    if not volumes:
        return CrackedMesh.untouched(item.mesh)
    return carve(item.mesh, volumes, item.solid, [cutter_solid(v) for v in volumes])


def carved_at(item: PreparedObject, time: float) -> CrackedMesh:
    """The object carved by its cracks as grown at ``time`` (object space), without the frame
    caches (for the pieces' final state and a break)."""
    return _carved(item, [volume for crack in item.cracks for volume in crack.cutters_at(time, SweepCache())])


#: A time by which every crack has fully grown (seconds): the final pieces' state.
FOREVER = 1e12


def _final_carve(item: PreparedObject) -> CrackedMesh:
    """The object with every crack fully grown. Made once per prepared object."""
    if "final_carve" not in item.last:
        item.last["final_carve"] = carved_at(item, FOREVER)
    return item.last["final_carve"]


def final_markers(item: PreparedObject) -> tuple[tuple[np.ndarray, float], ...]:
    """The inside points of the object's final pieces (every crack fully grown), by id: what
    names its pieces at every time (:func:`pipeline.geometry.pieces.pieces_of`). Made once per
    prepared object."""
    if "final_markers" not in item.last:
        final = _final_carve(item)
        pieces = pieces_of(final.vertices, final.faces, final.crack)
        item.last["final_markers"] = markers_of(final.vertices, final.faces, pieces)
    return item.last["final_markers"]


def named_pieces(item: PreparedObject) -> tuple[int, ...]:
    """The ids of the pieces the object has over its sequence (:attr:`ObjectFrame.named_pieces`):
    those of its break, or of every crack grown, after its pieces table. An earlier piece is a
    union of these, named by the largest it holds, so its id is one of them. Made once."""
    if "named_pieces" not in item.last:
        if item.spec.breaking is not None:
            state = break_state(item)
        else:
            state = piece_state(item, _final_carve(item))
        item.last["named_pieces"] = tuple(piece.id for piece in state.pieces)
    return item.last["named_pieces"]


def selected(selector: PieceSelector | None, pieces: tuple[Piece, ...], cracked: CrackedMesh, to_world: np.ndarray) -> set[int]:
    """The ids of the pieces ``selector`` names (world-space points and spheres)."""
    if selector is None:
        return set()
    if selector.every:
        return {piece.id for piece in pieces}
    chosen = {piece.id for piece in pieces if piece.id in selector.ids}
    by_volume = sorted(pieces, key=lambda piece: (piece.volume, piece.id))
    chosen |= {piece.id for piece in by_volume[: selector.smallest]}
    chosen |= {piece.id for piece in by_volume[::-1][: selector.largest]}
    if selector.containing:
        to_object = np.linalg.inv(to_world)
        points = apply_transform(to_object, np.array(selector.containing, dtype=np.float64))
        for piece in pieces:
            if (winding_numbers(cracked.vertices, cracked.faces[piece.faces], points) > 0.5).any():
                chosen.add(piece.id)
    if selector.within is not None:
        centre, radius = selector.within
        for piece in pieces:
            world = apply_transform(to_world, piece.centroid[None])[0]
            if np.linalg.norm(world - np.asarray(centre)) <= radius:
                chosen.add(piece.id)
    return chosen


def piece_state(item: PreparedObject, cracked: CrackedMesh) -> PieceState:
    """``cracked`` split into pieces named by the object's final pieces, its dust settled and its
    ``pieces`` table's removals made."""
    table = item.spec.pieces or Pieces()
    pieces = pieces_of(cracked.vertices, cracked.faces, cracked.crack, final_markers(item))
    pieces, dropped = settle_dust(pieces, cracked.volume, table.min_share, table.small)
    if table.keep is not None:
        removed = {piece.id for piece in pieces} - selected(table.keep, pieces, cracked, item.to_world)
    else:
        removed = selected(table.remove, pieces, cracked, item.to_world)
    kept = tuple(piece for piece in pieces if piece.id not in removed)
    labels = face_pieces(kept, len(cracked.faces))
    keep = labels >= 0
    keep[dropped] = False
    index = np.cumsum(keep) - 1  # old face -> new face
    renumbered = tuple(replace(piece, faces=index[piece.faces]) for piece in kept)
    volume = float(sum(piece.volume for piece in kept))
    trimmed = CrackedMesh(cracked.vertices, cracked.faces[keep], cracked.crack[keep], volume)
    return PieceState(trimmed, labels[keep], renumbered)


def break_state(item: PreparedObject) -> PieceState:
    """The object's pieces at its break: the one carve that both the frame at the break and the
    simulation start from. Made once per prepared object."""
    if "break_state" not in item.last:
        item.last["break_state"] = piece_state(item, carved_at(item, item.spec.breaking.time))
    return item.last["break_state"]


def blast(points: np.ndarray, breaking: Break, size: float) -> np.ndarray:
    """``(n, 3)`` m/s the blow gives ``points`` (world): away from its point, ``strength`` there,
    falling off as ``exp(-d / falloff)`` with ``falloff`` a quarter of the object's ``size``."""
    if breaking.impulse_point is None or breaking.impulse_strength <= 0:
        return np.zeros_like(points)
    away = points - np.asarray(breaking.impulse_point, dtype=np.float64)
    distance = np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-12)
    falloff = max(0.25 * size, 1e-9)
    return breaking.impulse_strength * np.exp(-distance / falloff) * away / distance


def impulse_motion(points: np.ndarray, centroid: np.ndarray, breaking: Break, size: float) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion nearest the blow's velocities over a piece's ``points``: ``(velocity at
    the centroid, angular velocity)``, so a shard nearer the blow at one end tumbles."""
    field_at = blast(points, breaking, size)
    velocity = blast(centroid[None], breaking, size)[0]
    arms = points - centroid
    # omega x r = v - v_c for every point, least squares: -[r]x omega = v - v_c.
    skew = np.zeros((len(points), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -arms[:, 2], arms[:, 1], -arms[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = arms[:, 2], -arms[:, 1], arms[:, 0]
    spin, *_ = np.linalg.lstsq(skew.reshape(-1, 3), (field_at - velocity).ravel(), rcond=None)
    return velocity, spin


def moving_pieces(item: PreparedObject, state: PieceState) -> tuple[int, ...]:
    """The ids of the pieces that fall: the break's selector, or every piece but the largest."""
    breaking = item.spec.breaking
    if breaking.pieces is None:
        largest = max(state.pieces, key=lambda piece: (piece.volume, -piece.id)) if state.pieces else None
        return tuple(piece.id for piece in state.pieces if piece is not largest)
    return tuple(sorted(selected(breaking.pieces, state.pieces, state.cracked, item.to_world)))


def bodies_of(item: PreparedObject, state: PieceState, moving: tuple[int, ...]) -> list[Body]:
    """The moving pieces as rigid bodies (world space) with the blow's velocities."""
    world = apply_transform(item.to_world, state.cracked.vertices)
    size = float(np.linalg.norm(np.ptp(world, axis=0)))
    bodies = []
    for piece in state.pieces:
        if piece.id not in moving:
            continue
        points = world[np.unique(state.cracked.faces[piece.faces])]
        centroid = apply_transform(item.to_world, piece.centroid[None])[0]
        bodies.append(Body(points, centroid, *impulse_motion(points, centroid, item.spec.breaking, size)))
    return bodies


def rest_frame(item: PreparedObject) -> ObjectFrame:
    """The object at its break, split into its pieces (the frame every later one moves)."""
    time = item.spec.breaking.time
    state = break_state(item)
    zones = tuple(zone for zone in (crack.impact_at(time) for crack in item.cracks) if zone is not None)
    return posed(
        item.spec.name,
        state.cracked,
        item.to_world,
        item.spec.smooth,
        item.spec.crease_angle,
        uv_scale(item.spec.material, item.spec.scale),
        uv_scale(item.spec.crack_material, item.spec.scale, walls=True),
        zones,
        face_pieces=state.labels,
        pieces=state.pieces,
        named_pieces=named_pieces(item),
    )
