"""The changes a reference check must catch (issue 12, part 3), as edits of a loaded scene.

Each case changes the scene's first cracked object, its crack, its camera or its light by the
amount the issue names; :func:`changed_scene` returns None where a case means nothing for a
scene (a crack one frame later when the crack has stopped growing). Shared by the tests and by
``tests/bench/bench_noise.py``, which prints the table of margins.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from pipeline.crack.atlas import Atlas, crack_template
from pipeline.geometry.skeleton import anchor_by_ray
from pipeline.scene.model import Scene
from pipeline.stages.cache import StageCache
from pipeline.stages.graph import SceneGraph

#: Case -> what it changes, as the issue words it.
CASES: dict[str, str] = {
    "anchor": "the crack anchor moved by two pixels' worth on screen",
    "crack_seed": "another crack seed",
    "later": "the crack one frame later during growth",
    "ior": "IOR 0.05 lower (1.5 -> 1.45 for glass)",
    "depth": "crack depth halved",
    "removed": "the crack removed",
    "camera": "the camera turned 0.25 degrees",
    "light": "a light 10 % brighter (the sun for a sun-and-sky scene)",
}


def cracked_object(scene: Scene) -> int:
    return next(index for index, spec in enumerate(scene.objects) if spec.cracks)


def _with_crack(scene: Scene, **changes) -> Scene:
    index = cracked_object(scene)
    spec = scene.objects[index]
    crack = dataclasses.replace(spec.cracks[0], **changes)
    return _with_object(scene, index, cracks=(crack,) + spec.cracks[1:])


def _with_object(scene: Scene, index: int, **changes) -> Scene:
    objects = list(scene.objects)
    objects[index] = dataclasses.replace(objects[index], **changes)
    return dataclasses.replace(scene, objects=tuple(objects))


def _camera_axes(scene: Scene, time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    key = scene.camera.at(time)
    origin = np.array(key.origin, dtype=float)
    forward = np.array(key.target, dtype=float) - origin
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.array(key.up, dtype=float))
    right /= np.linalg.norm(right)
    return origin, forward, right


def screen_x(scene: Scene, point: np.ndarray, time: float) -> float:
    """The horizontal pixel coordinate (from the centre) of a world point, at ``time``."""
    origin, forward, right = _camera_axes(scene, time)
    offset = point - origin
    width = scene.render.resolution[0]
    return float(offset @ right / (offset @ forward) / math.tan(math.radians(scene.camera.fov) / 2) * width / 2)


def anchor_point(scene: Scene, atlas: Atlas) -> np.ndarray:
    """World position of the first crack's ray hit (objects translated only, as the shipped scenes)."""
    index = cracked_object(scene)
    spec = scene.objects[index]
    assert spec.rotate == (0.0, 0.0, 0.0) and spec.scale == 1.0, "the anchor case handles translated objects only"
    mesh = SceneGraph(scene, atlas, StageCache(None)).mesh(index)
    ray = np.array(spec.cracks[0].ray, dtype=float)
    translate = np.array(spec.translate, dtype=float)
    return anchor_by_ray(mesh, ray[:3] - translate, ray[3:]).position(mesh) + translate


def changed_scene(scene: Scene, case: str, atlas: Atlas, frame: int, resolution: tuple[int, int]) -> Scene | None:
    """``scene`` with the change ``case`` (a key of :data:`CASES`) as seen at ``frame`` rendered at
    ``resolution``; None where the case does not apply to the scene."""
    index = cracked_object(scene)
    spec = scene.objects[index]
    crack = spec.cracks[0]
    time = scene.frame_time(frame)
    if case == "anchor":
        pixels = 2.0 * scene.render.resolution[0] / resolution[0]  # two pixels of the reference's size
        hit = anchor_point(scene, atlas)
        origin, _, right = _camera_axes(scene, time)
        direction = np.array(crack.ray[3:], dtype=float)
        direction /= np.linalg.norm(direction)
        across = right - (right @ direction) * direction
        across /= np.linalg.norm(across)
        pixel = 2 * np.linalg.norm(hit - origin) * math.tan(math.radians(scene.camera.fov) / 2) / scene.render.resolution[0]
        moved = np.array(crack.ray[:3], dtype=float) + pixels * pixel * across
        return _with_crack(scene, ray=tuple(moved.tolist()) + tuple(crack.ray[3:]))
    if case == "crack_seed":
        return _with_crack(scene, seed=(crack.seed or 0) + 17)
    if case == "later":
        graph = SceneGraph(scene, atlas, StageCache(None))
        now, next_frame = (len(item.crack.faces) for item in (graph.objects_at(frame)[index], graph.objects_at(frame + 1)[index]))
        if now == next_frame:
            return None  # grown: one frame later is the same crack
        return _with_crack(scene, start_time=(crack.start_time or 0.0) - 1.0 / scene.render.fps)
    if case == "ior":
        from pipeline.materials import KINDS

        material = spec.material
        ior = material.ior if material.ior is not None else KINDS[material.type].ior
        return _with_object(scene, index, material=dataclasses.replace(material, ior=ior - 0.05))
    if case == "depth":
        template = crack_template(atlas, crack.template, crack.template_file, crack.seed)
        scale = crack.scale / spec.scale
        depth = crack.depth or max(c.depth for c in template.profiles[0].curves) * scale * spec.scale
        return _with_crack(scene, depth=depth / 2)
    if case == "removed":
        return _with_object(scene, index, cracks=())
    if case == "camera":
        keys = []
        for key in scene.camera.keys:
            origin = np.array(key.origin, dtype=float)
            view = np.array(key.target, dtype=float) - origin
            up = np.array(key.up, dtype=float) / np.linalg.norm(key.up)
            angle = math.radians(0.25)  # about the up axis (Rodrigues)
            turned = view * math.cos(angle) + np.cross(up, view) * math.sin(angle) + up * (up @ view) * (1 - math.cos(angle))
            keys.append(dataclasses.replace(key, target=tuple((origin + turned).tolist())))
        return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, keys=tuple(keys)))
    if case == "light":
        if scene.lights:
            light = scene.lights[0]
            field = next(name for name in ("radiance", "intensity", "irradiance") if hasattr(light, name))
            brighter = dataclasses.replace(light, **{field: tuple(1.1 * v for v in getattr(light, field))})
            return dataclasses.replace(scene, lights=(brighter,) + scene.lights[1:])
        environment = scene.environment
        if environment.type == "sunsky":
            return dataclasses.replace(scene, environment=dataclasses.replace(environment, sun_scale=environment.sun_scale * 1.1))
        return dataclasses.replace(scene, environment=dataclasses.replace(environment, strength=environment.strength * 1.1))
    raise KeyError(case)
