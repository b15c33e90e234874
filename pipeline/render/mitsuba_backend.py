"""The Mitsuba 3 backend: the only module that imports mitsuba.

* Variant: ``cuda_ad_rgb``, else ``llvm_ad_rgb``, else ``scalar_rgb`` (with a warning), each
  probed in a subprocess first: Dr.Jit's LLVM backend aborts the whole process on the image's
  default LLVM 15, so a probe that dies must not take crackle with it. LLVM 19 is preferred via
  ``DRJIT_LIBLLVM_PATH`` when Debian's libllvm19 is installed.
* The scene is loaded once per sequence; per frame only the cracked meshes change, through
  ``mi.traverse`` and ``params.update()`` (vertex positions and faces together). A mesh with no
  faces breaks the LLVM variant, so an empty one is a degenerate one-triangle placeholder. In
  scalar variants mesh sizes cannot change in place, so the scene is rebuilt per frame there.
* Each object is two shapes with their own BSDFs: its surface and its crack walls (one closed
  dielectric split in two is still one solid for the light). The crack mask is a second, cheap
  pass with an integrator that reports whether the first hit is a crack-wall shape.
* Deterministic: a box reconstruction filter and a per-frame seed.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.errors import CrackleError
from pipeline.geometry.object_frame import ObjectFrame
from pipeline.scene.model import Material, Scene

LLVM19 = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"
PREFERENCE = ("cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")
#: Parameter key names (Mitsuba's master renamed vertex_positions to positions): kept in one place.
POSITIONS_KEY, FACES_KEY = "vertex_positions", "faces"

IOR = {"glass": 1.5, "ice": 1.31}
COLOURS = {"stone": (0.55, 0.53, 0.5), "clay": (0.62, 0.38, 0.26), "wood": (0.5, 0.33, 0.18), "diffuse": (0.7, 0.7, 0.7),
           "plastic": (0.6, 0.6, 0.6), "metal": (0.9, 0.9, 0.9)}


class RenderError(CrackleError):
    """Rendering cannot proceed (no usable Mitsuba variant, a failed render)."""


def llvm_environment() -> dict[str, str]:
    """The environment with ``DRJIT_LIBLLVM_PATH`` pointing at LLVM 19 when it is installed."""
    environment = dict(os.environ)
    if "DRJIT_LIBLLVM_PATH" not in environment and Path(LLVM19).exists():
        environment["DRJIT_LIBLLVM_PATH"] = LLVM19
    return environment


PROBE = (
    "import sys, mitsuba as mi, drjit as dr\n"
    "mi.set_variant(sys.argv[1])\n"
    "dr.eval(dr.minimum(mi.Float(1, 3), mi.Float(2, 0)))\n"
    "print('ok')\n"
)


def probe_variant(variant: str, timeout: float = 120.0) -> bool:
    """Whether ``variant`` works here, tried in a subprocess (an LLVM abort kills only the probe)."""
    try:
        result = subprocess.run([sys.executable, "-c", PROBE, variant], capture_output=True, text=True,
                                env=llvm_environment(), timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return False
    return result.returncode == 0 and result.stdout.strip().endswith("ok")


def choose_variant(requested: str = "auto") -> str:
    """The variant to render with: ``requested``, or the first of :data:`PREFERENCE` that works."""
    if requested != "auto":
        if not probe_variant(requested):
            raise RenderError(f"the Mitsuba variant {requested!r} does not work on this machine; "
                              "use --variant auto (or install libllvm19 for llvm_ad_rgb)")
        return requested
    for variant in PREFERENCE:
        if probe_variant(variant):
            if variant == "scalar_rgb":
                warnings.warn("neither cuda_ad_rgb nor llvm_ad_rgb works here; rendering with scalar_rgb, about 4x slower "
                              "(install libllvm19 for llvm_ad_rgb)", stacklevel=2)
            return variant
    raise RenderError("no Mitsuba variant works on this machine (tried " + ", ".join(PREFERENCE) + ")")


def bsdf_dict(material: Material) -> dict:
    """A Mitsuba BSDF for a scene material."""
    kind = material.type
    if kind in IOR:
        ior = material.ior or IOR[kind]
        if material.frosted:
            return {"type": "roughdielectric", "int_ior": ior, "ext_ior": 1.0, "alpha": material.roughness or 0.15}
        return {"type": "dielectric", "int_ior": ior, "ext_ior": 1.0}
    colour = list(material.color or COLOURS[kind])
    if kind == "metal":
        return {"type": "roughconductor", "material": "Al", "alpha": material.roughness or 0.2,
                "specular_reflectance": {"type": "rgb", "value": colour}}
    if kind == "plastic" or material.roughness is not None:
        return {"type": "roughplastic", "alpha": material.roughness or 0.3, "diffuse_reflectance": {"type": "rgb", "value": colour}}
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": colour}}


@dataclass
class Frame:
    """One rendered frame as arrays: ``beauty (h, w, 4)`` and AOV layers by name."""

    beauty: np.ndarray
    layers: dict[str, np.ndarray]
    render_seconds: float


class MitsubaRenderer:
    """Renders frames of one scene; the Mitsuba scene is built once and updated per frame."""

    def __init__(self, scene: Scene, variant: str, resolution: tuple[int, int] | None = None, spp: int | None = None) -> None:
        os.environ.update({k: v for k, v in llvm_environment().items() if k == "DRJIT_LIBLLVM_PATH"})
        import drjit as dr
        import mitsuba as mi

        self.mi, self.dr = mi, dr
        mi.set_variant(variant)
        self.variant = variant
        self.scene = scene
        self.resolution = resolution or scene.render.resolution
        self.spp = spp or scene.render.spp
        self.aovs = scene.render.aovs
        self._mi_scene = None
        self._params = None
        self._mask = None

    # --- scene description --------------------------------------------------------------

    def _mesh(self, name: str, vertices: np.ndarray, faces: np.ndarray, material: Material):
        mi = self.mi
        vertices, faces = _non_empty(vertices, faces)
        props = mi.Properties()
        props["bsdf"] = mi.load_dict(bsdf_dict(material))
        mesh = mi.Mesh(name, len(vertices), len(faces), props=props, has_vertex_normals=False)
        params = mi.traverse(mesh)
        _assign(params, POSITIONS_KEY, FACES_KEY, vertices, faces)
        params.update()
        return mesh

    def _camera_transform(self, time: float):
        key = self.scene.camera.at(time)
        return self.mi.ScalarTransform4f().look_at(origin=list(key.origin), target=list(key.target), up=list(key.up))

    def _scene_dict(self, objects: list[ObjectFrame], time: float) -> dict:
        width, height = self.resolution
        aov_list = {"albedo": "albedo:albedo", "depth": "depth:depth", "N": "N:sh_normal"}
        aovs = ",".join(aov_list[a] for a in ("albedo", "depth", "N") if a in self.aovs)
        beauty = {"type": "path", "max_depth": self.scene.render.max_depth}
        integrator = {"type": "aov", "aovs": aovs, "beauty": beauty} if aovs else beauty
        scene = {
            "type": "scene",
            "integrator": integrator,
            "sensor": {
                "type": "perspective", "fov": self.scene.camera.fov, "fov_axis": "x",
                "to_world": self._camera_transform(time),
                "film": {"type": "hdrfilm", "width": width, "height": height, "rfilter": {"type": "box"},
                         "component_format": "float32", "pixel_format": "rgba"},
                "sampler": {"type": "independent", "sample_count": self.spp},
            },
            "environment": {"type": "constant", "radiance": {"type": "rgb", "value": list(self.scene.environment)}},
        }
        for k, light in enumerate(self.scene.lights):
            if light.type == "directional":
                scene[f"light{k}"] = {"type": "directional", "direction": list(light.vector),
                                      "irradiance": {"type": "rgb", "value": list(light.power)}}
            else:
                scene[f"light{k}"] = {"type": "point", "position": list(light.vector),
                                      "intensity": {"type": "rgb", "value": list(light.power)}}
        specs = {spec.name: spec for spec in self.scene.objects}
        for item in objects:
            spec = specs[item.name]
            scene[f"{item.name}_surface"] = self._mesh(f"{item.name}_surface", item.surface_vertices, item.surface_faces, spec.material)
            scene[f"{item.name}_crack"] = self._mesh(f"{item.name}_crack", item.crack_vertices, item.crack_faces, spec.crack_material)
        return scene

    # --- frames ---------------------------------------------------------------------------

    def _update(self, objects: list[ObjectFrame], time: float) -> None:
        mi = self.mi
        if self._mi_scene is None or self.variant.startswith("scalar"):
            self._mi_scene = mi.load_dict(self._scene_dict(objects, time))
            self._params = mi.traverse(self._mi_scene)
            self._mask = None
            return
        params = self._params
        for item in objects:
            for part, vertices, faces in (("surface", item.surface_vertices, item.surface_faces),
                                          ("crack", item.crack_vertices, item.crack_faces)):
                vertices, faces = _non_empty(vertices, faces)
                _assign(params, f"{item.name}_{part}.{POSITIONS_KEY}", f"{item.name}_{part}.{FACES_KEY}", vertices, faces)
        params["sensor.to_world"] = mi.Transform4f(self._camera_transform(time))
        params.update()

    def _crack_mask(self, seed: int) -> np.ndarray:
        mi, dr = self.mi, self.dr
        if self._mask is None:
            crack_shapes = [s for s in self._mi_scene.shapes() if s.id().endswith("_crack")]

            scalar = self.variant.startswith("scalar")

            class CrackMask(mi.SamplingIntegrator):
                def sample(self, scene, sampler, ray, medium=None, active=True):
                    si = scene.ray_intersect(ray, active)
                    if scalar:  # one sample at a time: plain Python values
                        hit = bool(si.is_valid()) and any(si.shape == shape for shape in crack_shapes)
                        return mi.Spectrum(1.0 if hit else 0.0), bool(si.is_valid()), []
                    hit = mi.Bool(False)
                    for shape in crack_shapes:
                        hit |= si.shape == mi.ShapePtr(shape)
                    hit &= si.is_valid()
                    return mi.Spectrum(dr.select(hit, mi.Float(1.0), mi.Float(0.0))), si.is_valid(), []

            self._mask = CrackMask(mi.Properties())
        image = self.mi.render(self._mi_scene, integrator=self._mask, spp=min(self.spp, 16), seed=seed)
        return np.array(image)[..., :1]

    def render(self, objects: list[ObjectFrame], time: float, seed: int) -> Frame:
        """Render one frame of ``objects`` at ``time`` with sampler seed ``seed``."""
        import time as clock

        self._update(objects, time)
        started = clock.perf_counter()
        self.mi.render(self._mi_scene, seed=seed)
        self.dr.sync_thread()
        bitmap = self._mi_scene.sensors()[0].film().bitmap()
        parts = {name: np.array(layer) for name, layer in bitmap.split()}
        layers: dict[str, np.ndarray] = {}
        beauty = parts["beauty"] if "beauty" in parts else parts["<root>"]
        if beauty.shape[-1] == 3:
            beauty = np.concatenate([beauty, np.ones(beauty.shape[:2] + (1,), beauty.dtype)], axis=-1)
        if "albedo" in self.aovs:
            layers["albedo"] = parts["albedo"]
        if "N" in self.aovs:
            layers["N"] = parts["N"]
        if "depth" in self.aovs:
            layers["depth"] = parts["depth"].reshape(beauty.shape[0], beauty.shape[1], 1)
        if "crack" in self.aovs:
            layers["crack"] = self._crack_mask(seed + 1)
        seconds = clock.perf_counter() - started
        # Meshes change size every frame: Dr.Jit's allocation cache would keep every size it saw.
        self.dr.flush_malloc_cache()
        return Frame(beauty, layers, seconds)


def _assign(params, positions_key: str, faces_key: str, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Set a mesh's positions and faces together, in the array types of the current variant
    (Dr.Jit arrays on llvm/cuda, dynamic scalar arrays on scalar variants)."""
    params[positions_key] = type(params[positions_key])(np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    params[faces_key] = type(params[faces_key])(np.ascontiguousarray(faces, dtype=np.uint32).ravel())


def _non_empty(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A degenerate one-triangle placeholder for an empty mesh (zero faces break the LLVM variant)."""
    if len(faces):
        return vertices, faces
    return np.zeros((3, 3)), np.array([[0, 1, 2]])
