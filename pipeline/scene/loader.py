"""Reading and validating scene files (``scenes/*.toml``), version 1: every problem at once, each
with the file, the dotted path of the field and, where it can be found, the line."""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.crack.atlas import Atlas, did_you_mean
from pipeline.errors import CrackleError
from pipeline.scene.model import (
    AOVS,
    CAMERA_KEY_KEYS,
    CAMERA_KEYS,
    CRACK_KEYS,
    EDIT_KEYS,
    ENVIRONMENT_KEYS,
    LIGHT_KEYS,
    LIGHT_TYPES,
    MATERIAL_KEYS,
    MATERIAL_KINDS,
    OBJECT_KEYS,
    PRIMITIVES,
    RENDER_KEYS,
    TOP_KEYS,
    VARIANTS,
    VERSION,
    Camera,
    CameraKey,
    CrackSpec,
    Light,
    Material,
    RenderSettings,
    Scene,
    SceneError,
    SceneObject,
    TimingEdit,
)


class _Problems:
    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.lines = text.splitlines()
        self.items: list[str] = []

    def line_of(self, where: str) -> int | None:
        """Best-effort line number of a dotted path like ``objects[1].cracks[0].at``."""
        parts = re.findall(r"([A-Za-z_]+)(?:\[(\d+)\])?", where)
        start, table, found = 0, "", None
        for name, index in parts:
            if index:
                table = f"{table}.{name}" if table else name
                header = re.compile(rf"^\s*\[\[\s*{re.escape(table)}\s*\]\]")
                hits = [k for k, line in enumerate(self.lines) if header.match(line) and k >= start]
                if len(hits) <= int(index):
                    return found
                start = hits[int(index)]
                found = start + 1
                continue
            dotted = (table + "." if table else "") + name
            key = re.compile(rf"^\s*{re.escape(name)}\s*=|^\s*\[\s*{re.escape(dotted)}\s*\]")
            line = next((k for k in range(start, len(self.lines)) if key.match(self.lines[k])), None)
            if line is None:
                return found
            start, found = line, line + 1
        return found

    def add(self, where: str, message: str) -> None:
        line = self.line_of(where) if where else None
        place = f"{self.path}:{line}" if line else f"{self.path}"
        self.items.append(f"{place}: {where}: {message}" if where else f"{place}: {message}")

    def unknown(self, where: str, table: dict, known: tuple[str, ...]) -> None:
        for key in table:
            if key not in known:
                self.add(f"{where}.{key}" if where else key,
                         f"unknown field{did_you_mean(key, known)}; known fields: {', '.join(known)}")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _vector(problems: _Problems, where: str, value: Any, size: int = 3) -> tuple[float, ...] | None:
    if isinstance(value, list) and len(value) == size and all(_number(v) for v in value):
        return tuple(float(v) for v in value)
    problems.add(where, f"must be a list of {size} numbers, got {value!r}")
    return None


def _colour(problems: _Problems, where: str, value: Any) -> tuple[float, float, float] | None:
    if _number(value) and value >= 0:
        return (float(value),) * 3
    if isinstance(value, list) and len(value) == 3 and all(_number(v) and v >= 0 for v in value):
        return tuple(float(v) for v in value)
    problems.add(where, f"must be a number >= 0 or three of them [r, g, b], got {value!r}")
    return None


def _positive(problems: _Problems, where: str, value: Any, integer: bool = False) -> Any:
    ok = (isinstance(value, int) and not isinstance(value, bool)) if integer else _number(value)
    if ok and value > 0:
        return value
    problems.add(where, f"must be a {'whole number' if integer else 'number'} > 0, got {value!r}")
    return None


def _material(problems: _Problems, where: str, value: Any, default_type: str | None = None) -> Material | None:
    if isinstance(value, str):
        value = {"type": value}
    if not isinstance(value, dict):
        problems.add(where, f"must be a material name ({', '.join(MATERIAL_KINDS)}) or a table, got {value!r}")
        return None
    problems.unknown(where, value, MATERIAL_KEYS)
    kind = value.get("type", default_type)
    if kind not in MATERIAL_KINDS:
        hint = did_you_mean(kind, MATERIAL_KINDS) if isinstance(kind, str) else ""
        problems.add(f"{where}.type" if "type" in value else where,
                     f"unknown material {kind!r}{hint}; known: {', '.join(MATERIAL_KINDS)}")
        return None
    color = _colour(problems, f"{where}.color", value["color"]) if "color" in value else None
    roughness = value.get("roughness")
    if roughness is not None and not (_number(roughness) and 0 < roughness <= 1):
        problems.add(f"{where}.roughness", f"must lie in (0, 1], got {roughness!r}")
        roughness = None
    ior = value.get("ior")
    if ior is not None and not (_number(ior) and ior >= 1):
        problems.add(f"{where}.ior", f"must be a number >= 1, got {ior!r}")
        ior = None
    frosted = value.get("frosted", False)
    if not isinstance(frosted, bool):
        problems.add(f"{where}.frosted", "must be true or false")
        frosted = False
    return Material(kind, color, roughness, ior, frosted)


def load_scene(path: Path, atlas: Atlas | None = None) -> Scene:
    """Read and validate a scene file; every problem is reported at once.

    Raises:
        SceneError: unreadable, not TOML, empty, or invalid; each line starts with the file's path.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise SceneError(f"{path}: cannot read the scene: {error.strerror}") from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SceneError(f"{path}: not valid TOML: {error}") from None
    if not document:
        raise SceneError(f"{path}: the scene is empty; it needs at least `version = {VERSION}`, [camera] and [[objects]]")
    problems = _Problems(path, text)
    scene = _scene(document, path, problems, atlas or Atlas.default())
    if problems.items or scene is None:
        raise SceneError(problems.items or [f"{path}: invalid scene"])
    return Scene(**{**scene.__dict__, "digest": hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]})


def _scene(document: dict, path: Path, problems: _Problems, atlas: Atlas) -> Scene | None:
    problems.unknown("", document, TOP_KEYS)
    version = document.get("version")
    if version != VERSION:
        problems.add("version", f"must be {VERSION} (the only scene version this crackle reads), got {version!r}")
    seed = document.get("seed", 0)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        problems.add("seed", f"must be a whole number >= 0, got {seed!r}")
        seed = 0
    name = document.get("name", path.stem)
    if not isinstance(name, str) or not re.match(r"^[A-Za-z0-9][A-Za-z0-9_-]*$", name):
        problems.add("name", f"must be letters, digits, '-' or '_', got {name!r}")
        name = path.stem
    render = _render(document.get("render", {}), problems)
    camera = _camera(document.get("camera"), problems)
    environment = (0.5, 0.5, 0.5)
    env = document.get("environment", {})
    if not isinstance(env, dict):
        problems.add("environment", "must be a table like { radiance = 0.5 }")
    else:
        problems.unknown("environment", env, ENVIRONMENT_KEYS)
        if "radiance" in env:
            environment = _colour(problems, "environment.radiance", env["radiance"]) or environment
    lights = _lights(document.get("lights", []), problems)
    objects = _objects(document.get("objects"), path, problems, atlas)
    if render is None or camera is None or objects is None:
        return None
    return Scene(path, name, seed, render, camera, environment, lights, objects)


def _render(table: Any, problems: _Problems) -> RenderSettings | None:
    if not isinstance(table, dict):
        problems.add("render", "must be a table")
        return None
    problems.unknown("render", table, RENDER_KEYS)
    defaults = RenderSettings()
    resolution = table.get("resolution", list(defaults.resolution))
    if not (isinstance(resolution, list) and len(resolution) == 2 and all(isinstance(r, int) and not isinstance(r, bool) and 0 < r <= 16384 for r in resolution)):
        problems.add("render.resolution", f"must be [width, height], whole numbers in 1..16384, got {resolution!r}")
        resolution = list(defaults.resolution)
    spp = _positive(problems, "render.spp", table.get("spp", defaults.spp), integer=True) or defaults.spp
    depth = _positive(problems, "render.max_depth", table.get("max_depth", defaults.max_depth), integer=True) or defaults.max_depth
    frames = table.get("frames", list(defaults.frames))
    if not (isinstance(frames, list) and len(frames) == 2 and all(isinstance(f, int) and not isinstance(f, bool) for f in frames)
            and 0 <= frames[0] <= frames[1]):
        problems.add("render.frames", f"must be [first, last] with 0 <= first <= last, got {frames!r}")
        frames = list(defaults.frames)
    fps = _positive(problems, "render.fps", table.get("fps", defaults.fps)) or defaults.fps
    variant = table.get("variant", "auto")
    if variant not in VARIANTS:
        problems.add("render.variant", f"unknown variant {variant!r}{did_you_mean(str(variant), VARIANTS)}; known: {', '.join(VARIANTS)}")
        variant = "auto"
    aovs = table.get("aovs", list(AOVS))
    if not isinstance(aovs, list) or not all(isinstance(a, str) for a in aovs):
        problems.add("render.aovs", f"must be a list of names from {', '.join(AOVS)}")
        aovs = list(AOVS)
    for k, aov in enumerate(aovs):
        if aov not in AOVS:
            problems.add("render.aovs", f"unknown AOV {aov!r}{did_you_mean(aov, AOVS)}; known: {', '.join(AOVS)}")
    return RenderSettings((resolution[0], resolution[1]), spp, depth, (frames[0], frames[1]), float(fps), variant,
                          tuple(a for a in aovs if a in AOVS))


def _camera(table: Any, problems: _Problems) -> Camera | None:
    if not isinstance(table, dict):
        problems.add("camera", "needs a [camera] table with fov and keys = [{ time, origin, target, up }]")
        return None
    problems.unknown("camera", table, CAMERA_KEYS)
    fov = table.get("fov", 40.0)
    if not (_number(fov) and 0 < fov < 180):
        problems.add("camera.fov", f"must be an angle in degrees in (0, 180), got {fov!r}")
        fov = 40.0
    keys = table.get("keys")
    if not isinstance(keys, list) or not keys:
        problems.add("camera.keys", "needs at least one key { time = 0.0, origin = [x, y, z], target = [x, y, z] }")
        return None
    parsed: list[CameraKey] = []
    for k, key in enumerate(keys):
        where = f"camera.keys[{k}]"
        if not isinstance(key, dict):
            problems.add(where, "must be a table { time, origin, target, up }")
            continue
        problems.unknown(where, key, CAMERA_KEY_KEYS)
        time = key.get("time", 0.0)
        if not _number(time):
            problems.add(f"{where}.time", f"must be a number of seconds, got {time!r}")
            time = 0.0
        origin = _vector(problems, f"{where}.origin", key.get("origin"))
        target = _vector(problems, f"{where}.target", key.get("target"))
        up = _vector(problems, f"{where}.up", key.get("up", [0.0, 0.0, 1.0]))
        if origin and target and np.allclose(origin, target):
            problems.add(f"{where}.target", "must differ from origin (the camera looks from origin towards target)")
        elif origin and target and up and np.linalg.norm(np.cross(np.subtract(target, origin), up)) < 1e-9:
            problems.add(f"{where}.up", "must not be parallel to the viewing direction")
        if origin and target and up:
            parsed.append(CameraKey(float(time), origin, target, up))
    times = [key.time for key in parsed]
    if any(b <= a for a, b in zip(times, times[1:])):
        problems.add("camera.keys", f"key times must increase, got {times}")
    return Camera(float(fov), tuple(parsed)) if parsed else None


def _lights(items: Any, problems: _Problems) -> tuple[Light, ...]:
    if not isinstance(items, list):
        problems.add("lights", "must be a list of [[lights]] tables")
        return ()
    lights = []
    for k, item in enumerate(items):
        where = f"lights[{k}]"
        if not isinstance(item, dict):
            problems.add(where, "must be a table")
            continue
        problems.unknown(where, item, LIGHT_KEYS)
        kind = item.get("type")
        if kind not in LIGHT_TYPES:
            problems.add(f"{where}.type", f"unknown light {kind!r}{did_you_mean(str(kind), LIGHT_TYPES)}; known: {', '.join(LIGHT_TYPES)}")
            continue
        vector_key, power_key = ("direction", "irradiance") if kind == "directional" else ("position", "intensity")
        vector = _vector(problems, f"{where}.{vector_key}", item.get(vector_key))
        power = _colour(problems, f"{where}.{power_key}", item.get(power_key, 1.0))
        if vector and power:
            lights.append(Light(kind, vector, power))
    return tuple(lights)


def _objects(items: Any, path: Path, problems: _Problems, atlas: Atlas) -> tuple[SceneObject, ...] | None:
    if not isinstance(items, list) or not items:
        problems.add("objects", "needs at least one [[objects]] table")
        return None
    objects = []
    names: set[str] = set()
    for k, item in enumerate(items):
        where = f"objects[{k}]"
        if not isinstance(item, dict):
            problems.add(where, "must be a table")
            continue
        problems.unknown(where, item, OBJECT_KEYS)
        name = item.get("name", f"object{k}")
        if not isinstance(name, str) or not re.match(r"^[A-Za-z][A-Za-z0-9_]*$", name):
            problems.add(f"{where}.name", f"must start with a letter and use letters, digits or '_', got {name!r}")
            name = f"object{k}"
        if name in names:
            problems.add(f"{where}.name", f"{name!r} is used by an earlier object; names must be unique")
        names.add(name)
        mesh, primitive = item.get("mesh"), item.get("primitive")
        mesh_path = None
        if (mesh is None) == (primitive is None):
            problems.add(where, "give exactly one of mesh = \"file\" or primitive = \"" + "|".join(PRIMITIVES) + "\"")
        elif mesh is not None:
            if not isinstance(mesh, str):
                problems.add(f"{where}.mesh", "must be a file path (relative to the scene file)")
            else:
                mesh_path = (path.parent / mesh).resolve()
                if not mesh_path.is_file():
                    problems.add(f"{where}.mesh", f"no mesh file at {mesh_path} (paths are relative to the scene file)")
        elif primitive not in PRIMITIVES:
            problems.add(f"{where}.primitive", f"unknown primitive {primitive!r}{did_you_mean(str(primitive), PRIMITIVES)}; known: {', '.join(PRIMITIVES)}")
        size = item.get("size", [])
        if not (isinstance(size, list) and all(_number(s) and s > 0 for s in size)):
            problems.add(f"{where}.size", f"must be a list of numbers > 0, got {size!r}")
            size = []
        translate = _vector(problems, f"{where}.translate", item.get("translate", [0.0, 0.0, 0.0])) or (0.0, 0.0, 0.0)
        rotate = _vector(problems, f"{where}.rotate", item.get("rotate", [0.0, 0.0, 0.0])) or (0.0, 0.0, 0.0)
        scale = _positive(problems, f"{where}.scale", item.get("scale", 1.0)) or 1.0
        material = _material(problems, f"{where}.material", item.get("material", "diffuse"))
        crack_material = material
        if "crack_material" in item:
            crack_material = _material(problems, f"{where}.crack_material", item["crack_material"])
        cracks = _cracks(item.get("cracks", []), f"{where}.cracks", path, problems, atlas)
        if material and crack_material:
            objects.append(SceneObject(name, mesh_path, primitive if mesh is None else None, tuple(float(s) for s in size),
                                       translate, rotate, float(scale), material, crack_material, cracks))
    return tuple(objects)


def _cracks(items: Any, where: str, path: Path, problems: _Problems, atlas: Atlas) -> tuple[CrackSpec, ...]:
    if not isinstance(items, list):
        problems.add(where, "must be a list of [[objects.cracks]] tables")
        return ()
    cracks = []
    for k, item in enumerate(items):
        at_where = f"{where}[{k}]"
        if not isinstance(item, dict):
            problems.add(at_where, "must be a table")
            continue
        problems.unknown(at_where, item, CRACK_KEYS)
        template, template_file = item.get("template"), item.get("template_file")
        node_count = None
        file_path = None
        if (template is None) == (template_file is None):
            problems.add(at_where, 'give exactly one of template = "material/name" or template_file = "file.toml"')
        elif template is not None:
            try:
                node_count = atlas.load(template).pattern.node_count
            except CrackleError as error:
                for problem in error.problems:
                    problems.add(f"{at_where}.template", problem)
        else:
            from pipeline.crack.atlas import read_template

            file_path = (path.parent / str(template_file)).resolve()
            try:
                node_count = read_template(file_path).pattern.node_count
            except CrackleError as error:
                for problem in error.problems:
                    problems.add(f"{at_where}.template_file", problem)
        at, ray = item.get("at"), item.get("ray")
        if (at is None) == (ray is None):
            problems.add(at_where, "give exactly one anchor: at = [x, y, z] on the surface or ray = [ox, oy, oz, dx, dy, dz]")
        at = _vector(problems, f"{at_where}.at", at) if at is not None else None
        ray = _vector(problems, f"{at_where}.ray", ray, 6) if ray is not None else None
        toward = _vector(problems, f"{at_where}.toward", item.get("toward"))
        values: dict[str, Any] = {}
        for key in ("scale", "depth", "speed", "growth_time"):
            if key in item:
                values[key] = _positive(problems, f"{at_where}.{key}", item[key])
        seed = item.get("seed")
        if seed is not None and not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
            problems.add(f"{at_where}.seed", f"must be a whole number >= 0, got {seed!r}")
            seed = None
        start_time = item.get("start_time", 0.0)
        if not _number(start_time):
            problems.add(f"{at_where}.start_time", f"must be a number of seconds, got {start_time!r}")
            start_time = 0.0
        carrier = item.get("carrier", False)
        if not isinstance(carrier, bool):
            problems.add(f"{at_where}.carrier", "must be true or false")
            carrier = False
        edits = []
        for e, edit in enumerate(item.get("edits", [])):
            edit_where = f"{at_where}.edits[{e}]"
            if not isinstance(edit, dict):
                problems.add(edit_where, "must be a table { node, delay, growth_scale }")
                continue
            problems.unknown(edit_where, edit, EDIT_KEYS)
            node = edit.get("node")
            if not (isinstance(node, int) and not isinstance(node, bool) and node >= 0 and (node_count is None or node < node_count)):
                limit = f"0..{node_count - 1}" if node_count else "a node index"
                problems.add(f"{edit_where}.node", f"must be a node of the template ({limit}), got {node!r}")
                continue
            delay = edit.get("delay", 0.0)
            scale_growth = edit.get("growth_scale", 1.0)
            if not _number(delay):
                problems.add(f"{edit_where}.delay", f"must be a number of seconds, got {delay!r}")
                continue
            if not (_number(scale_growth) and scale_growth > 0):
                problems.add(f"{edit_where}.growth_scale", f"must be a number > 0, got {scale_growth!r}")
                continue
            edits.append(TimingEdit(node, float(delay), float(scale_growth)))
        if toward and (at or ray) and (template or template_file):
            cracks.append(CrackSpec(template, file_path, at, ray, toward, values.get("scale"), seed, values.get("speed"),
                                    values.get("growth_time"), float(start_time), carrier, tuple(edits), values.get("depth")))
    return tuple(cracks)
