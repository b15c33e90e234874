"""The stage graph of a scene: what each stage reads, how its results are keyed and cached.

::

    mesh ──────────┐
    (file bytes)   ├─> mapping ─────> frame geometry ──> render
    template ──────┘   (F on the      (F(t) cut, swept,   (one frame's EXR;
    (file bytes,        object, swept  carved, posed: one  its key is in the
     seed)              once: a        object, one frame)  header, renderKey)
                        GrowingCrack)

========================  =====================================================================
stage                     reads (its cache key: these, the stage's version, crackle's version
                          and the versions of the libraries that shape the result)
========================  =====================================================================
``mesh``                  the mesh file's bytes, or the primitive and its size
``template``              the atlas file's (or ``template_file``'s) bytes and the seed
``mapping``               mesh and template keys, every field of the crack, the object's scale
                          and world-to-object transform
``frame_geometry``        the object's mapping keys, its transform, shading and texture
                          scales, and the state of its cracks at the frame's time: ``before``
                          the first starts, ``after`` the last has grown, else the time, so a
                          still object or a finished crack is one entry for every frame
``render``                every object's frame-geometry key, the whole scene but the crack
                          geometry (camera, lights, environment and material files by content,
                          render settings), the frame and its seed, the overrides, the variant
========================  =====================================================================

Keys are SHA-256 of canonical JSON: files enter by the hash of their bytes (never a path or a
modification time), floats exactly (``float.hex``). A change reruns only what reads it: the
camera, lights, materials or samples change only render keys; one crack's seed changes its
object's template, mapping and frames; touching a file without changing it changes nothing.

Mesh, template, mapping and frame geometry are stored in :class:`~pipeline.stages.cache.StageCache`;
a render's result is the EXR itself (:mod:`pipeline.stages.sequence` skips a frame whose file
carries the same ``renderKey``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import json
import math
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.crack.atlas import Atlas, crack_template
from pipeline.crack.template import CrackTemplate
from pipeline.errors import CrackleError, CrackSetupError
from pipeline.geometry.carve import object_solid
from pipeline.geometry.crack_maps import DEFAULT_MAP_RESOLUTION
from pipeline.geometry.mesh_files import load_mesh
from pipeline.geometry.object_frame import ObjectFrame, moved, world_scale
from pipeline.geometry.primitives import primitive_mesh
from pipeline.geometry.rigid_bodies import Simulation, simulate
from pipeline.geometry.surface import SurfaceMesh
from pipeline.geometry.uv_atlas import UVAtlas, uv_atlas, uv_coverage
from pipeline.scene.loader import read_scene, read_scene_text
from pipeline.scene.model import CrackSpec, Scene, SceneError, SceneObject
from pipeline.stages.cache import StageCache
from pipeline.stages.cracking import DEFAULT_SCALE, GrowingCrack, crack_timing, prepare_crack
from pipeline.stages.frames import (
    PreparedObject,
    bodies_of,
    break_state,
    moving_pieces,
    object_at,
    prepared_object,
    rest_frame,
    uv_scale,
)
from pipeline.stages.lod import CrackExtent, crack_extent
from pipeline.stages.lod import map_resolution as lod_map_resolution
from pipeline.stages.lod import plan as lod_plan
from pipeline.validation import Problems


@dataclass(frozen=True)
class Stage:
    """One node of the graph: its name (the cache folder), version (bump it when the stage's
    output changes for the same inputs), what it reads and what it gives."""

    name: str
    version: int
    reads: str
    gives: str


MESH = Stage("mesh", 1, "the mesh file's bytes, or the primitive and its size", "SurfaceMesh")
TEMPLATE = Stage("template", 1, "the template file's bytes and the seed", "CrackTemplate")
MAPPING = Stage("mapping", 5, "mesh, template, the crack's fields, the object's transform", "GrowingCrack")
UV_ATLAS = Stage(
    "uv_atlas",
    1,
    "the mesh, xatlas's version",
    "UVAtlas (the mesh's charts, packed: xatlas takes tens of seconds on a 75k-triangle mesh)",
)
CRACK_MAPS = Stage(
    "crack_maps",
    1,
    "mesh, the mappings and states of the cracks drawn as maps at the frame, the maps' resolution",
    "CrackMaps (a height map and a mask over the mesh's atlas)",
)
FRAME_GEOMETRY = Stage(
    "frame_geometry",
    14,  # 13: ObjectFrame carries its pieces (issue 38); 14: and the ids its mattes name
    "mappings, transform, shading, the cracks' state at the frame and how each is drawn, maps, pieces and break",
    "ObjectFrame",
)
RENDER = Stage(
    "render",
    2,  # 2: the auxiliary layers from a guide pass of their own (issue 34)
    "frame geometry keys, scene (camera, lights, materials, settings), frame, variant",
    "the frame's EXR (renderKey in its header)",
)
ENVIRONMENT_MAP = Stage(
    "environment_map",
    1,
    "the environment's fields, the map's size, variant",
    "(h, w, 3) float32 latitude-longitude radiance (a sky baked for an export)",
)
SIMULATION = Stage(
    "simulation",
    1,
    "the object's pieces at its break, the break's settings, the other objects then, the frames after it",
    "BreakMotion (each moving piece's pose per frame)",
)
#: In data-flow order.
STAGES: tuple[Stage, ...] = (MESH, TEMPLATE, MAPPING, UV_ATLAS, CRACK_MAPS, FRAME_GEOMETRY, SIMULATION, RENDER, ENVIRONMENT_MAP)

#: Libraries whose version can change a stage's bytes.
GEOMETRY_LIBRARIES = ("numpy", "scipy", "trimesh", "manifold3d")
#: What crack maps depend on besides (in the keys of objects that may draw maps only).
MAP_LIBRARIES = ("xatlas",)
RENDER_LIBRARIES = ("mitsuba", "drjit", "OpenEXR", "pyoidn")


def library_versions(names: tuple[str, ...]) -> dict[str, str]:
    """Installed versions by distribution name (``"absent"`` where one is not installed)."""
    versions = {}
    for name in names:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


class FileDigests:
    """SHA-256 of files' bytes, each file read once per (size, mtime) while this object lives."""

    def __init__(self) -> None:
        self._known: dict[tuple[str, int, int], str] = {}

    def __call__(self, path: Path) -> str:
        path = Path(path)
        try:
            status = path.stat()
        except OSError:
            return f"missing:{path.name}"
        if not stat.S_ISREG(status.st_mode):
            # A FIFO or device is never read here (it could block or never end): the stage that
            # reads the file refuses it with its own error.
            return f"not a file:{path.name}"
        memo = (str(path.resolve()), status.st_size, status.st_mtime_ns)
        if memo not in self._known:
            self._known[memo] = hashlib.sha256(path.read_bytes()).hexdigest()
        return self._known[memo]


def canonical(value: Any, digest: FileDigests) -> Any:
    """``value`` as plain JSON values that are equal exactly when the values are: dataclasses as
    their fields (by name), files by the hash of their bytes, floats exactly, arrays by bytes."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            "__type__": type(value).__name__,
            **{f.name: canonical(getattr(value, f.name), digest) for f in dataclasses.fields(value)},
        }
    if isinstance(value, Path):
        return {"file": digest(value)}
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return value.hex() if math.isfinite(value) else repr(value)
    if isinstance(value, np.ndarray):
        return {
            "array": hashlib.sha256(np.ascontiguousarray(value).tobytes()).hexdigest(),
            "dtype": str(value.dtype),
            "shape": list(value.shape),
        }
    if isinstance(value, np.generic):
        return canonical(value.item(), digest)
    if isinstance(value, (list, tuple)):
        return [canonical(item, digest) for item in value]
    if isinstance(value, dict):
        return {str(k): canonical(v, digest) for k, v in sorted(value.items(), key=lambda item: str(item[0]))}
    raise TypeError(f"no canonical form for {type(value).__name__}")


def content_key(stage: Stage, parts: Any, libraries: dict[str, str]) -> str:
    """The cache key of ``stage`` for inputs ``parts`` (already canonical) made with ``libraries``
    (name -> version, see :func:`library_versions`)."""
    document = {"stage": stage.name, "version": stage.version, "crackle": __version__, "libraries": libraries, "inputs": parts}
    return hashlib.sha256(json.dumps(document, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


@dataclass(frozen=True)
class CrackWindow:
    """When one crack grows: it starts at ``start`` and is complete (every section open) at
    ``end``, seconds. ``field`` is its place in the scene file, ``name`` its object and template."""

    field: str
    name: str
    grows: bool
    start: float
    end: float


def schedule_report(windows: list[CrackWindow], frames: tuple[int, int], fps: float) -> tuple[list[str], list[str]]:
    """What ``validate`` and ``render`` say of each crack's timing, and the warnings: a growing
    crack not complete by the last frame, or complete before the first (it renders still).

    Returns:
        ``(lines, warnings)``.
    """
    first, last = frames
    lines, warnings = [], []

    def frame_of(t: float) -> int:
        return max(0, math.ceil(t * fps - 1e-9))  # the first frame at or after t

    for window in windows:
        head = f"{window.field} ({window.name})"
        if not window.grows:
            lines.append(f"{head}: complete at every frame (no timing fields: it does not grow)")
            continue
        lines.append(
            f"{head}: starts at {window.start:.3f} s (frame {frame_of(window.start)}), complete at "
            f"{window.end:.3f} s (frame {frame_of(window.end)})"
        )
        if window.end > last / fps:
            warnings.append(
                f"{head} is not complete by the last frame ({last}, {last / fps:.3f} s): it is complete at "
                f"{window.end:.3f} s (frame {frame_of(window.end)}); render more frames, or give a shorter "
                "duration or an earlier start_time"
            )
        elif window.end <= first / fps:
            warnings.append(
                f"{head} is complete at {window.end:.3f} s, before the first frame ({first}, {first / fps:.3f} s): "
                "every frame shows it whole; give a later start_time or render earlier frames to see it grow"
            )
    return lines, warnings


#: A crack's timing fields at their defaults: what its map and sweep do not depend on.
UNTIMED: dict[str, Any] = {"start_time": None, "duration": None, "speed": None, "growth_time": None, "edits": ()}


class TemplateStage:
    """The template stage: a crack's template by its file's bytes and seed, from the stage cache
    (a pickle: a rerun parses no TOML; the pan glass's 4.4 MB template took 3.9 s to parse) or
    made and stored there. The loader's validation, the graph and the mapping all go through one,
    so a process parses a template at most once and a warm cache not at all.

    Args:
        atlas, cache: where templates come from, and where they are kept.
        digest, libraries: file hashes and geometry library versions (a graph that holds this
            shares its own; they are looked up otherwise).
    """

    def __init__(
        self, atlas: Atlas, cache: StageCache, digest: FileDigests | None = None, libraries: dict[str, str] | None = None
    ) -> None:
        self.atlas = atlas
        self.cache = cache
        self.digest = digest or FileDigests()
        self.libraries = libraries if libraries is not None else library_versions(GEOMETRY_LIBRARIES)
        self._memo: dict[str, CrackTemplate] = {}

    def key(self, template: str | None, template_file: Path | None, seed: int | None) -> str:
        if template_file is not None:
            source = self.digest(template_file)
        else:
            try:
                source = self.digest(self.atlas.resolve(template))
            except CrackleError:
                source = f"unknown:{template}"
        return content_key(TEMPLATE, {"template": source, "seed": seed}, self.libraries)

    def __call__(self, template: str | None, template_file: Path | None, seed: int | None) -> CrackTemplate:
        """The template (see :func:`pipeline.crack.atlas.crack_template`).

        Raises:
            CrackSetupError: as :func:`~pipeline.crack.atlas.crack_template` (nothing is stored).
        """
        key = self.key(template, template_file, seed)
        if key not in self._memo:
            self._memo[key] = self.cache.get_or_compute(
                TEMPLATE.name, key, lambda: crack_template(self.atlas, template, template_file, seed)
            )
        return self._memo[key]


class SceneGraph:
    """The stages of one scene, evaluated lazily through a cache.

    Nothing is computed until asked for: a render whose frames are all up to date reads no mesh;
    a camera change reads frame geometry from the cache and never maps a crack.

    Args:
        scene: the validated scene.
        atlas: where templates come from.
        cache: the stage cache (``StageCache(None)``: compute everything, keep nothing).
    """

    def __init__(
        self,
        scene: Scene,
        atlas: Atlas,
        cache: StageCache,
        fields: tuple[str, ...] = (),
        templates: TemplateStage | None = None,
        solids: dict[str, Any] | None = None,
    ) -> None:
        self.scene = scene
        #: Each object's field in the scene file (``objects[7]``), where ``scene`` holds only some
        #: of the file's objects (see :func:`checked_scene`).
        self.fields = fields or tuple(f"objects[{index}]" for index in range(len(scene.objects)))
        self.atlas = atlas
        self.cache = cache
        self.digest = FileDigests()
        self._memo: dict[tuple, Any] = {}
        self._last_frames: dict[int, tuple[str, ObjectFrame]] = {}
        # Looked up once: importlib.metadata reads package folders, milliseconds per call.
        self.geometry_libraries = library_versions(GEOMETRY_LIBRARIES)
        self.render_libraries = library_versions(GEOMETRY_LIBRARIES + RENDER_LIBRARIES)
        #: Object solids by mesh key, shared by the graphs of one editing session (manifold's
        #: results are immutable); None: each graph builds its own.
        self.solids = solids
        shared = templates is not None and templates.cache is cache
        self.templates = templates if shared else TemplateStage(atlas, cache, self.digest, self.geometry_libraries)

    # --- keys (cheap: files are hashed, nothing is computed but timing windows) ---------------------

    def mesh_key(self, index: int) -> str:
        spec = self.scene.objects[index]
        source = (
            {"file": self.digest(spec.mesh)}
            if spec.mesh is not None
            else {"primitive": spec.primitive, "size": canonical(spec.size, self.digest)}
        )
        if spec.repair:
            source["repair"] = True
        return content_key(MESH, source, self.geometry_libraries)

    def template_key(self, crack: CrackSpec) -> str:
        return self.templates.key(crack.template, crack.template_file, crack.seed)

    def mapping_key(self, index: int, k: int, crack: CrackSpec | None = None) -> str:
        spec = self.scene.objects[index]
        crack = spec.cracks[k] if crack is None else crack
        fields = canonical(dataclasses.replace(crack, template=None, template_file=None), self.digest)
        return content_key(
            MAPPING,
            {
                "mesh": self.mesh_key(index),
                "template": self.template_key(crack),
                "crack": fields,
                "object_scale": canonical(spec.scale, self.digest),
                "to_world": canonical(spec.to_world(), self.digest),
            },
            self.geometry_libraries,
        )

    def sweep_key(self, index: int, k: int) -> str:
        """The key of crack ``k``'s mapped and swept pattern: :meth:`mapping_key` without the
        timing fields (start_time, duration, speed, growth_time, edits), which move nothing on
        the surface: a change of timing re-times the sweep instead of redoing it."""
        spec = self.scene.objects[index]
        return self.mapping_key(index, k, dataclasses.replace(spec.cracks[k], **UNTIMED))

    def frame_key(self, index: int, time: float) -> str:
        spec = self.scene.objects[index]
        if spec.breaking is not None and time >= spec.breaking.time:
            frame = self.sample_frame(index, time)
            return content_key(
                FRAME_GEOMETRY,
                {"rest": self._unbroken_key(index, spec.breaking.time), "simulation": self.simulation_key(index), "frame": frame},
                self.geometry_libraries,
            )
        return self._unbroken_key(index, time)

    def _unbroken_key(self, index: int, time: float) -> str:
        spec = self.scene.objects[index]
        state = [self._crack_state(index, k, time) for k in range(len(spec.cracks))]
        shading = {
            "to_world": canonical(spec.to_world(), self.digest),
            "smooth": spec.smooth,
            "crease_angle": canonical(spec.crease_angle, self.digest),
            "uv": canonical(
                [uv_scale(spec.material, spec.scale), uv_scale(spec.crack_material, spec.scale, walls=True)], self.digest
            ),
            "name": spec.name,
        }
        parts = {"mesh": self.mesh_key(index), "cracks": state, "shading": shading}
        lods, resolution = self.drawn(index, time)
        if lods is not None:
            # Only objects with cracks that may be maps carry these: every other key is as it was.
            parts["lod"] = list(lods)
            parts["map_resolution"] = resolution
            parts["map_libraries"] = library_versions(MAP_LIBRARIES)
        if spec.pieces is not None or spec.breaking is not None:
            # Only objects that ask for pieces carry them: every other key is as it was.
            parts["pieces"] = canonical(spec.pieces, self.digest)
            parts["split"] = True
        return content_key(FRAME_GEOMETRY, parts, self.geometry_libraries)

    # --- breaking (issue 38) ------------------------------------------------------------------------

    def sample_frames(self, index: int) -> list[int]:
        """The scene frames after object ``index``'s break, the first at or after it."""
        breaking = self.scene.objects[index].breaking
        fps = self.scene.render.fps
        first = max(int(math.ceil(breaking.time * fps - 1e-9)), 0)
        return list(range(first, max(first, self.scene.render.frames[1]) + 1))

    def sample_frame(self, index: int, time: float) -> int:
        """The simulated frame that ``time`` shows (held at the last one after the scene's end)."""
        frames = self.sample_frames(index)
        return min(max(int(round(time * self.scene.render.fps)), frames[0]), frames[-1])

    def simulation_key(self, index: int) -> str:
        spec = self.scene.objects[index]
        breaking = spec.breaking
        others = [self._unbroken_key(j, breaking.time) for j in range(len(self.scene.objects)) if j != index]
        return content_key(
            SIMULATION,
            {
                "rest": self._unbroken_key(index, breaking.time),
                "break": canonical(breaking, self.digest),
                "colliders": others,
                "fps": canonical(float(self.scene.render.fps), self.digest),
                "frames": self.sample_frames(index),
            },
            {**self.geometry_libraries, **library_versions(("mujoco",))},
        )

    def rest_frame(self, index: int) -> ObjectFrame:
        """Object ``index`` at its break, split into pieces: what every later frame moves."""
        spec = self.scene.objects[index]
        key = self._unbroken_key(index, spec.breaking.time)
        return self.cache.get_or_compute(FRAME_GEOMETRY.name, key, lambda: rest_frame(self.prepared(index)))

    def simulation(self, index: int) -> BreakMotion:
        """Object ``index``'s falling pieces, simulated once per key (a cached stage)."""
        return self._cached(SIMULATION, self.simulation_key(index), lambda: self._simulate(index))

    def _simulate(self, index: int) -> BreakMotion:
        spec = self.scene.objects[index]
        breaking = spec.breaking
        item = self.prepared(index)
        state = break_state(item)
        moving = moving_pieces(item, state)
        bodies = bodies_of(item, state, moving)
        colliders = []
        for j in range(len(self.scene.objects)):
            if j == index:
                continue
            # As it is at the break, unbroken (through the cache: a frame there may have made it).
            other = self.cache.get_or_compute(
                FRAME_GEOMETRY.name, self._unbroken_key(j, breaking.time), lambda j=j: self._geometry_at(j, breaking.time)
            )
            colliders.append(np.concatenate([other.surface.vertices, other.crack.vertices]))
        fps = float(self.scene.render.fps)
        times = [frame / fps - breaking.time for frame in self.sample_frames(index)]
        motion = simulate(bodies, colliders, breaking.gravity, times, 1.0 / (fps * breaking.substeps))
        centroids = tuple(body.centroid for body in bodies)
        return BreakMotion(moving, centroids, tuple(self.sample_frames(index)), motion)

    def _broken_at(self, index: int, time: float) -> ObjectFrame:
        motion = self.simulation(index)
        return moved(self.rest_frame(index), motion.transforms(self.sample_frame(index, time)))

    def _crack_state(self, index: int, k: int, time: float) -> list[str]:
        start, end = self._window(index, k)
        phase = "before" if time < start else "after" if time > end else canonical(float(time), self.digest)
        return [self.mapping_key(index, k), phase]

    def _window(self, index: int, k: int) -> tuple[float, float]:
        """When crack ``k`` of object ``index`` starts and when it has fully grown (seconds)."""
        memo = ("window", index, k)
        if memo not in self._memo:
            spec = self.scene.objects[index]
            crack = spec.cracks[k]
            template = self.template(crack)
            scale = crack.scale / spec.scale if crack.scale else DEFAULT_SCALE * self.mesh(index).scale
            try:
                timing = crack_timing(template, crack, scale, spec.scale)
            except CrackSetupError as error:
                raise self.scene_problems(f"{self.fields[index]}.cracks[{k}].{error.field}", error.problems) from None
            self._memo[memo] = (float(np.min(timing.start)), float(timing.end_time))
        return self._memo[memo]

    def schedule(self) -> list[CrackWindow]:
        """When each crack of the scene starts and is complete.

        Raises:
            SceneError: a crack's timing or mesh cannot be set up.
        """
        windows = []
        for index, spec in enumerate(self.scene.objects):
            for k, crack in enumerate(spec.cracks):
                start, end = self._window(index, k)
                what = crack.template or (crack.template_file.name if crack.template_file else "?")
                windows.append(CrackWindow(f"{self.fields[index]}.cracks[{k}]", f"{spec.name}, {what}", crack.grows, start, end))
        return windows

    def render_key(self, frame: int, settings: dict[str, Any]) -> str:
        """The key of frame ``frame`` rendered with ``settings`` (overrides, variant, backend)."""
        time = self.scene.frame_time(frame)
        geometry = [self.frame_key(index, time) for index in range(len(self.scene.objects))]
        return content_key(
            RENDER,
            {
                "geometry": geometry,
                "scene": self._scene_without_cracks(),
                "frame": frame,
                "seed": self.scene.frame_seed(frame),
                "settings": canonical(settings, self.digest),
            },
            self.render_libraries,
        )

    def environment_map(self, variant: str, size: tuple[int, int]) -> Any:
        """The scene's environment baked into a ``size`` (width, height) latitude-longitude map
        by the renderer (:func:`pipeline.render.mitsuba_backend.environment_map`), through the
        cache: an export after the first does not bake its sky again."""
        key = content_key(
            ENVIRONMENT_MAP,
            {"environment": canonical(self.scene.environment, self.digest), "size": list(size), "variant": variant},
            self.render_libraries,
        )

        def bake() -> Any:
            from pipeline.render.mitsuba_backend import environment_map

            return environment_map(self.scene.environment, variant, *size)

        return self.cache.get_or_compute(ENVIRONMENT_MAP.name, key, bake)

    def _scene_without_cracks(self) -> Any:
        """The scene, canonical, but for what frame keys carry (crack geometry), once per graph."""
        if ("scene",) not in self._memo:
            objects = [dataclasses.replace(spec, cracks=(), mesh=None) for spec in self.scene.objects]
            rest = dataclasses.replace(self.scene, path=Path(self.scene.name), digest="", text="", objects=tuple(objects))
            self._memo[("scene",)] = canonical(rest, self.digest)
        return self._memo[("scene",)]

    # --- values -----------------------------------------------------------------------------------

    def scene_problems(self, where: str, messages: Any) -> SceneError:
        """``messages`` about field ``where`` as the loader words them: ``<scene>:<line>: <field>: ...``."""
        problems = Problems(str(self.scene.path), self.scene.text or None)
        problems.extend(where, messages)
        return SceneError(problems.items)

    def mesh(self, index: int) -> SurfaceMesh:
        """Object ``index``'s checked mesh, object space.

        Raises:
            SceneError: the mesh file cannot be used, under the object's ``mesh`` field.
        """
        spec = self.scene.objects[index]

        def load() -> SurfaceMesh:
            if spec.mesh is None:
                return primitive_mesh(spec.primitive, spec.size)
            return load_mesh(spec.mesh, spec.repair, "set repair = true on the object").mesh

        try:
            return self._cached(MESH, self.mesh_key(index), load)
        except SceneError:
            raise
        except CrackleError as error:
            raise self.scene_problems(f"{self.fields[index]}.mesh", error.problems) from None

    def template(self, crack: CrackSpec) -> CrackTemplate:
        return self.templates(crack.template, crack.template_file, crack.seed)

    def mapping(self, index: int, k: int) -> GrowingCrack:
        """Crack ``k`` of object ``index`` mapped, swept and timed. The map and the sweep are cached
        without the crack's timing (:meth:`sweep_key`), which is applied afterwards.

        Raises:
            CrackSetupError: as :func:`~pipeline.stages.cracking.prepare_crack`.
        """
        spec = self.scene.objects[index]
        crack = spec.cracks[k]
        untimed = dataclasses.replace(crack, **UNTIMED)
        swept = self._cached(
            MAPPING,
            self.sweep_key(index, k),
            lambda: prepare_crack(
                self.mesh(index), untimed, self.atlas, np.linalg.inv(spec.to_world()), spec.scale, self.template(crack)
            ),
        )
        if untimed == crack:
            return swept
        # The sweep's template is the crack's (depth and width applied): timed as prepare_crack times it.
        return dataclasses.replace(swept, timing=crack_timing(swept.timing.template, crack, swept.scale, spec.scale))

    def _cached(self, stage: Stage, key: str, compute: Any) -> Any:
        memo = (stage.name, key)
        if memo not in self._memo:
            self._memo[memo] = self.cache.get_or_compute(stage.name, key, compute)
        return self._memo[memo]

    def prepared(self, index: int) -> PreparedObject:
        """Object ``index`` with its cracks mapped (what a frame-geometry miss needs)."""
        memo = ("prepared", index)
        if memo not in self._memo:
            self._memo[memo] = self._prepare(index)
        return self._memo[memo]

    def _prepare(self, index: int) -> PreparedObject:
        spec: SceneObject = self.scene.objects[index]
        mesh = self.mesh(index)
        problems: list[str] = []
        cracks = []
        for k in range(len(spec.cracks)):
            try:
                cracks.append(self.mapping(index, k))
            except CrackSetupError as error:
                problems.extend(self.scene_problems(f"{self.fields[index]}.cracks[{k}].{error.field}", error.problems).problems)
        if problems:
            raise SceneError(problems)
        solid = None
        if cracks and self.solids is not None:
            key = self.mesh_key(index)
            if key not in self.solids:
                self.solids[key] = object_solid(mesh)
            solid = self.solids[key]
        return prepared_object(spec, mesh, tuple(cracks), solid)

    def validate(self) -> None:
        """Prepare every object (through the cache); raise every problem at once.

        Raises:
            SceneError: each problem with the scene path and the field that caused it.
        """
        problems: list[str] = []
        for index in range(len(self.scene.objects)):
            try:
                self.prepared(index)
            except SceneError as error:
                problems.extend(error.problems)
        if problems:
            raise SceneError(problems)

    def every_problem(self, first: SceneError) -> SceneError:
        """``first`` (a problem met on the way, e.g. by a render) and every other geometry problem
        of the scene: what ``crackle validate`` would report."""
        problems = list(first.problems)
        try:
            self.validate()
        except SceneError as error:
            problems += [p for p in error.problems if p not in problems]
        return SceneError(problems)

    def removed_shares(self, objects: list[ObjectFrame]) -> dict[int, float]:
        """For each cracked object (by index) of one frame's ``objects``, the share of its volume
        its cracks remove: what ``crackle carve`` warns about, on the scene path too."""
        from pipeline.geometry.surface import signed_volume

        shares = {}
        for index, (spec, posed) in enumerate(zip(self.scene.objects, objects)):
            if not spec.cracks:
                continue
            mesh = self.mesh(index)
            whole = abs(signed_volume(mesh.vertices, mesh.faces)) * abs(float(np.linalg.det(spec.to_world()[:3, :3])))
            # Signed volume adds over faces: the surface and the crack walls together are closed.
            left = sum(signed_volume(part.vertices, part.faces) for part in (posed.surface, posed.crack) if len(part.faces))
            shares[index] = float(1.0 - abs(left) / whole) if whole > 0 else 0.0
        return shares

    def objects_at(self, frame: int) -> list[ObjectFrame]:
        """Every object at frame ``frame``, carved by its cracks as grown then (world space):
        exactly what the renderer receives."""
        return [self.object_at(index, frame) for index in range(len(self.scene.objects))]

    def object_at(self, index: int, frame: int) -> ObjectFrame:
        """Object ``index`` at frame ``frame`` (world space), through the frame-geometry cache."""
        time = self.scene.frame_time(frame)
        key = self.frame_key(index, time)
        last = self._last_frames.get(index)
        if last is not None and last[0] == key:
            return last[1]  # nothing changed since the last frame
        spec = self.scene.objects[index]
        if spec.breaking is not None and time >= spec.breaking.time:
            posed = self.cache.get_or_compute(FRAME_GEOMETRY.name, key, lambda: self._broken_at(index, time))
        else:
            posed = self.cache.get_or_compute(FRAME_GEOMETRY.name, key, lambda: self._geometry_at(index, time))
        self._last_frames[index] = (key, posed)
        return posed

    def _geometry_at(self, index: int, time: float) -> ObjectFrame:
        lods, resolution = self.drawn(index, time)
        if lods is None:
            return object_at(self.prepared(index), time)
        self.prepared(index).last.setdefault("atlas", self.surface_atlas(index))

        def baked(compute):
            return self.cache.get_or_compute(CRACK_MAPS.name, self.maps_key(index, time), compute)

        return object_at(self.prepared(index), time, lods, resolution, baked)

    def maps_key(self, index: int, time: float) -> str:
        """The key of object ``index``'s crack maps at ``time``: what the maps are made of, not
        the camera (a camera move that keeps the choices and the resolution bakes nothing)."""
        spec = self.scene.objects[index]
        lods, resolution = self.drawn(index, time)
        cracks = [self._crack_state(index, k, time) for k in range(len(spec.cracks)) if lods[k] == "maps"]
        parts = {
            "mesh": self.mesh_key(index),
            "cracks": cracks,
            "resolution": resolution,
            "xatlas": library_versions(MAP_LIBRARIES),
        }
        return content_key(CRACK_MAPS, parts, self.geometry_libraries)

    # --- cracks as maps (issue 39) ------------------------------------------------------------------

    def surface_atlas(self, index: int) -> UVAtlas:
        """Object ``index``'s UV atlas, through the stage cache (and handed to its prepared object)."""
        memo = ("uv atlas", index)
        if memo not in self._memo:
            key = content_key(
                UV_ATLAS, {"mesh": self.mesh_key(index), "xatlas": library_versions(MAP_LIBRARIES)}, self.geometry_libraries
            )
            mesh = self.mesh(index)
            self._memo[memo] = self.cache.get_or_compute(UV_ATLAS.name, key, lambda: uv_atlas(mesh.vertices, mesh.faces))
        return self._memo[memo]

    def drawn(self, index: int, time: float) -> tuple[tuple[str, ...] | None, int]:
        """How object ``index``'s cracks are drawn at ``time`` (None: all carved, as ever) and the
        texels per side of its crack maps (:mod:`pipeline.stages.lod`)."""
        spec = self.scene.objects[index]
        if not spec.has_maps:
            return None, DEFAULT_MAP_RESOLUTION
        row = self._lod_row(round(time * self.scene.render.fps))
        return tuple(row[(index, k)] for k in range(len(spec.cracks))), self.map_resolution(index)

    def crack_extents(self) -> dict[tuple[int, int], CrackExtent]:
        """Where each crack of an object that may draw maps is, and how wide (world space)."""
        memo = ("crack extents",)
        if memo not in self._memo:
            self._memo[memo] = {
                (index, k): crack_extent(self.prepared(index).cracks[k].chains, spec.to_world())
                for index, spec in enumerate(self.scene.objects)
                if spec.has_maps
                for k in range(len(spec.cracks))
            }
        return self._memo[memo]

    def _lod_row(self, frame: int) -> dict[tuple[int, int], str]:
        first, last = self.scene.render.frames
        low = min(first, frame)
        memo = ("lod plan", low)
        # The plan runs on from ``low``: a longer one agrees with a shorter on their common frames,
        # so a frame past it plans again to twice as far (not once more per frame).
        planned = self._memo.get(memo)
        if planned is None or frame not in planned:
            end = max(last, frame) if planned is None else max(frame, low + 2 * (max(planned) - low) + 1)
            planned = self._memo[memo] = lod_plan(self.scene, self.crack_extents(), low, end)
        return planned[frame]

    def map_resolution(self, index: int) -> int:
        """Texels per side of object ``index``'s crack maps: fine enough at the nearest frame of
        the scene's range that draws one of its cracks as maps (:func:`pipeline.stages.lod.map_resolution`)."""
        memo = ("map resolution", index)
        if memo not in self._memo:
            spec = self.scene.objects[index]
            first, last = self.scene.render.frames
            frames = {
                n: "maps" if any(self._lod_row(n)[(index, k)] == "maps" for k in range(len(spec.cracks))) else "geometry"
                for n in range(first, last + 1)
            }
            chains = [chain for crack in self.prepared(index).cracks for chain in crack.chains]
            extent = crack_extent(chains, spec.to_world())
            atlas = self.surface_atlas(index)
            mesh = self.mesh(index)
            stretch = world_scale(spec.to_world()) ** 2
            times = {n: self.scene.frame_time(n) for n in frames}
            self._memo[memo] = lod_map_resolution(
                self.scene, frames, extent, float(mesh.face_areas.sum()) * stretch, uv_coverage(atlas), times
            )
        return self._memo[memo]


@dataclass(frozen=True)
class BreakMotion:
    """An object's falling pieces: their ids, centres of mass at the break (world), the frames
    simulated and the simulation (:class:`pipeline.geometry.rigid_bodies.Simulation`)."""

    moving: tuple[int, ...]
    centroids: tuple[np.ndarray, ...]
    frames: tuple[int, ...]
    simulation: Simulation

    def transforms(self, frame: int) -> dict[int, np.ndarray]:
        """Each moving piece's ``(4, 4)`` world transform from the break to ``frame``."""
        k = self.frames.index(frame)
        return {piece: self.simulation.transform(k, b, self.centroids[b]) for b, piece in enumerate(self.moving)}


def checked_scene(
    path: Path,
    atlas: Atlas,
    cache: StageCache,
    geometry: bool = False,
    text: str | None = None,
    templates: TemplateStage | None = None,
) -> Scene:
    """Load a scene the way every command does: all of the file's problems, and with them (or with
    ``geometry``, as ``crackle validate`` asks) the geometry checks of every object that has no
    problem of its own, so one run reports everything, each problem in the same words.

    Args:
        text: the scene's text instead of the file's (an edit not saved yet), read as if it
            were ``path``'s.
        templates: the template stage to use (one an editor keeps: its parsed templates).

    Raises:
        SceneError: every problem, ordered by line.
    """
    if templates is None or templates.cache is not cache:
        templates = TemplateStage(atlas, cache)
    reading = read_scene(path, atlas, templates) if text is None else read_scene_text(text, path, atlas, templates)
    problems = list(reading.problems)
    if reading.checkable is not None and (problems or geometry):
        try:
            SceneGraph(reading.checkable, atlas, cache, reading.fields, templates).validate()
        except SceneError as error:
            problems += [p for p in error.problems if p not in problems]
    if problems:
        raise SceneError(sorted(problems, key=_line_of_problem))
    return reading.scene


def _line_of_problem(problem: str) -> int:
    """The line a ``<file>:<line>: ...`` problem names (problems without one first)."""
    head = problem.split(": ", 1)[0]
    number = head.rsplit(":", 1)[-1]
    return int(number) if number.isdigit() else 0
