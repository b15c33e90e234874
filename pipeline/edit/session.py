"""An editing session: a scene file, its history, and the geometry and pictures of its current state.

The session is what ``crackle edit`` serves, without the browser: every change goes through
:class:`~pipeline.edit.document.SceneDocument` (the file's layout kept) and the loader's own
validation; geometry comes from the same :class:`~pipeline.stages.graph.SceneGraph` and stage
cache as ``crackle render``, so a frame shown here is the frame a render carves, byte for byte
(and is already in the cache when the render asks for it).

Thread-safety: the server calls a session from its worker threads; :attr:`lock` guards the
history. Geometry and previews take a :class:`Snapshot` (an immutable scene) and never touch the
history.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.atomic import write_atomically
from pipeline.crack.atlas import Atlas
from pipeline.edit.document import EditError, EditHistory, FieldPath, SceneDocument, ray_text
from pipeline.geometry.object_frame import ObjectFrame, apply_transform
from pipeline.scene.model import Camera, CameraKey, Scene, SceneError
from pipeline.stages.cache import StageCache
from pipeline.stages.graph import SceneGraph, TemplateStage, checked_scene

#: Carving-volume views kept (by frame keys): the frames a timeline scrub or an undo comes back to.
VIEW_MEMO = 32

#: Where unsaved changes go when the editor stops: beside the scene, never over it.
RECOVERY_SUFFIX = ".unsaved.toml"


@dataclass(frozen=True)
class Snapshot:
    """One valid state of the scene, to compute from while the user goes on editing.

    Attributes:
        scene: the validated scene.
        version: increases with every change of the session (a later snapshot is newer).
    """

    scene: Scene
    version: int


@dataclass(frozen=True)
class CarvingView:
    """One crack's carving volume at a frame, world space, for showing before the carve is done.

    Attributes:
        object_index, crack_index: which crack.
        vertices: ``(n, 3)`` float64 world positions.
        faces: ``(m, 3)`` int64.
        anchor: ``(3,)`` the root node (the impact point), world space.
    """

    object_index: int
    crack_index: int
    vertices: np.ndarray
    faces: np.ndarray
    anchor: np.ndarray


class EditSession:
    """A scene being edited.

    Args:
        path: the scene file.
        atlas: where templates come from.
        cache: the stage cache (the render's, so what is shown here is reused by ``crackle render``).

    Raises:
        SceneError: the file does not validate when the session starts (fix it first: the
            editor starts from a scene that renders).
    """

    def __init__(self, path: Path, atlas: Atlas, cache: StageCache) -> None:
        self.path = Path(path)
        self.atlas = atlas
        self.cache = cache
        self.templates = TemplateStage(atlas, cache)
        self.lock = threading.RLock()
        document = SceneDocument.read(self.path)
        self.history = EditHistory.start(document)
        scene = checked_scene(self.path, atlas, cache, text=document.text, templates=self.templates)
        self._snapshot = Snapshot(scene, 0)
        self._version = 0
        self._views: dict[tuple[str, ...], list[CarvingView]] = {}
        self._graph: tuple[int, SceneGraph] | None = None
        self._solids: dict[str, Any] = {}
        #: One computation at a time on a graph: the geometry and preview workers share its
        #: per-crack sweep caches.
        self.compute_lock = threading.Lock()
        #: The problems of the current state (empty when it is valid; the snapshot is then its scene).
        self.problems: tuple[str, ...] = ()

    # --- state ----------------------------------------------------------------------------------

    @property
    def document(self) -> SceneDocument:
        return self.history.current

    @property
    def snapshot(self) -> Snapshot:
        """The last valid state (the current one when :attr:`problems` is empty)."""
        return self._snapshot

    @property
    def unsaved(self) -> bool:
        return self.history.unsaved

    def _adopt(self, document: SceneDocument) -> tuple[str, ...]:
        """Validate ``document`` (the loader's checks, no geometry: those come with the geometry)
        and make its scene the snapshot when it is valid; return its problems."""
        self._version += 1
        try:
            scene = checked_scene(self.path, self.atlas, self.cache, text=document.text, templates=self.templates)
        except SceneError as error:
            self.problems = error.problems
            return self.problems
        self.problems = ()
        self._snapshot = Snapshot(scene, self._version)
        return ()

    # --- edits ----------------------------------------------------------------------------------

    def change(self, path: FieldPath, value: Any) -> tuple[str, ...]:
        """Set the field ``path`` (``None`` removes it); returns the new state's problems (the
        change is kept either way, so a value typed on the way to a valid one is not lost)."""
        with self.lock:
            document = self.history.apply(self.document.with_value(path, value), tuple(path))
            return self._adopt(document)

    def change_crack(self, object_index: int, crack_index: int, name: str, value: Any) -> tuple[str, ...]:
        """Set one field of crack ``crack_index`` of object ``object_index``."""
        self._crack_table(object_index, crack_index)
        return self.change(("objects", object_index, "cracks", crack_index, name), value)

    def add_crack(
        self,
        object_index: int,
        origin: Sequence[float],
        direction: Sequence[float],
        template: str,
        toward: Sequence[float] | None = None,
        **fields: Any,
    ) -> tuple[int, tuple[str, ...]]:
        """Add a crack to object ``object_index`` anchored where the ray ``origin + t direction``
        (world space: a click's) first meets the object; returns its index and the problems.
        ``toward`` defaults to world up (+x when the click looks along z) made square to the ray."""
        ray = ray_text(origin, direction)
        if toward is None:
            # Across the click's ray (so along the surface it hits): world up without its part
            # along the ray, or +x where the click looks straight up or down.
            look = np.asarray(ray[3:])
            up = np.array([0.0, 0.0, 1.0]) if abs(look[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
            across = up - (up @ look) * look
            toward = np.round(across / np.linalg.norm(across), 6)
        crack: dict[str, Any] = {"template": template, "ray": ray, "toward": [float(v) for v in toward]}
        crack.update(fields)
        with self.lock:
            document, index = self.document.with_crack(object_index, crack)
            self.history.apply(document, None)
            return index, self._adopt(document)

    def remove_crack(self, object_index: int, crack_index: int) -> tuple[str, ...]:
        with self.lock:
            document = self.history.apply(self.document.without_crack(object_index, crack_index), None)
            return self._adopt(document)

    def set_camera(self, origin: Sequence[float], target: Sequence[float], up: Sequence[float], fov: float) -> tuple[str, ...]:
        """Make the scene camera this view (one key at time 0, replacing the keys)."""
        key = {"time": 0.0, "origin": list(origin), "target": list(target), "up": list(up)}
        with self.lock:
            document = self.document.with_value(("camera", "keys"), [key]).with_value(("camera", "fov"), float(fov))
            self.history.apply(document, None)
            return self._adopt(document)

    def undo(self) -> bool:
        with self.lock:
            document = self.history.undo()
            if document is not None:
                self._adopt(document)
            return document is not None

    def redo(self) -> bool:
        with self.lock:
            document = self.history.redo()
            if document is not None:
                self._adopt(document)
            return document is not None

    def _crack_table(self, object_index: int, crack_index: int) -> dict[str, Any]:
        objects = self.document.objects()
        if not 0 <= object_index < len(objects):
            raise EditError(f"objects[{object_index}]: there is no such object")
        cracks = objects[object_index].get("cracks", [])
        if not 0 <= crack_index < len(cracks):
            raise EditError(f"objects[{object_index}].cracks[{crack_index}]: there is no such crack")
        return cracks[crack_index]

    def crack_field(self, object_index: int, crack_index: int, name: str, default: Any = None) -> Any:
        return self.document.value(("objects", object_index, "cracks", crack_index, name), default)

    # --- saving ---------------------------------------------------------------------------------

    def save(self) -> Path:
        """Write the current state over the scene file, after ``crackle validate``'s checks
        (geometry included); the file is replaced whole or not at all.

        Raises:
            SceneError: the state does not validate; nothing is written.
        """
        with self.lock:
            document = self.document
            checked_scene(self.path, self.atlas, self.cache, geometry=True, text=document.text, templates=self.templates)
            write_atomically(self.path, document.text)
            self.history.mark_saved()
            return self.path

    def recovery_path(self) -> Path:
        return self.path.with_name(self.path.stem + RECOVERY_SUFFIX)

    def keep_unsaved(self) -> Path | None:
        """When the editor stops with unsaved changes: write them beside the scene (never over
        it) and return where; None when there is nothing to keep."""
        with self.lock:
            if not self.unsaved:
                return None
            target = self.recovery_path()
            write_atomically(target, self.document.text)
            return target

    # --- what the page shows --------------------------------------------------------------------

    def graph(self, snapshot: Snapshot) -> SceneGraph:
        """The render's stage graph of ``snapshot`` (one per snapshot: the carving volumes and the
        carved objects of a change share its mapped cracks), sharing this session's parsed
        templates and object solids."""
        with self.lock:
            if self._graph is None or self._graph[0] != snapshot.version:
                graph = SceneGraph(snapshot.scene, self.atlas, self.cache, templates=self.templates, solids=self._solids)
                self._graph = (snapshot.version, graph)
            return self._graph[1]

    def carving_views(self, snapshot: Snapshot, frame: int) -> list[CarvingView]:
        """Every crack's carving volume at ``frame`` (world space): the first thing a change shows.

        Raises:
            SceneError: a crack cannot be placed (a ray that misses, a span too long), by field.
        """
        graph = self.graph(snapshot)
        scene = snapshot.scene
        seconds = scene.frame_time(frame)
        # A change that keeps every crack's frame key (a material, the camera) keeps its volumes.
        memo = tuple(graph.frame_key(index, seconds) for index, spec in enumerate(scene.objects) if spec.cracks)
        with self.lock:
            if memo in self._views:
                return self._views[memo]
        with self.compute_lock:
            views = self._views_of(graph, scene, seconds)
        with self.lock:
            self._views[memo] = views
            while len(self._views) > VIEW_MEMO:
                self._views.pop(next(iter(self._views)))
        return views

    def _views_of(self, graph: SceneGraph, scene: Scene, seconds: float) -> list[CarvingView]:
        views = []
        for index, spec in enumerate(scene.objects):
            if not spec.cracks:
                continue
            prepared = graph.prepared(index)
            for k, crack in enumerate(prepared.cracks):
                # The frame the carve of this time continues (frames.object_at names it the same).
                prepared.caches[k].next_frame(seconds)
                volume = crack.volume_at(seconds, prepared.caches[k])
                to_world = prepared.to_world
                anchor = crack.skeleton.nodes[0]
                views.append(
                    CarvingView(
                        index,
                        k,
                        apply_transform(to_world, volume.vertices) if len(volume.faces) else np.zeros((0, 3)),
                        volume.faces,
                        apply_transform(to_world, anchor[None])[0],
                    )
                )
        return views

    def objects_at(self, snapshot: Snapshot, frame: int) -> list[ObjectFrame]:
        """Every object at ``frame``, carved: exactly what the renderer receives (stage cache)."""
        with self.compute_lock:
            return self.graph(snapshot).objects_at(frame)

    def prefetch(self, snapshot: Snapshot, around: int, stale: Callable[[], bool] = lambda: False) -> int:
        """Carve the snapshot's other frames, nearest to ``around`` first, until ``stale()``: a
        timeline step then reads its frame from the cache. Returns the frames carved."""
        first, last = snapshot.scene.render.frames
        order = sorted(range(first, last + 1), key=lambda frame: (abs(frame - around), frame))
        done = 0
        for frame in order:
            if stale():
                break
            if frame != around:
                self.objects_at(snapshot, frame)
                self.carving_views(snapshot, frame)
                done += 1
        return done

    def crack_anchor(self, snapshot: Snapshot, object_index: int, crack_index: int) -> np.ndarray:
        """Where crack ``crack_index`` of object ``object_index`` is anchored, world ``(3,)``."""
        with self.compute_lock:
            prepared = self.graph(snapshot).prepared(object_index)
        return apply_transform(prepared.to_world, prepared.cracks[crack_index].skeleton.nodes[0][None])[0]


def view_camera(scene: Scene, origin: Sequence[float], target: Sequence[float], up: Sequence[float], fov: float) -> Scene:
    """``scene`` seen from another camera (one key, a pinhole): "render this view"."""
    key = CameraKey(0.0, tuple(map(float, origin)), tuple(map(float, target)), tuple(map(float, up)))
    return dataclasses.replace(scene, camera=Camera(float(fov), (key,)))


@dataclass(frozen=True)
class PreviewPicture:
    """A preview render, ready to show.

    Attributes:
        pixels: ``(h, w, 3)`` uint8 sRGB.
        spp: samples per pixel it was rendered with.
        seconds: wall time, geometry and denoising included.
    """

    pixels: np.ndarray
    spp: int
    seconds: float


def preview_picture(
    session: EditSession,
    snapshot: Snapshot,
    frame: int,
    variant: str,
    resolution: tuple[int, int] = (480, 270),
    spp: int = 4,
    camera: tuple[Sequence[float], Sequence[float], Sequence[float], float] | None = None,
    denoised: bool = True,
) -> PreviewPicture:
    """Render ``snapshot`` at ``frame`` small, denoised (the beauty through the sRGB view).

    Args:
        camera: ``(origin, target, up, fov)`` to render from instead of the scene camera.

    Raises:
        RenderError: the renderer cannot run.
        SceneError: the scene's geometry has a problem.
    """
    from pipeline.preview import to_8bit, view_rgb
    from pipeline.render.backend import open_renderer
    from pipeline.render.denoise import denoise

    started = time.perf_counter()
    scene = snapshot.scene if camera is None else view_camera(snapshot.scene, *camera)
    objects = session.objects_at(snapshot, frame)
    layers = ("albedo", "N") if denoised else ()
    renderer = open_renderer(scene, layers, variant, resolution=resolution, spp=spp)
    try:
        rendered = renderer.render(objects, scene.frame_time(frame), scene.frame_seed(frame))
    finally:
        close = getattr(renderer, "close", None)
        if close is not None:
            close()
    rgb = rendered.beauty[..., :3]
    if denoised:
        rgb = denoise(rgb, rendered.layers["albedo"], rendered.layers["N"], quality="fast")
    return PreviewPicture(to_8bit(view_rgb(rgb)), spp, time.perf_counter() - started)


__all__ = ["CarvingView", "EditSession", "PreviewPicture", "Snapshot", "preview_picture", "view_camera"]
