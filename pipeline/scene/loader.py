"""Reading and validating scene files (``scenes/*.toml``), version 1.

Every problem is reported at once, each as ``<file>:<line>: <dotted.field>: <message>`` with
did-you-mean hints. Paths inside a scene are relative to the scene file. Defaults (material
colours, refractive indices, ...) are filled in here from :mod:`pipeline.materials`, so the
model a renderer receives is complete. The schema is documented in ``scenes/README.md``.
"""

from __future__ import annotations

import dataclasses
import errno
import functools
import hashlib
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import validation
from pipeline.crack.atlas import Atlas, crack_template
from pipeline.crack.template import CrackTemplate
from pipeline.errors import CrackSetupError
from pipeline.geometry.mesh_files import MAX_MESH_BYTES
from pipeline.geometry.primitives import PRIMITIVE_SIZES, primitive_size_problem
from pipeline.layers import AOVS, LAYERS
from pipeline.materials import KINDS
from pipeline.scene.model import (
    COLOR_SPACE_NAMES,
    DENOISE_QUALITIES,
    ENVIRONMENT_TYPES,
    LIGHT_TYPES,
    LODS,
    NO_IMPACT,
    PRIMITIVES,
    SAMPLERS,
    TEXTURE_KINDS,
    VARIANTS,
    VERSION,
    AreaLight,
    Break,
    Camera,
    CameraKey,
    CrackSpec,
    DirectionalLight,
    Environment,
    Impact,
    Light,
    Material,
    Pieces,
    PieceSelector,
    PointLight,
    Relief,
    RenderSettings,
    Scene,
    SceneError,
    SceneObject,
    SpotLight,
    Texture,
    TimingEdit,
)
from pipeline.scene.schema import SECTIONS
from pipeline.validation import Problems

#: ``(template key or None, template file or None, seed or None) -> CrackTemplate``: how the
#: loader finds a crack's template (raising CrackSetupError as :func:`crack_template` does).
TemplateLookup = Callable[[str | None, Path | None, int | None], CrackTemplate]

# The keys each table may hold come from the schema, which scenes/README.md's tables are written from.
TOP_KEYS = SECTIONS["top"].keys()
RENDER_KEYS = SECTIONS["render"].keys()
CAMERA_KEYS = SECTIONS["camera"].keys()
CAMERA_KEY_KEYS = SECTIONS["camera"].row("keys").inner
ENVIRONMENT_KEYS = {row.name: row.keys for row in SECTIONS["environment"].rows}
LIGHT_KEYS = {row.name: row.keys for row in SECTIONS["lights"].rows}
OBJECT_KEYS = SECTIONS["objects"].keys()
MATERIAL_KEYS = SECTIONS["material"].keys()
TEXTURE_KEYS = SECTIONS["material"].row("texture").inner
RELIEF_KEYS = SECTIONS["material"].row("relief").inner
CRACK_KEYS = SECTIONS["crack"].keys()
EDIT_KEYS = SECTIONS["crack"].row("edits").inner
IMPACT_KEYS = SECTIONS["crack"].row("impact").inner
PIECES_KEYS = SECTIONS["objects"].row("pieces").inner
BREAK_KEYS = SECTIONS["objects"].row("break").inner
SELECTOR_KEYS = ("ids", "smallest", "largest", "containing", "within")
IMPULSE_KEYS = ("point", "strength")
WITHIN_KEYS = ("center", "radius")
#: Full-frame sensor width (mm) for converting f-numbers to aperture radii.
SENSOR_WIDTH_MM = 36.0


@dataclass(frozen=True)
class SceneReading:
    """A scene file read as far as its problems allow.

    Attributes:
        problems: every problem found reading the file (``<file>:<line>: <field>: <message>``).
        scene: the whole scene, when there are no problems.
        checkable: the objects that have no problems of their own, in a scene the geometry checks
            can prepare (a missing environment file must not hide a ray that misses); None when
            no object can be checked.
        fields: ``checkable.objects[i]``'s field in the file (``objects[7]``).
    """

    problems: tuple[str, ...]
    scene: Scene | None
    checkable: Scene | None = None
    fields: tuple[str, ...] = ()


def read_scene(path: Path, atlas: Atlas | None = None, templates: TemplateLookup | None = None) -> SceneReading:
    """Read and validate a scene file, keeping what can still be checked when it has problems.

    Args:
        templates: how a crack's template is found (``crack_template(atlas, ...)`` when None;
            :class:`pipeline.stages.graph.TemplateStage` reads it from the stage cache instead).

    Raises:
        SceneError: the file cannot be read as TOML at all, or is empty.
    """
    path = Path(path)
    try:
        text, document = validation.read_toml(path, "scene")
    except ValueError as error:
        raise SceneError(str(error)) from None
    return _reading(text, document, path, atlas, templates)


def read_scene_text(text: str, path: Path, atlas: Atlas | None = None, templates: TemplateLookup | None = None) -> SceneReading:
    """:func:`read_scene` of ``text`` as if it were the content of ``path`` (relative files resolve
    from its folder, problems name it with the text's line numbers): how ``crackle edit``
    validates an edited scene before it is saved over the file.

    Raises:
        SceneError: ``text`` is not TOML, or is empty.
    """
    path = Path(path)
    try:
        _, document = validation.parse_toml(path, text.encode("utf-8"), "scene")
    except ValueError as error:
        raise SceneError(str(error)) from None
    return _reading(text, document, path, atlas, templates)


def _reading(text: str, document: dict, path: Path, atlas: Atlas | None, templates: TemplateLookup | None) -> SceneReading:
    if not document:
        raise SceneError(f"{path}: the scene is empty; it needs at least `version = {VERSION}`, [camera] and [[objects]]")
    problems = Problems(str(path), text)
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
    lookup = templates or functools.partial(crack_template, atlas or Atlas.default())
    scene, checkable, fields = _scene(document, path, problems, lookup)
    if checkable is not None:
        checkable = dataclasses.replace(checkable, digest=digest, text=text)
    if problems or scene is None:
        return SceneReading(tuple(problems.items or [f"{path}: invalid scene"]), None, checkable, fields)
    return SceneReading((), dataclasses.replace(scene, digest=digest, text=text), checkable, fields)


def load_scene(path: Path, atlas: Atlas | None = None) -> Scene:
    """Read and validate a scene file; every problem of the file is reported at once (the geometry
    checks are :func:`pipeline.stages.graph.checked_scene`'s).

    Raises:
        SceneError: unreadable, not TOML, empty, or invalid; each line starts with the file's path.
    """
    reading = read_scene(path, atlas)
    if reading.scene is None:
        raise SceneError(reading.problems)
    return reading.scene


def scene_from_document(document: dict, path: Path, atlas: Atlas | None = None, origin: str | None = None) -> Scene:
    """Validate a scene document (a parsed, possibly edited, scene file) as if it were ``path``:
    relative files resolve from ``path``'s folder; problems name ``path`` and ``origin`` (e.g. the
    wedge variation that made the document).

    Raises:
        SceneError: as :func:`load_scene`.
    """
    import tomli_w

    path = Path(path)
    text = tomli_w.dumps(document)
    # No text for line numbers: the edited document's lines are not the file's.
    problems = Problems(f"{path} ({origin})" if origin else str(path))
    scene, _, _ = _scene(document, path, problems, functools.partial(crack_template, atlas or Atlas.default()))
    if problems or scene is None:
        raise SceneError(problems.items or [f"{path}: invalid scene"])
    return dataclasses.replace(scene, digest=hashlib.sha256(text.encode("utf-8")).hexdigest()[:16])


def _scene(
    document: dict, path: Path, problems: Problems, templates: TemplateLookup
) -> tuple[Scene | None, Scene | None, tuple[str, ...]]:
    """The scene (None when it has problems), the part of it the geometry checks can still
    prepare, and that part's objects' fields (see :class:`SceneReading`)."""
    problems.unknown("", document, TOP_KEYS)
    version = document.get("version")
    if not validation.is_int(version) or version != VERSION:
        problems.add("version", f"must be {VERSION} (the only scene version this crackle reads), got {validation.shown(version)}")
    seed = validation.get(problems, "", document, "seed", validation.integer, 0, minimum=0)
    name = validation.get(
        problems,
        "",
        document,
        "name",
        validation.string,
        path.stem,
        pattern=r"[A-Za-z0-9][A-Za-z0-9_-]*",
        hint="letters, digits, '-' or '_'",
        max_length=100,
    )
    render = _render(document.get("render", {}), problems)
    camera = _camera(document.get("camera"), problems)
    environment = _environment(document.get("environment", {}), path, problems)
    lights = _lights(document.get("lights", []), problems)
    placed = _objects(document.get("objects"), path, problems, templates)
    objects = tuple(item for _, item, _ in placed) if placed is not None else None
    # What the geometry checks can prepare whatever else is wrong: the objects without problems.
    sound = [(k, item) for k, item, clean in placed or [] if clean]
    checkable = (
        Scene(
            path,
            name,
            seed,
            render or RenderSettings(),
            Camera(40.0, (CameraKey(0.0, (0.0, -1.0, 0.0), (0.0, 0.0, 0.0)),)),
            environment or Environment(),
            lights,
            tuple(item for _, item in sound),
        )
        if sound
        else None
    )
    fields = tuple(f"objects[{k}]" for k, _ in sound)
    if render is None or camera is None or objects is None or environment is None:
        return None, checkable, fields
    problem = camera_path_problem(camera, render.frames, render.fps)
    if problem:
        problems.add("camera.keys", problem)
    return Scene(path, name, seed, render, camera, environment, lights, objects), checkable, fields


def camera_path_problem(camera: Camera, frames: tuple[int, int], fps: float) -> str | None:
    """Why the camera, interpolated between its keys, cannot frame some rendered frame (None when
    it can): the origin passing through the target, or ``up`` along the view or flipping through
    zero. Each key may be valid and the path between them not (a blank frame, exit 0, before)."""
    keys = camera.keys
    if len(keys) < 2:
        return None
    count = frames[1] - frames[0] + 1
    numbers = np.arange(frames[0], frames[1] + 1) if count <= 100_000 else np.linspace(frames[0], frames[1], 100_000)
    times = numbers / fps
    key_times = np.array([k.time for k in keys])
    segment = np.clip(np.searchsorted(key_times, times, side="left"), 1, len(keys) - 1)
    a, b = segment - 1, segment
    span = key_times[b] - key_times[a]
    s = np.clip((times - key_times[a]) / np.where(span > 0, span, 1.0), 0.0, 1.0)[:, None]
    origin, target, up = (np.array([getattr(k, name) for k in keys], dtype=np.float64) for name in ("origin", "target", "up"))

    def mix(values: np.ndarray) -> np.ndarray:
        return values[a] + s * (values[b] - values[a])

    view = mix(target) - mix(origin)
    length = np.linalg.norm(view, axis=1)
    size = max(float(np.abs(origin).max()), float(np.abs(target).max()), 1.0)
    bad = np.flatnonzero(length <= 1e-9 * size)
    if len(bad):
        frame = int(numbers[bad[0]])
        return f"at frame {frame} (t = {times[bad[0]]:.4g} s) the interpolated camera sits on its target; move a key"
    ups = mix(up)
    side = np.linalg.norm(np.cross(ups, view / length[:, None]), axis=1)
    bad = np.flatnonzero(side <= 1e-6 * np.maximum(np.linalg.norm(ups, axis=1), 1e-300))
    if len(bad):
        frame = int(numbers[bad[0]])
        return (
            f"at frame {frame} (t = {times[bad[0]]:.4g} s) the interpolated up vector is zero or along the view "
            "(it flips sign between keys, or the view turns onto it); give keys whose up stays on one side"
        )
    return None


#: Most film values (pixels x channels) a frame may need: Dr.Jit indexes arrays with 32-bit
#: integers, and 16384 x 16384 with every layer (13 channels) crashed it after 55 s and 5 GB.
MAX_FILM_VALUES = 2**30


def film_problem(width: int, height: int, aovs: Any) -> str | None:
    """Why a film of ``width x height`` with ``aovs`` cannot be rendered (None when it can)."""
    names = [a for a in aovs if a in LAYERS] if isinstance(aovs, list) else []
    channels = 5 + sum(len(LAYERS[a].channels) for a in names)  # RGBA and the filter weight, then the AOVs
    values = width * height * channels
    if values > MAX_FILM_VALUES:
        largest = int((MAX_FILM_VALUES / channels) ** 0.5)
        return (
            f"{width} x {height} pixels with {channels} channels is {values:,} film values, more than the renderer "
            f"can allocate ({MAX_FILM_VALUES:,}); render at most about {largest} x {largest}, or fewer AOVs"
        )
    return None


def _render(value: Any, problems: Problems) -> RenderSettings | None:
    table = validation.table(problems, "render", value)
    if table is None:
        return None
    problems.unknown("render", table, RENDER_KEYS)
    defaults = RenderSettings()
    resolution = table.get("resolution", list(defaults.resolution))
    if not (
        isinstance(resolution, list) and len(resolution) == 2 and all(validation.is_int(r) and 0 < r <= 16384 for r in resolution)
    ):
        problems.add(
            "render.resolution", f"must be [width, height], whole numbers in 1..16384, got {validation.shown(resolution)}"
        )
        resolution = list(defaults.resolution)
    spp = validation.get(problems, "render", table, "spp", validation.integer, defaults.spp, minimum=1)
    depth = validation.get(problems, "render", table, "max_depth", validation.integer, defaults.max_depth, minimum=1)
    frames = table.get("frames", list(defaults.frames))
    if not (
        isinstance(frames, list)
        and len(frames) == 2
        and all(validation.is_int(f) for f in frames)
        and 0 <= frames[0] <= frames[1]
    ):
        problems.add("render.frames", f"must be [first, last] with 0 <= first <= last, got {validation.shown(frames)}")
        frames = list(defaults.frames)
    problem = validation.frame_range_problem(frames[0], frames[1])
    if problem:
        problems.add("render.frames", problem)
        frames = list(defaults.frames)
    fps = validation.get(problems, "render", table, "fps", validation.number, defaults.fps, above=0)
    variant = validation.get(
        problems, "render", table, "variant", validation.choice, defaults.variant, choices=VARIANTS, what="variant"
    )
    aovs = table.get("aovs", list(defaults.aovs))
    if not isinstance(aovs, list) or not all(isinstance(a, str) for a in aovs):
        problems.add("render.aovs", f"must be a list of names from {', '.join(AOVS)}")
        aovs = list(defaults.aovs)
    for aov in aovs:
        if aov not in AOVS:
            problems.add("render.aovs", f"unknown AOV {aov!r}{validation.did_you_mean(aov, AOVS)}; known: {', '.join(AOVS)}")
    sampler = validation.get(
        problems, "render", table, "sampler", validation.choice, defaults.sampler, choices=SAMPLERS, what="sampler"
    )
    denoise = validation.get(problems, "render", table, "denoise", validation.boolean, defaults.denoise)
    quality = validation.get(
        problems,
        "render",
        table,
        "denoise_quality",
        validation.choice,
        defaults.denoise_quality,
        choices=DENOISE_QUALITIES,
        what="denoiser quality",
    )
    clamp = validation.get(problems, "render", table, "clamp", validation.number, 0.0, minimum=0)
    guide_spp = validation.get(problems, "render", table, "guide_spp", validation.integer, defaults.guide_spp, minimum=0)
    if guide_spp > spp:
        problems.add(
            "render.guide_spp",
            f"{guide_spp} is more than spp = {spp}: the auxiliary layers take at most the beauty's samples; "
            "give at most spp, or 0 for the default (a quarter of spp, at least 4)",
        )
        guide_spp = defaults.guide_spp
    color_space = validation.get(
        problems,
        "render",
        table,
        "color_space",
        validation.choice,
        defaults.color_space,
        choices=COLOR_SPACE_NAMES,
        what="colour space",
    )
    lod_pixels = validation.get(problems, "render", table, "lod_pixels", validation.number, defaults.lod_pixels, above=0)
    problem = film_problem(resolution[0], resolution[1], aovs)
    if problem:
        problems.add("render.resolution", problem)
    return RenderSettings(
        (resolution[0], resolution[1]),
        spp,
        depth,
        (frames[0], frames[1]),
        float(fps),
        variant,
        tuple(a for a in AOVS if a in aovs),
        sampler,
        denoise,
        quality,
        clamp,
        guide_spp,
        color_space,
        float(lod_pixels),
    )


def _camera(value: Any, problems: Problems) -> Camera | None:
    if not isinstance(value, dict):
        problems.add("camera", "needs a [camera] table with fov and keys = [{ time, origin, target, up }]")
        return None
    problems.unknown("camera", value, CAMERA_KEYS)
    fov = validation.get(problems, "camera", value, "fov", validation.number, 40.0, minimum=0.01, below=180)
    sensor = validation.get(problems, "camera", value, "sensor_width", validation.number, SENSOR_WIDTH_MM, above=0)
    keys = value.get("keys")
    if not isinstance(keys, list) or not keys:
        problems.add("camera.keys", "needs at least one key { time = 0.0, origin = [x, y, z], target = [x, y, z] }")
        return None
    # Lens settings given on the camera hold for every key; a key may override them.
    lens_defaults = {k: value[k] for k in ("aperture_radius", "f_number", "focus_distance", "focus_point") if k in value}
    parsed: list[CameraKey] = []
    for k, key in enumerate(keys):
        where = f"camera.keys[{k}]"
        if not isinstance(key, dict):
            problems.add(where, f"must be a table {{ time, origin, target, up }}, got {validation.shown(key)}")
            continue
        problems.unknown(where, key, CAMERA_KEY_KEYS)
        time = validation.get(problems, where, key, "time", validation.number, 0.0)
        origin = validation.vector(problems, f"{where}.origin", key.get("origin"))
        target = validation.vector(problems, f"{where}.target", key.get("target"))
        up = validation.vector(problems, f"{where}.up", key.get("up", [0.0, 0.0, 1.0]), nonzero=True)
        if origin and target and np.allclose(origin, target):
            problems.add(f"{where}.target", "must differ from origin (the camera looks from origin towards target)")
            continue
        if (
            origin
            and target
            and up
            and np.linalg.norm(np.cross(np.subtract(target, origin), up)) < 1e-9 * np.linalg.norm(np.subtract(target, origin))
        ):
            problems.add(f"{where}.up", "must not be parallel to the viewing direction")
            continue
        if not (origin and target and up):
            continue
        lens = {
            **lens_defaults,
            **{n: key[n] for n in ("aperture_radius", "f_number", "focus_distance", "focus_point") if n in key},
        }
        aperture, focus = _lens(problems, where if any(n in key for n in lens) else "camera", lens, origin, target, fov, sensor)
        parsed.append(CameraKey(float(time), origin, target, up, aperture, focus))
    times = [key.time for key in parsed]
    if any(b <= a for a, b in zip(times, times[1:])):
        problems.add("camera.keys", f"key times must increase, got {times}")
    return Camera(float(fov), tuple(parsed)) if parsed else None


def _lens(
    problems: Problems, where: str, lens: dict, origin: tuple, target: tuple, fov: float, sensor_mm: float
) -> tuple[float, float]:
    """Aperture radius and focus distance (world units) of one key from its lens settings."""
    view = np.subtract(target, origin)
    distance = float(np.linalg.norm(view))
    if "aperture_radius" in lens and "f_number" in lens:
        problems.add(f"{where}.f_number", "give aperture_radius or f_number, not both")
    aperture = 0.0
    if "aperture_radius" in lens:
        aperture = validation.number(problems, f"{where}.aperture_radius", lens["aperture_radius"], minimum=0) or 0.0
    elif "f_number" in lens:
        f_number = validation.number(problems, f"{where}.f_number", lens["f_number"], above=0)
        if f_number:
            # Focal length of a sensor_width-wide sensor seeing fov degrees, in metres (world units).
            focal = 0.5 * sensor_mm / math.tan(math.radians(0.5 * fov)) / 1000.0
            aperture = focal / (2.0 * f_number)
    if "focus_distance" in lens and "focus_point" in lens:
        problems.add(f"{where}.focus_point", "give focus_distance or focus_point, not both")
    focus = distance
    if "focus_distance" in lens:
        focus = validation.number(problems, f"{where}.focus_distance", lens["focus_distance"], above=0) or distance
    elif "focus_point" in lens:
        point = validation.vector(problems, f"{where}.focus_point", lens["focus_point"])
        if point:
            # The plane in focus passes through the point: its distance along the viewing axis.
            along = float(np.dot(np.subtract(point, origin), view / distance))
            if along <= 0:
                problems.add(f"{where}.focus_point", "lies behind the camera; give a point in front of it")
            else:
                focus = along
    return aperture, focus


def _environment(value: Any, path: Path, problems: Problems) -> Environment | None:
    table = validation.table(problems, "environment", value, '{ type = "constant", radiance = 0.5 }')
    if table is None:
        return None
    kind = validation.get(
        problems, "environment", table, "type", validation.choice, "constant", choices=ENVIRONMENT_TYPES, what="environment type"
    )
    problems.unknown("environment", table, ENVIRONMENT_KEYS[kind])
    defaults = Environment()
    if kind == "constant":
        radiance = validation.get(problems, "environment", table, "radiance", validation.colour, defaults.radiance)
        return Environment("constant", radiance=radiance)
    if kind == "envmap":
        file = _file(problems, "environment.file", table.get("file"), path, (".exr", ".hdr"), "an HDR image (.exr or .hdr)")
        rotation = validation.get(problems, "environment", table, "rotation", validation.number, 0.0)
        strength = validation.get(problems, "environment", table, "strength", validation.number, 1.0, minimum=0)
        return Environment("envmap", file=file, rotation=rotation, strength=strength)
    sun = validation.get(problems, "environment", table, "sun_direction", validation.vector, defaults.sun_direction, nonzero=True)
    return Environment(
        "sunsky",
        sun_direction=tuple(float(c) for c in np.asarray(sun) / np.linalg.norm(sun)),
        turbidity=validation.get(
            problems, "environment", table, "turbidity", validation.number, defaults.turbidity, minimum=1, maximum=10
        ),
        sun_scale=validation.get(problems, "environment", table, "sun_scale", validation.number, 1.0, minimum=0),
        sky_scale=validation.get(problems, "environment", table, "sky_scale", validation.number, 1.0, minimum=0),
        albedo=validation.get(problems, "environment", table, "albedo", validation.number, defaults.albedo, minimum=0, maximum=1),
    )


def _file(problems: Problems, where: str, value: Any, scene_path: Path, suffixes: tuple[str, ...], what: str) -> Path | None:
    """An existing image file relative to the scene file, with one of ``suffixes``: a regular file
    whose header the renderer can honour (:func:`pipeline.validation.image_problem`)."""
    if not isinstance(value, str) or not value:
        problems.add(where, f"must be the path of {what}, relative to the scene file; got {validation.shown(value)}")
        return None
    file = _scene_relative(scene_path, value)
    if file.suffix.lower() not in suffixes:
        problems.add(where, f"{validation.shown(value)} is not {what}; use a file ending in {', '.join(suffixes)}")
        return None
    if not _exists(file):
        problems.add(where, f"no file at {validation.shown(str(file), 200)} (paths are relative to the scene file)")
        return None
    problem = validation.image_problem(file)
    if problem:
        problems.add(where, f"{validation.shown(str(file), 200)}: {problem}")
        return None
    return file


def _scene_relative(scene_path: Path, value: str) -> Path:
    """``value`` relative to the scene's folder, made absolute (no symlinks resolved: a name too
    long for the file system is then reported by the checks that read it, not raised here)."""
    return Path(os.path.normpath(os.path.join(os.path.abspath(scene_path.parent), value)))


def _exists(path: Path) -> bool:
    """Whether anything is at ``path``; False for a name the file system cannot hold."""
    try:
        os.stat(path)
    except OSError as error:
        # Only "nothing there" is missing; any other failure (a name too long) is told by the reader.
        return error.errno not in (errno.ENOENT, errno.ENOTDIR)
    return True


def _lights(value: Any, problems: Problems) -> tuple[Light, ...]:
    items = validation.table_list(problems, "lights", value, "lights")
    if items is None:
        return ()
    lights: list[Light] = []
    for k, item in enumerate(items):
        if item is None:
            continue
        where = f"lights[{k}]"
        kind = validation.choice(problems, f"{where}.type", item.get("type"), LIGHT_TYPES, "light")
        if kind is None:
            continue
        problems.unknown(where, item, LIGHT_KEYS[kind])
        light = _light(problems, where, kind, item)
        if light is not None:
            lights.append(light)
    return tuple(lights)


def _light(problems: Problems, where: str, kind: str, item: dict) -> Light | None:
    def need(key: str, reader: Any, **options: Any) -> Any:
        if key not in item:
            problems.add(f"{where}.{key}", f"a {kind} light needs {key}")
            return None
        return reader(problems, f"{where}.{key}", item[key], **options)

    if kind == "directional":
        direction = need("direction", validation.vector, nonzero=True)
        power = validation.get(problems, where, item, "irradiance", validation.colour, (1.0, 1.0, 1.0))
        return DirectionalLight(direction, power) if direction else None
    if kind == "point":
        position = need("position", validation.vector)
        power = validation.get(problems, where, item, "intensity", validation.colour, (1.0, 1.0, 1.0))
        return PointLight(position, power) if position else None
    position = need("position", validation.vector)
    if kind == "spot":
        target = need("target", validation.vector)
        power = validation.get(problems, where, item, "intensity", validation.colour, (1.0, 1.0, 1.0))
        cutoff = validation.get(problems, where, item, "cutoff_angle", validation.number, 30.0, above=0, maximum=90)
        beam = validation.get(problems, where, item, "beam_width", validation.number, min(20.0, cutoff), above=0, maximum=90)
        if beam > cutoff:
            problems.add(f"{where}.beam_width", f"must not exceed cutoff_angle ({cutoff:g}), got {beam:g}")
        if position and target and np.allclose(position, target):
            problems.add(f"{where}.target", "must differ from position (the spot points from position at target)")
            return None
        return SpotLight(position, target, power, cutoff, beam) if position and target else None
    radiance = validation.get(problems, where, item, "radiance", validation.colour, (1.0, 1.0, 1.0))
    if kind == "sphere":
        radius = need("radius", validation.number, above=0)
        return AreaLight("sphere", position, position, (radius,), radiance) if position and radius else None
    target = need("target", validation.vector)
    two_sided = validation.get(problems, where, item, "two_sided", validation.boolean, False)
    if position and target and np.allclose(position, target):
        problems.add(f"{where}.target", f"must differ from position (the {kind} faces from position towards target)")
        return None
    if kind == "rectangle":
        size = need("size", validation.vector, size=2)
        if size and min(size) <= 0:
            problems.add(f"{where}.size", f"must be [width, height] > 0, got {list(size)}")
            size = None
    else:
        radius = need("radius", validation.number, above=0)
        size = (radius,) if radius else None
    if position and target and size:
        return AreaLight(kind, position, target, size, radiance, two_sided)
    return None


def _material(problems: Problems, where: str, value: Any, scene_path: Path) -> Material | None:
    if isinstance(value, str):
        value = {"type": value}
    if not isinstance(value, dict):
        problems.add(where, f"must be a material name ({', '.join(KINDS)}) or a table, got {validation.shown(value)}")
        return None
    problems.unknown(where, value, MATERIAL_KEYS)
    kind_name = validation.choice(problems, f"{where}.type" if "type" in value else where, value.get("type"), KINDS, "material")
    if kind_name is None:
        return None
    kind = KINDS[kind_name]
    color = validation.get(problems, where, value, "color", validation.colour, kind.color, maximum=1.0)
    roughness = validation.get(problems, where, value, "roughness", validation.number, None, above=0, maximum=1)
    frosted = validation.get(problems, where, value, "frosted", validation.boolean, False)
    dielectric = kind.family == "dielectric"
    if frosted and not dielectric:
        problems.add(f"{where}.frosted", f"only glass and ice can be frosted; {kind_name} cannot (use roughness)")
    if roughness is None:
        roughness = kind.frosted_roughness if (frosted and dielectric) else kind.roughness
    ior = validation.get(problems, where, value, "ior", validation.number, kind.ior, minimum=1, maximum=4)
    if "ior" in value and kind.ior is None:
        problems.add(f"{where}.ior", f"{kind_name} has no refractive index; remove ior")
    tint = validation.get(problems, where, value, "tint", validation.colour, None, maximum=1.0)
    if tint is not None and not dielectric:
        problems.add(f"{where}.tint", f"only glass and ice absorb light inside; {kind_name} cannot be tinted (use color)")
        tint = None
    if tint is not None and min(tint) <= 0:
        problems.add(f"{where}.tint", f"every channel must be > 0 (0 would absorb all light), got {list(tint)}")
        tint = None
    distance = validation.get(problems, where, value, "tint_distance", validation.number, 1.0, above=0)
    texture = None
    if "texture" in value and dielectric:
        problems.add(f"{where}.texture", f"{kind_name} is clear and takes no colour texture; remove texture (tint colours it)")
    elif "texture" in value:
        texture = _texture(problems, f"{where}.texture", value["texture"], scene_path)
    elif kind.texture:
        texture = Texture(kind.texture)
    two_sided = validation.get(problems, where, value, "two_sided", validation.boolean, False)
    if two_sided and dielectric:
        problems.add(f"{where}.two_sided", f"{kind_name} lets light through both sides already; remove two_sided")
        two_sided = False
    relief = _relief(problems, f"{where}.relief", value.get("relief", kind.relief > 0), kind.relief)
    scatter = validation.get(problems, where, value, "scatter", validation.number, None, above=0)
    if scatter is not None and not dielectric:
        problems.add(f"{where}.scatter", f"only glass and ice scatter light inside; {kind_name} is opaque (remove scatter)")
        scatter = None
    return Material(kind_name, color, roughness, ior, tint, distance, texture, two_sided, relief, scatter)


def _relief(problems: Problems, where: str, value: Any, strength: float) -> Relief | None:
    """A material's ``relief``: true (the material's own), false, or ``{ scale, strength, seed,
    resolution }``."""
    if value is False:
        return None
    if value is True:
        value = {}
    table = validation.table(problems, where, value, "true, false or { scale, strength, seed, resolution }")
    if table is None:
        return None
    problems.unknown(where, table, RELIEF_KEYS)
    base = Relief()
    return Relief(
        validation.get(problems, where, table, "scale", validation.number, base.scale, above=0),
        validation.get(problems, where, table, "strength", validation.number, strength or base.strength, above=0, maximum=1),
        validation.get(problems, where, table, "seed", validation.integer, base.seed, minimum=0),
        validation.get(problems, where, table, "resolution", validation.integer, base.resolution, minimum=16, maximum=4096),
    )


def _texture(problems: Problems, where: str, value: Any, scene_path: Path) -> Texture | None:
    if isinstance(value, str):
        value = {"type": value} if value in TEXTURE_KINDS else {"type": "file", "file": value}
    table = validation.table(
        problems, where, value, '"marble", "wood", "chessboard", a file name, or { type, file, scale, seed }'
    )
    if table is None:
        return None
    problems.unknown(where, table, TEXTURE_KEYS)
    kind = validation.choice(
        problems, f"{where}.type", table.get("type", "file" if "file" in table else None), TEXTURE_KINDS, "texture"
    )
    if kind is None:
        return None
    file = None
    if kind == "file":
        file = _file(
            problems,
            f"{where}.file",
            table.get("file"),
            scene_path,
            (".png", ".jpg", ".jpeg", ".exr"),
            "an image (.png, .jpg or .exr)",
        )
        if file is None:
            return None
    elif "file" in table:
        problems.add(f"{where}.file", f'a {kind} texture is made by crackle; remove file (or use type = "file")')
    scale = validation.get(problems, where, table, "scale", validation.number, 1.0, above=0)
    seed = validation.get(problems, where, table, "seed", validation.integer, 0, minimum=0)
    resolution = validation.get(problems, where, table, "resolution", validation.integer, 512, minimum=16, maximum=4096)
    return Texture(kind, file, scale, seed, resolution)


def _objects(value: Any, path: Path, problems: Problems, templates: TemplateLookup) -> list[tuple[int, SceneObject, bool]] | None:
    """Each object that could be built: its index in the file, the object, and whether it had no
    problem of its own."""
    if not isinstance(value, list) or not value:
        problems.add("objects", "needs at least one [[objects]] table")
        return None
    objects = []
    names: set[str] = set()
    for k, item in enumerate(value):
        where = f"objects[{k}]"
        before = len(problems.items)
        if not isinstance(item, dict):
            problems.add(where, f"must be a table, got {validation.shown(item)}")
            continue
        problems.unknown(where, item, OBJECT_KEYS)
        name = validation.get(
            problems,
            where,
            item,
            "name",
            validation.string,
            f"object{k}",
            pattern=r"[A-Za-z][A-Za-z0-9_]*",
            hint="a name starting with a letter, of letters, digits or '_'",
            max_length=64,
        )
        if name in names:
            problems.add(f"{where}.name", f"{name!r} is used by an earlier object; names must be unique")
        names.add(name)
        mesh, primitive = item.get("mesh"), item.get("primitive")
        mesh_path = None
        if (mesh is None) == (primitive is None):
            problems.add(where, 'give exactly one of mesh = "file" or primitive = "' + "|".join(PRIMITIVES) + '"')
        elif mesh is not None:
            if not isinstance(mesh, str):
                problems.add(f"{where}.mesh", f"must be a file path (relative to the scene file), got {validation.shown(mesh)}")
            else:
                mesh_path = _scene_relative(path, mesh)
                if not _exists(mesh_path):
                    problems.add(
                        f"{where}.mesh",
                        f"no mesh file at {validation.shown(str(mesh_path), 200)} (paths are relative to the scene file)",
                    )
                    mesh_path = None
                else:
                    problem = validation.input_problem(mesh_path, MAX_MESH_BYTES, "mesh")
                    if problem:
                        problems.add(f"{where}.mesh", f"{validation.shown(str(mesh_path), 200)}: {problem}")
                        mesh_path = None
        else:
            primitive = validation.choice(problems, f"{where}.primitive", primitive, PRIMITIVES, "primitive")
        size = item.get("size", [])
        if not (isinstance(size, list) and all(validation.is_number(s) and s > 0 for s in size)):
            problems.add(f"{where}.size", f"must be a list of numbers > 0, got {validation.shown(size)}")
            size = []
        elif primitive in PRIMITIVE_SIZES:
            problem = primitive_size_problem(primitive, tuple(float(s) for s in size))
            if problem:
                problems.add(f"{where}.size", problem)
        elif mesh is not None and size:
            problems.add(f"{where}.size", "only primitives take a size; scale a mesh with scale")
        translate = validation.get(problems, where, item, "translate", validation.vector, (0.0, 0.0, 0.0))
        rotate = validation.get(problems, where, item, "rotate", validation.vector, (0.0, 0.0, 0.0))
        scale = validation.get(problems, where, item, "scale", validation.number, 1.0, above=0)
        material = _material(problems, f"{where}.material", item.get("material", "diffuse"), path)
        crack_material = material
        if "crack_material" in item:
            crack_material = _material(problems, f"{where}.crack_material", item["crack_material"], path)
        smooth = validation.get(problems, where, item, "smooth", validation.boolean, True)
        crease = validation.get(problems, where, item, "crease_angle", validation.number, 40.0, minimum=0, maximum=180)
        repair = validation.get(problems, where, item, "repair", validation.boolean, False)
        if repair and mesh is None:
            problems.add(f"{where}.repair", "only a mesh file can be repaired; a primitive is closed already (remove repair)")
        cracks = _cracks(item.get("cracks", []), f"{where}.cracks", path, problems, templates)
        pieces = _pieces(problems, f"{where}.pieces", item["pieces"]) if "pieces" in item else None
        breaking = _break(problems, f"{where}.break", item["break"]) if "break" in item else None
        if (pieces is not None or breaking is not None) and not cracks:
            problems.add(
                f"{where}.{'pieces' if pieces is not None else 'break'}",
                "the object has no crack to split it; add [[objects.cracks]]",
            )
        if pieces is not None or breaking is not None:
            for c, crack in enumerate(cracks):
                if crack.lod != "geometry":
                    problems.add(
                        f"{where}.cracks[{c}].lod",
                        f"{crack.lod!r}: an object in pieces (pieces or break) is split by its carved cracks; "
                        'remove lod (or give "geometry"), or remove pieces and break',
                    )
        if material and crack_material:
            objects.append(
                (
                    k,
                    SceneObject(
                        name,
                        mesh_path,
                        primitive if mesh is None else None,
                        tuple(float(s) for s in size),
                        translate,
                        rotate,
                        float(scale),
                        material,
                        crack_material,
                        cracks,
                        smooth,
                        crease,
                        bool(repair),
                        pieces,
                        breaking,
                    ),
                    len(problems.items) == before,
                )
            )
    return objects


def _cracks(items: Any, where: str, path: Path, problems: Problems, templates: TemplateLookup) -> tuple[CrackSpec, ...]:
    if not isinstance(items, list):
        problems.add(where, f"must be a list of [[objects.cracks]] tables, got {validation.shown(items)}")
        return ()
    cracks = []
    for k, item in enumerate(items):
        at_where = f"{where}[{k}]"
        if not isinstance(item, dict):
            problems.add(at_where, f"must be a table, got {validation.shown(item)}")
            continue
        problems.unknown(at_where, item, CRACK_KEYS)
        template, template_file = item.get("template"), item.get("template_file")
        seed = validation.get(problems, at_where, item, "seed", validation.integer, None, minimum=0)
        node_count = None
        file_path = None
        if (template is None) == (template_file is None):
            problems.add(at_where, 'give exactly one of template = "material/name" or template_file = "file.toml"')
        else:
            if template_file is not None:
                file_path = _scene_relative(path, str(template_file))
            try:
                # The template as it will render (re-synthesized when seeded): edits are checked
                # against its nodes, not the stored template's.
                node_count = templates(template, file_path, seed).pattern.node_count
            except CrackSetupError as error:
                problems.extend(f"{at_where}.{error.field}", error.problems)
        at, ray = item.get("at"), item.get("ray")
        if (at is None) == (ray is None):
            problems.add(at_where, "give exactly one anchor: at = [x, y, z] on the surface or ray = [ox, oy, oz, dx, dy, dz]")
        at = validation.vector(problems, f"{at_where}.at", at) if at is not None else None
        ray = validation.vector(problems, f"{at_where}.ray", ray, 6) if ray is not None else None
        if ray and not any(ray[3:]):
            problems.add(
                f"{at_where}.ray",
                f"its direction {list(ray[3:])} is zero: give [ox, oy, oz, dx, dy, dz] with a direction towards the object",
            )
            ray = None
        toward = validation.vector(problems, f"{at_where}.toward", item.get("toward"), nonzero=True)
        values: dict[str, Any] = {}
        for key in ("scale", "depth", "width", "speed", "duration", "growth_time"):
            values[key] = validation.get(problems, at_where, item, key, validation.number, None, above=0)
        if values["speed"] is not None and values["duration"] is not None:
            problems.add(
                f"{at_where}.duration",
                "give speed or duration, not both (duration sets the speed: the farthest "
                "node is reached duration seconds after start_time)",
            )
        start_time = validation.get(problems, at_where, item, "start_time", validation.number, None)
        carrier = validation.get(problems, at_where, item, "carrier", validation.boolean, False)
        impact = _impact(problems, f"{at_where}.impact", item.get("impact", True))
        lod = validation.get(problems, at_where, item, "lod", validation.choice, "geometry", choices=LODS, what="level of detail")
        edits = []
        edit_items = item.get("edits", [])
        if not isinstance(edit_items, list):
            problems.add(
                f"{at_where}.edits",
                f"must be a list of {{ node, delay, growth_scale }} tables, got {validation.shown(edit_items)}",
            )
            edit_items = []
        for e, edit in enumerate(edit_items):
            edit_where = f"{at_where}.edits[{e}]"
            if not isinstance(edit, dict):
                problems.add(edit_where, "must be a table { node, delay, growth_scale }")
                continue
            problems.unknown(edit_where, edit, EDIT_KEYS)
            node = edit.get("node")
            if not (validation.is_int(node) and node >= 0 and (node_count is None or node < node_count)):
                limit = f"0..{node_count - 1}" if node_count else "a node index"
                problems.add(f"{edit_where}.node", f"must be a node of the template ({limit}), got {validation.shown(node)}")
                continue
            delay = validation.get(problems, edit_where, edit, "delay", validation.number, None)
            growth = validation.get(problems, edit_where, edit, "growth_scale", validation.number, None, above=0)
            edits.append(TimingEdit(node, 0.0 if delay is None else delay, 1.0 if growth is None else growth))
        if toward and (at or ray) and (template or template_file):
            cracks.append(
                CrackSpec(
                    template,
                    file_path,
                    at,
                    ray,
                    toward,
                    values["scale"],
                    seed,
                    values["speed"],
                    values["growth_time"],
                    None if start_time is None else float(start_time),
                    carrier,
                    tuple(edits),
                    values["depth"],
                    values["width"],
                    duration=values["duration"],
                    impact=impact,
                    lod=lod,
                )
            )
    return tuple(cracks)


def _selector(problems: Problems, where: str, value: Any, every: bool = False) -> PieceSelector | None:
    """Pieces named by a list of ids or ``{ ids, smallest, largest, containing, within }``
    (``"all"`` where ``every``)."""
    if every and value == "all":
        return PieceSelector(every=True)
    if isinstance(value, list):
        value = {"ids": value}
    shape = "[ids], { ids, smallest, largest, containing, within }" + (' or "all"' if every else "")
    table = validation.table(problems, where, value, shape)
    if table is None:
        return None
    problems.unknown(where, table, SELECTOR_KEYS)
    ids: tuple[int, ...] = ()
    if "ids" in table:
        raw = table["ids"]
        if isinstance(raw, list) and all(validation.is_int(v) and 0 <= v <= 100000 for v in raw):
            ids = tuple(int(v) for v in raw)
        else:
            problems.add(f"{where}.ids", f"must be a list of piece ids (whole numbers 0..100000), got {validation.shown(raw)}")
    containing: tuple = ()
    if "containing" in table:
        raw = table["containing"]
        points = [raw] if isinstance(raw, list) and raw and not isinstance(raw[0], list) else raw
        if isinstance(points, list) and points:
            read = [validation.vector(problems, f"{where}.containing", point) for point in points]
            containing = tuple(point for point in read if point is not None)
        else:
            problems.add(f"{where}.containing", f"must be a point [x, y, z] or a list of them, got {validation.shown(raw)}")
    within = None
    if "within" in table:
        sphere = validation.table(problems, f"{where}.within", table["within"], "{ center = [x, y, z], radius = r }")
        if sphere is not None:
            problems.unknown(f"{where}.within", sphere, WITHIN_KEYS)
            centre = validation.get(problems, f"{where}.within", sphere, "center", validation.vector, None)
            radius = validation.get(problems, f"{where}.within", sphere, "radius", validation.number, None, above=0)
            if centre is None or radius is None:
                if "center" not in sphere or "radius" not in sphere:
                    problems.add(f"{where}.within", "needs center = [x, y, z] and radius")
            else:
                within = (centre, radius)
    return PieceSelector(
        ids,
        validation.get(problems, where, table, "smallest", validation.integer, 0, minimum=0, maximum=100000),
        validation.get(problems, where, table, "largest", validation.integer, 0, minimum=0, maximum=100000),
        containing,
        within,
    )


def _pieces(problems: Problems, where: str, value: Any) -> Pieces | None:
    table = validation.table(problems, where, value, "{ remove, keep, min_share, small }")
    if table is None:
        return None
    problems.unknown(where, table, PIECES_KEYS)
    if "remove" in table and "keep" in table:
        problems.add(where, "give remove or keep, not both (keep names what stays, remove what goes)")
    remove = _selector(problems, f"{where}.remove", table["remove"]) if "remove" in table else None
    keep = _selector(problems, f"{where}.keep", table["keep"]) if "keep" in table else None
    return Pieces(
        remove,
        keep,
        validation.get(problems, where, table, "min_share", validation.number, 1e-3, minimum=0, below=1),
        validation.get(problems, where, table, "small", validation.choice, "merge", choices=("merge", "drop"), what="policy"),
    )


def _break(problems: Problems, where: str, value: Any) -> Break | None:
    table = validation.table(problems, where, value, "{ time, pieces, impulse = { point, strength }, gravity }")
    if table is None:
        return None
    problems.unknown(where, table, BREAK_KEYS)
    if "time" not in table:
        problems.add(where, "needs time (seconds: when the pieces start to fall)")
    time = validation.get(problems, where, table, "time", validation.number, 0.0, minimum=0)
    pieces = _selector(problems, f"{where}.pieces", table["pieces"], every=True) if "pieces" in table else None
    point, strength = None, 0.0
    if "impulse" in table:
        impulse = validation.table(problems, f"{where}.impulse", table["impulse"], "{ point = [x, y, z], strength = m/s }")
        if impulse is not None:
            problems.unknown(f"{where}.impulse", impulse, IMPULSE_KEYS)
            point = validation.get(problems, f"{where}.impulse", impulse, "point", validation.vector, None)
            strength = validation.get(
                problems, f"{where}.impulse", impulse, "strength", validation.number, 0.0, minimum=0, maximum=100
            )
            if point is None and "point" not in impulse:
                problems.add(f"{where}.impulse", "needs point = [x, y, z] (where the blow comes from)")
    return Break(
        time,
        pieces,
        point,
        strength,
        validation.get(problems, where, table, "gravity", validation.vector, (0.0, 0.0, -9.81)),
        validation.get(problems, where, table, "substeps", validation.integer, 64, minimum=1, maximum=1000),
    )


def _impact(problems: Problems, where: str, value: Any) -> Impact:
    """A crack's ``impact``: true (the template material's), false (none), or ``{ crushed, crater }``."""
    if value is True:
        return Impact()
    if value is False:
        return NO_IMPACT
    table = validation.table(problems, where, value, "true, false or { crushed, crater }")
    if table is None:
        return Impact()
    problems.unknown(where, table, IMPACT_KEYS)
    return Impact(
        validation.get(problems, where, table, "crushed", validation.number, None, minimum=0, maximum=1),
        validation.get(problems, where, table, "crater", validation.number, None, minimum=0, maximum=0.5),
    )
