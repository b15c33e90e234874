"""Scene descriptions (``scenes/*.toml``), version 1: the renderer-agnostic scene model.

A scene names objects (a mesh file or a built-in primitive, a transform, a material, cracks),
a camera with keyframes, lights, an environment, render settings and outputs. Validation
collects every problem with its dotted path (and line where it can be found) and did-you-mean
hints; each message starts with the scene file's path. Paths inside a scene are relative to the
scene file. Anchors and directions of cracks are in world space. The schema is documented in
``scenes/README.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.errors import CrackleError

VERSION = 1
VARIANTS = ("auto", "cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")
AOVS = ("albedo", "N", "depth", "crack")
PRIMITIVES = ("box", "sphere", "vase", "pane")
MATERIAL_KINDS = ("glass", "ice", "stone", "clay", "wood", "metal", "diffuse", "plastic")
LIGHT_TYPES = ("directional", "point")

TOP_KEYS = ("version", "name", "seed", "render", "camera", "environment", "lights", "objects")
RENDER_KEYS = ("resolution", "spp", "max_depth", "frames", "fps", "variant", "aovs")
CAMERA_KEYS = ("fov", "keys")
CAMERA_KEY_KEYS = ("time", "origin", "target", "up")
ENVIRONMENT_KEYS = ("radiance",)
LIGHT_KEYS = ("type", "direction", "position", "irradiance", "intensity")
OBJECT_KEYS = ("name", "mesh", "primitive", "size", "translate", "rotate", "scale", "material", "crack_material", "cracks")
MATERIAL_KEYS = ("type", "color", "roughness", "ior", "frosted")
CRACK_KEYS = ("template", "template_file", "at", "ray", "toward", "scale", "depth", "seed", "speed", "growth_time",
              "start_time", "carrier", "edits")
EDIT_KEYS = ("node", "delay", "growth_scale")


class SceneError(CrackleError):
    """A scene description is invalid."""


@dataclass(frozen=True)
class RenderSettings:
    resolution: tuple[int, int] = (480, 270)
    spp: int = 32
    max_depth: int = 16
    frames: tuple[int, int] = (0, 0)
    fps: float = 24.0
    variant: str = "auto"
    aovs: tuple[str, ...] = AOVS


@dataclass(frozen=True)
class CameraKey:
    time: float
    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Camera:
    fov: float
    keys: tuple[CameraKey, ...]

    def at(self, time: float) -> CameraKey:
        """The camera at ``time``: keys interpolated linearly, held before the first and after the last."""
        keys = self.keys
        if time <= keys[0].time or len(keys) == 1:
            return keys[0]
        if time >= keys[-1].time:
            return keys[-1]
        k = next(i for i in range(1, len(keys)) if keys[i].time >= time)
        a, b = keys[k - 1], keys[k]
        s = (time - a.time) / (b.time - a.time)
        mix = lambda p, q: tuple(float(x + s * (y - x)) for x, y in zip(p, q))  # noqa: E731
        return CameraKey(time, mix(a.origin, b.origin), mix(a.target, b.target), mix(a.up, b.up))


@dataclass(frozen=True)
class Light:
    type: str
    vector: tuple[float, float, float]  # direction (directional) or position (point)
    power: tuple[float, float, float]  # irradiance or intensity, RGB


@dataclass(frozen=True)
class Material:
    type: str
    color: tuple[float, float, float] | None = None
    roughness: float | None = None
    ior: float | None = None
    frosted: bool = False


@dataclass(frozen=True)
class TimingEdit:
    node: int
    delay: float = 0.0
    growth_scale: float = 1.0


@dataclass(frozen=True)
class CrackSpec:
    template: str | None
    template_file: Path | None
    at: tuple[float, float, float] | None
    ray: tuple[float, ...] | None
    toward: tuple[float, float, float]
    scale: float | None = None
    seed: int | None = None
    speed: float | None = None
    growth_time: float | None = None
    start_time: float = 0.0
    carrier: bool = False
    edits: tuple[TimingEdit, ...] = ()
    depth: float | None = None


@dataclass(frozen=True)
class SceneObject:
    name: str
    mesh: Path | None
    primitive: str | None
    size: tuple[float, ...]
    translate: tuple[float, float, float]
    rotate: tuple[float, float, float]
    scale: float
    material: Material
    crack_material: Material
    cracks: tuple[CrackSpec, ...]

    def to_world(self) -> np.ndarray:
        """``(4, 4)`` object-to-world matrix: scale, then rotate X, Y, Z (degrees), then translate."""
        rx, ry, rz = (math.radians(a) for a in self.rotate)
        cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
        rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        matrix = np.eye(4)
        matrix[:3, :3] = rot_z @ rot_y @ rot_x * self.scale
        matrix[:3, 3] = self.translate
        return matrix


@dataclass(frozen=True)
class Scene:
    path: Path
    name: str
    seed: int
    render: RenderSettings
    camera: Camera
    environment: tuple[float, float, float]
    lights: tuple[Light, ...]
    objects: tuple[SceneObject, ...]
    digest: str = field(default="")

    def frame_time(self, frame: int) -> float:
        return frame / self.render.fps

    def frame_seed(self, frame: int) -> int:
        """The sampler seed of a frame, derived from the scene's seed (re-renders are identical)."""
        return int(np.random.SeedSequence([self.seed, frame]).generate_state(1)[0] % (2**31 - 1))
