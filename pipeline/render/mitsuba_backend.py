"""The Mitsuba 3 backend: the only module that imports mitsuba.

* Variant: ``cuda_ad_rgb``, else ``llvm_ad_rgb``, else ``scalar_rgb`` (with a warning), each
  probed in a subprocess first (:mod:`pipeline.render.variants`). LLVM 19 is preferred via
  ``DRJIT_LIBLLVM_PATH`` when Debian's libllvm19 is installed.
* The scene is loaded once per sequence; per frame the cracked meshes (positions, faces, normals,
  texture coordinates together) and the camera change through ``mi.traverse`` and
  ``params.update()``. A mesh with no faces breaks the LLVM variant, so an empty one is a
  degenerate one-triangle placeholder. In scalar variants mesh sizes cannot change in place, so
  the scene is rebuilt per frame there.
* Each object is two shapes with the same interior: its surface and its crack walls (one closed
  dielectric split in two is still one solid for the light); a glass or ice object whose crack
  has an impact zone has its crushed crack walls in three more, one per step of roughness
  (``<object>_crushed1_crack`` ... ``crushed3``), so the clear walls keep exactly their BSDF.
* Every ``mi.render`` call passes the sample count: ``mi.render(spp=...)`` changes the sensor's
  sampler for all later calls, so an explicit count on every call is what keeps frame N of a
  sequence identical to frame N rendered alone.
* Auxiliary layers come from a guide pass of their own (:class:`AuxiliaryIntegrator` without its
  beauty), at fewer samples than the beauty (:func:`guide_sample_count`): they carry no noise
  but their pixel coverage, so a fraction of the samples gives the denoiser what all of them did,
  at a fraction of the cost (issue 34: the guides traced with every sample cost +28 to +42 % of
  the vase's beauty). In the guide pass the specular chain of each camera ray (smooth
  dielectrics and conductors) is followed to its first non-specular hit, whose albedo (times the
  chain's tint: Fresnel transmittance and absorption) and normal are what a denoiser needs; the
  crack mask records whether that chain meets a crack wall. The chain takes the transmitted ray at
  glass (the reflected one under total internal reflection) rather than a random one, so the
  guides carry no noise of their own and can be handed to the denoiser as clean.
* Deterministic: a box reconstruction filter and a per-frame seed.
"""

from __future__ import annotations

import functools
import os
import time as clock
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from pipeline.render.variants import LLVM19

if "DRJIT_LIBLLVM_PATH" not in os.environ and Path(LLVM19).exists():
    # Before Dr.Jit starts its LLVM backend: the image's default LLVM 15 aborts the process.
    os.environ["DRJIT_LIBLLVM_PATH"] = LLVM19

import drjit as dr  # noqa: E402  (after the environment above)
import mitsuba as mi  # noqa: E402

from pipeline.geometry.crack_maps import same_maps
from pipeline.geometry.impact import crushed_face_levels, crushed_levels
from pipeline.geometry.object_frame import ObjectFrame, world_scale
from pipeline.geometry.shading import ShadedMesh
from pipeline.geometry.uv_atlas import box_texture_on_atlas
from pipeline.layers import LAYERS, RANKED
from pipeline.materials import KINDS
from pipeline.render.backend import KernelStats, RenderedFrame, RenderError
from pipeline.render.cryptomatte import face_parts, named_pieces, part_names
from pipeline.scene import procedural
from pipeline.scene.model import (
    NO_IMPACT,
    AreaLight,
    DirectionalLight,
    Environment,
    Material,
    PointLight,
    Scene,
    SceneObject,
    SpotLight,
)

#: Mesh parameter key names (Mitsuba's master renamed vertex_positions to positions): kept in one place.
POSITIONS_KEY, FACES_KEY, NORMALS_KEY, UVS_KEY = "vertex_positions", "faces", "vertex_normals", "vertex_texcoords"
#: The film layers of the Cryptomatte parts' coverage: ``crypto0000.Y``, ``crypto0001.Y`` ...
CRYPTO_PREFIX = "crypto"


def crypto_film_layer(part: int) -> str:
    """The film layer of Cryptomatte part ``part``'s coverage (one channel, ``Y``)."""
    return f"{CRYPTO_PREFIX}{part:04d}"


#: The Cryptomatte part of a sample that hit nothing (the environment: ID 0).
NO_PART = 2**32 - 1
#: Longest specular chain the auxiliary layers follow.
MAX_SPECULAR_CHAIN = 8
#: Which normal the N layer (and the denoiser) gets: the first non-specular hit's, or the first hit's.
NORMAL_MODES = ("chain", "first")


#: Prefix of the AOVs that carry second moments (``moments=True``).
MOMENT_PREFIX = "moment2_"
#: The guide pass's samples: one in this many of the beauty's, and at least GUIDE_MIN_SPP (never
#: more than the beauty's). Measured on the vase and the ice field at 16 spp (issue 34; the
#: numbers in docs/explanation/decisions.md): the pass costs a fixed 1.9 % of the beauty and
#: 2.2 % per sample, so 4 keep it under 10 %; 2 lost 9 % of the ice field's crack contrast.
GUIDE_SHARE = 4
GUIDE_MIN_SPP = 4


def guide_sample_count(spp: int) -> int:
    """Samples per pixel of the guide pass for a beauty of ``spp``: ``ceil(spp / GUIDE_SHARE)``,
    at least :data:`GUIDE_MIN_SPP`, at most ``spp``."""
    return max(1, min(int(spp), max(GUIDE_MIN_SPP, -(-int(spp) // GUIDE_SHARE))))


def limit_threads(count: int) -> None:
    """Render with at most ``count`` threads in this process (a farm worker's share of the cores).
    The image does not depend on it: samples are indexed by pixel, not by thread."""
    dr.set_thread_count(max(1, int(count)))


def _rgb(value: Sequence[float]) -> dict:
    return {"type": "rgb", "value": [float(c) for c in value]}


def bsdf_dict(material: Material, walls: bool = False) -> dict:
    """A Mitsuba BSDF for a resolved scene material (textures as bitmaps, baked when procedural);
    on crack ``walls``, under the material's relief (a ``normalmap`` of the baked relief)."""
    bsdf = _one_sided_bsdf_dict(material)
    if walls and material.relief is not None:
        relief = material.relief
        normals = procedural.relief_normals(relief.resolution, relief.seed, relief.strength)
        texture = {"type": "bitmap", "bitmap": mi.Bitmap(normals), "raw": True, "filter_type": "bilinear", "wrap_mode": "repeat"}
        bsdf = {"type": "normalmap", "normalmap": texture, "bsdf": bsdf}
    return {"type": "twosided", "bsdf": bsdf} if material.two_sided else bsdf


#: Roughness of the crushed walls at the zone's edge where the crack material is smooth: nearly a
#: mirror, so the zone fades into the clear walls around it.
CLEAR_EDGE_ROUGHNESS = 0.01
#: Steps of roughness the crushed walls take from the zone's edge to the impact (one shape each).
CRUSHED_LEVELS = 3


def crushed_roughness(material: Material, weight: float) -> float:
    """Roughness of crushed crack walls of ``weight`` in [0, 1]: from the crack material's own
    (or nearly a mirror, :data:`CLEAR_EDGE_ROUGHNESS`, for a smooth one) at 0 to the kind's
    ``crushed_roughness`` at 1 (GGX alpha)."""
    edge = material.roughness if material.roughness is not None else CLEAR_EDGE_ROUGHNESS
    crushed = max(edge, KINDS[material.type].crushed_roughness)
    return float(edge + min(max(weight, 0.0), 1.0) * (crushed - edge))


def crushed_bsdf_dict(material: Material, level: int) -> dict:
    """The BSDF of the crushed crack walls of ``level`` (1..:data:`CRUSHED_LEVELS`): the crack
    material, rough as :func:`crushed_roughness` at the level's middle weight, under its relief.

    Steps of constant roughness, not one BSDF whose roughness (or ``blendbsdf`` weight) is a
    per-vertex ``mesh_attribute``: under Mitsuba 3.9's ``volpath`` (tinted or scattering glass)
    a ``mesh_attribute`` texture returns NaN samples (23 to 29 NaN pixels in four 96x54 renders of
    256 spp of the vase's impact, measured; none under ``path``, none with constant roughness)."""
    weight = (level - 0.5) / CRUSHED_LEVELS
    return bsdf_dict(replace(material, roughness=crushed_roughness(material, weight)), walls=True)


def crushable(spec: SceneObject) -> bool:
    """Whether an object's crack walls can have a crushed zone (a glass or ice crack material and
    a crack whose impact is not turned off): its frames then carry a third shape."""
    return KINDS[spec.crack_material.type].family == "dielectric" and any(c.impact != NO_IMPACT for c in spec.cracks)


def _one_sided_bsdf_dict(material: Material, colour: dict | None = None) -> dict:
    kind = KINDS[material.type]
    family = kind.family
    if family == "dielectric":
        if material.roughness is not None:
            return {"type": "roughdielectric", "int_ior": material.ior, "ext_ior": 1.0, "alpha": material.roughness}
        return {"type": "dielectric", "int_ior": material.ior, "ext_ior": 1.0}
    colour = colour or _texture_dict(material) or _rgb(material.color)
    if family == "conductor":
        if material.roughness is None:
            return {"type": "conductor", "material": kind.conductor, "specular_reflectance": colour}
        return {"type": "roughconductor", "material": kind.conductor, "alpha": material.roughness, "specular_reflectance": colour}
    if family == "plastic":
        if material.roughness is None:
            return {"type": "plastic", "int_ior": material.ior, "diffuse_reflectance": colour}
        return {"type": "roughplastic", "int_ior": material.ior, "alpha": material.roughness, "diffuse_reflectance": colour}
    return {"type": "diffuse", "reflectance": colour}


def texture_tile(material: Material) -> np.ndarray | None:
    """``(h, w, 3)`` the material's texture as one repeat (a file's pixels, or the procedural
    texture baked), None without one."""
    texture = material.texture
    if texture is None:
        return None
    if texture.kind == "file":
        return np.array(mi.Bitmap(str(texture.file)).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, False))
    return procedural.baked_texture(texture.kind, texture.resolution, texture.seed, material.color)


def map_bsdf_dict(material: Material, crack_material: Material, mask, height, colour: dict | None = None) -> dict:
    """The BSDF of a surface whose cracks are drawn as maps (issue 39): the crack material where
    ``mask`` (a texture over the surface's atlas) is 1, the surface's where it is 0, under a
    bump map of ``height`` (world units). ``colour`` replaces the surface material's texture (its
    box-projected one moved into the atlas)."""
    surface = _one_sided_bsdf_dict(material, colour)
    crack = _one_sided_bsdf_dict(replace(crack_material, texture=None))
    bsdf = {
        "type": "bumpmap",
        "arg": height,
        "scale": 1.0,
        "bsdf": {"type": "blendbsdf", "weight": mask, "bsdf_0": surface, "bsdf_1": crack},
    }
    return {"type": "twosided", "bsdf": bsdf} if material.two_sided else bsdf


def _texture_dict(material: Material) -> dict | None:
    texture = material.texture
    if texture is None:
        return None
    if texture.kind == "file":
        return {"type": "bitmap", "filename": str(texture.file), "filter_type": "bilinear", "wrap_mode": "repeat"}
    image = procedural.baked_texture(texture.kind, texture.resolution, texture.seed, material.color)
    return {"type": "bitmap", "bitmap": mi.Bitmap(image), "raw": True, "filter_type": "bilinear", "wrap_mode": "repeat"}


def medium_dict(material: Material) -> dict | None:
    """The interior of a tinted or scattering dielectric (rendered with ``volpath``), else None:
    absorption ``σ_a`` from the tint, scattering ``σ_s = 1 / scatter`` (grey, forward: HG g 0.6)."""
    if not material.has_medium:
        return None
    sigma_a = np.array(material.absorption())
    sigma_s = np.full(3, 1.0 / material.scatter) if material.scatter is not None else np.zeros(3)  # sigma_t > 0 where it scatters
    sigma_t = sigma_a + sigma_s
    largest = float(sigma_t.max())
    # Mitsuba reads an RGB value as a reflectance (at most 1): give its shape and scale it.
    medium = {"type": "homogeneous", "albedo": 0.0, "sigma_t": _rgb(sigma_t / largest), "scale": largest}
    if material.scatter is not None:
        medium.update(albedo=_rgb(sigma_s / sigma_t), phase={"type": "hg", "g": 0.6})
    return medium


def _look_at(mi, origin: Sequence[float], target: Sequence[float]):
    direction = np.subtract(target, origin)
    up = [0.0, 0.0, 1.0] if abs(direction[2]) < 0.999 * np.linalg.norm(direction) else [0.0, 1.0, 0.0]
    return mi.ScalarTransform4f().look_at(origin=list(origin), target=list(target), up=up)


def light_dicts(mi, light, index: int) -> dict[str, dict]:
    """Scene-dictionary entries for one light (two for a two-sided area light)."""
    name = f"light{index}"
    if isinstance(light, DirectionalLight):
        return {name: {"type": "directional", "direction": list(light.direction), "irradiance": _rgb(light.irradiance)}}
    if isinstance(light, PointLight):
        return {name: {"type": "point", "position": list(light.position), "intensity": _rgb(light.intensity)}}
    if isinstance(light, SpotLight):
        return {
            name: {
                "type": "spot",
                "to_world": _look_at(mi, light.position, light.target),
                "intensity": _rgb(light.intensity),
                "cutoff_angle": light.cutoff_angle,
                "beam_width": light.beam_width,
            }
        }
    assert isinstance(light, AreaLight)
    emitter = {"type": "area", "radiance": _rgb(light.radiance)}
    black = {"type": "diffuse", "reflectance": _rgb((0.0, 0.0, 0.0))}  # a light is not lit itself
    if light.shape == "sphere":
        return {
            name: {"type": "sphere", "center": list(light.position), "radius": light.size[0], "emitter": emitter, "bsdf": black}
        }
    frame = _look_at(mi, light.position, light.target)
    if light.shape == "rectangle":
        shape = {
            "type": "rectangle",
            "to_world": frame @ mi.ScalarTransform4f().scale([0.5 * light.size[0], 0.5 * light.size[1], 1.0]),
        }
    else:
        shape = {"type": "disk", "to_world": frame @ mi.ScalarTransform4f().scale([light.size[0], light.size[0], 1.0])}
    entries = {name: {**shape, "emitter": emitter, "bsdf": black}}
    if light.two_sided:
        entries[f"{name}_back"] = {**shape, "flip_normals": True, "emitter": dict(emitter), "bsdf": dict(black)}
    return entries


def environment_dict(mi, environment: Environment) -> dict:
    if environment.type == "envmap":
        # Mitsuba's lat-long maps have +y up; crackle's world has +z up.
        to_world = mi.ScalarTransform4f().rotate([0, 0, 1], environment.rotation) @ mi.ScalarTransform4f().rotate([1, 0, 0], 90.0)
        return {"type": "envmap", "filename": str(environment.file), "scale": environment.strength, "to_world": to_world}
    if environment.type == "sunsky":
        return {
            "type": "sunsky",
            "sun_direction": list(environment.sun_direction),
            "turbidity": environment.turbidity,
            "sun_scale": environment.sun_scale,
            "sky_scale": environment.sky_scale,
            "albedo": environment.albedo,
        }
    return {"type": "constant", "radiance": _rgb(environment.radiance)}


def environment_map(environment: Environment, variant: str, width: int, height: int, samples: int = 4) -> np.ndarray:
    """The environment as a latitude-longitude map ``(height, width, 3)`` float32 of radiance, for
    a renderer that takes an image (a USD ``DomeLight``) where the scene has a sky: each pixel the
    mean of ``samples x samples`` directions over it (the sun is about a pixel wide at 1024 x 512,
    so sampling one direction per pixel would lose it or double it). The map's own axes are the
    OpenEXR convention (pole +y, centre column +z, Mitsuba's envmap too), turned into the world by
    :func:`pipeline.export.shot.environment_frame` of rotation 0."""
    from pipeline.export.shot import environment_frame

    mi.set_variant(variant)
    emitter = mi.load_dict(environment_dict(mi, environment))
    rows, columns, sub_row, sub_column = np.meshgrid(
        np.arange(height), np.arange(width), np.arange(samples), np.arange(samples), indexing="ij"
    )
    u = (columns + (sub_column + 0.5) / samples) / width
    v = (rows + (sub_row + 0.5) / samples) / height
    theta, phi = np.pi * v.ravel(), 2.0 * np.pi * u.ravel()
    local = np.stack([np.sin(phi) * np.sin(theta), np.cos(theta), -np.cos(phi) * np.sin(theta)], axis=1)
    world = local @ environment_frame(0.0)[:3, :3].T
    interaction = dr.zeros(mi.SurfaceInteraction3f, len(world))
    interaction.wi = mi.Vector3f(*[mi.Float(np.ascontiguousarray(-world[:, k], dtype=np.float32)) for k in range(3)])
    radiance = emitter.eval(interaction)
    values = np.stack([np.asarray(radiance[k]) for k in range(3)], axis=1)
    return values.reshape(height, width, samples * samples, 3).mean(axis=2).astype(np.float32)


@functools.cache
def _auxiliary_integrator_class(variant: str):
    """The integrator class of ``variant``, defined once it is set (its base class depends on it)."""

    class AuxiliaryIntegrator(mi.SamplingIntegrator):
        """The beauty pass (Mitsuba's path tracer, with a clamp or second moments) or the guide
        pass (the auxiliary layers, no radiance) of a frame.

        Args:
            inner: the beauty integrator (``path`` or ``volpath``).
            layers: which of albedo, N, depth, crack, cryptomatte to produce.
            crack_shapes: the crack-wall shapes.
            parts: the Cryptomatte parts' names (:func:`pipeline.render.cryptomatte.part_names`);
                the ``cryptomatte`` layer is one coverage channel per part.
            shape_parts: ``(shape, part index)`` of the shapes wholly in one part.
            split_shapes: ``(shape, name)`` of the shapes whose faces lie in several parts (an
                object's pieces): :meth:`set_face_parts` gives each face's part, every frame.
            map_shapes: ``(shape, mask texture, crack part index)`` of surfaces with cracks drawn
                as maps: where the mask is over one half, a sample is on the crack (mask, mattes).
            absorbers: ``(shape, σ_a RGB)`` of the shapes of absorbing objects.
            normal_mode: one of :data:`NORMAL_MODES`.
            scalar: a scalar variant (one sample at a time).
            clamp: largest radiance one sample may carry (0: none); the colour's hue is kept.
            moments: also produce each value's square (``moment2_<layer>``, the beauty's too): the
                film's mean of them is the samples' second moment, from which a reference render
                estimates each pixel's noise.
            beauty: trace the beauty (the beauty pass: then ``layers`` is empty); without it the
                radiance is 0 and only the layers are traced (the guide pass).
        """

        def __init__(
            self,
            inner,
            layers: tuple[str, ...],
            crack_shapes: list,
            absorbers: list,
            parts: list,
            shape_parts: list,
            split_shapes: list,
            map_shapes: list,
            normal_mode: str,
            scalar: bool,
            clamp: float = 0.0,
            moments: bool = False,
            beauty: bool = True,
        ) -> None:
            super().__init__(mi.Properties())
            self.inner = inner
            self.beauty = beauty
            self.moments = moments
            self.clamp = clamp
            self.layers = layers
            self.crack_shapes = crack_shapes
            self.parts = parts
            self.shape_parts = shape_parts
            self.split_shapes = split_shapes
            self.map_shapes = map_shapes
            self.face_parts: dict = {}
            self.absorbers = absorbers
            self.normal_mode = normal_mode
            self.scalar = scalar

        def aov_names(self) -> list[str]:
            names = [name for layer in self.layers for name in self._channel_names(layer)]
            if self.moments and self.beauty:
                names += [f"{MOMENT_PREFIX}beauty.{c}" for c in ("R", "G", "B")]
            if self.moments:
                names += [f"{MOMENT_PREFIX}{layer}.{c}" for layer in self._averaged() for c in LAYERS[layer].channels]
            return names

        def _channel_names(self, layer: str) -> list[str]:
            if layer == "cryptomatte":
                # One single-channel layer per part: Bitmap.split() reorders the channels of one
                # layer named cryptomatte.0000 ... (measured: 0, 5, 4, 3, 2, 1 for six).
                return [f"{crypto_film_layer(k)}.Y" for k in range(len(self.parts))]
            return list(LAYERS[layer].channel_names())

        def _averaged(self) -> list[str]:
            """The layers that are per-pixel means with second moments (not the ranked ones)."""
            return [layer for layer in self.layers if layer not in RANKED]

        def set_face_parts(self, buffers: dict[str, np.ndarray]) -> None:
            """Each split shape's ``(faces,)`` uint32 part index per face, for this frame."""
            self.face_parts = {
                name: (values if self.scalar else mi.UInt32(aligned(values, np.uint32))) for name, values in buffers.items()
            }

        def _part(self, si):
            """The Cryptomatte part ``si`` lies on (:data:`NO_PART` where it hit nothing)."""
            if self.scalar:
                if not bool(si.is_valid()):
                    return NO_PART
                held = next((k for shape, k in self.shape_parts if si.shape == shape), None)
                for shape, mask, crack_part in self.map_shapes:
                    if si.shape == shape and mask.eval_1(si) > 0.5:
                        held = crack_part
                if held is not None:
                    return held
                name = next((name for shape, name in self.split_shapes if si.shape == shape), None)
                return NO_PART if name is None else int(self.face_parts[name][int(si.prim_index)])
            part = mi.UInt32(NO_PART)
            for shape, k in self.shape_parts:
                part = dr.select(si.shape == mi.ShapePtr(shape), mi.UInt32(k), part)
            for shape, name in self.split_shapes:
                here = si.shape == mi.ShapePtr(shape)
                part = dr.select(here, dr.gather(mi.UInt32, self.face_parts[name], si.prim_index, here), part)
            for shape, mask, crack_part in self.map_shapes:
                here = si.shape == mi.ShapePtr(shape)
                part = dr.select(here & (mask.eval_1(si, here) > 0.5), mi.UInt32(crack_part), part)
            return dr.select(si.is_valid(), part, mi.UInt32(NO_PART))

        def _is_crack(self, si):
            if self.scalar:
                if not bool(si.is_valid()):
                    return False
                on_map = any(si.shape == shape and mask.eval_1(si) > 0.5 for shape, mask, _ in self.map_shapes)
                return on_map or any(si.shape == shape for shape in self.crack_shapes)
            hit = mi.Bool(False)
            for shape in self.crack_shapes:
                hit |= si.shape == mi.ShapePtr(shape)
            for shape, mask, _ in self.map_shapes:
                here = si.shape == mi.ShapePtr(shape)
                hit |= here & (mask.eval_1(si, here) > 0.5)
            return hit & si.is_valid()

        def _absorption(self, si, direction):
            """``σ_a`` of the solid the ray travelled through to reach ``si`` (leaving it there)."""
            sigma = mi.Spectrum(0.0)
            leaving = dr.dot(direction, si.n) > 0
            for shape, coefficient in self.absorbers:
                if self.scalar:
                    if si.shape == shape and leaving:
                        sigma = mi.Spectrum(coefficient)
                else:
                    sigma = dr.select((si.shape == mi.ShapePtr(shape)) & leaving, mi.Spectrum(coefficient), sigma)
            return sigma

        def sample(self, scene, sampler, ray, medium=None, active=True):
            if not self.beauty:
                values = self._auxiliary(scene, sampler, ray, active)
                aovs = [value for layer in self.layers for value in values[layer]]
                if self.moments:
                    aovs += [value * value for layer in self._averaged() for value in values[layer]]
                return mi.Spectrum(0.0), mi.Bool(active), aovs
            L, valid, _ = self.inner.sample(scene, sampler, ray, medium, active)
            if self.clamp > 0:
                peak = dr.max(L)
                # Both sides are evaluated (eagerly on scalar variants): never divide by a zero peak.
                L = L * dr.select(peak > self.clamp, self.clamp / dr.maximum(peak, 1e-30), 1.0)
            if not self.moments:
                return L, valid, []
            return L, valid, [L[0] * L[0], L[1] * L[1], L[2] * L[2]]

        @dr.syntax
        def _auxiliary(self, scene, sampler, ray, active):
            """Albedo, normal, depth and crack mask of one camera sample (see the class docstring)."""
            ray = mi.Ray3f(ray)
            si = scene.ray_intersect(ray, active)
            ctx = mi.BSDFContext()
            tint = mi.Spectrum(1.0)
            depth = dr.select(si.is_valid(), si.t, 0.0)
            first_normal = dr.select(si.is_valid(), mi.Vector3f(si.sh_frame.n), mi.Vector3f(0.0))
            albedo = mi.Spectrum(0.0)
            normal = mi.Vector3f(0.0)
            crack = mi.Bool(False)
            ranked = "cryptomatte" in self.layers
            first_part = mi.UInt32(NO_PART)
            if ranked:
                first_part = self._part(si)
            crack_part = mi.UInt32(NO_PART)
            alive = mi.Bool(active)
            bounce = mi.UInt32(0)
            environment = scene.environment()
            while dr.hint(alive, max_iterations=MAX_SPECULAR_CHAIN, label="crackle_auxiliary"):
                # Both branches below use the same samples: sampler dimensions must not depend on the branch.
                u1 = sampler.next_1d()
                u2 = sampler.next_2d()
                if si.is_valid():
                    on_crack = self._is_crack(si)
                    if ranked:
                        # The first crack wall the chain meets claims the sample (the crack mask's rule).
                        crack_part = dr.select(on_crack & _negated(crack), self._part(si), crack_part)
                    crack |= on_crack
                    tint *= dr.exp(-self._absorption(si, ray.d) * si.t)
                    bsdf = si.bsdf(ray)
                    stop = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth) | (bounce >= MAX_SPECULAR_CHAIN - 1)
                    # At a delta surface u = 1 picks the transmitted ray (see below): one BSDF
                    # sample serves both branches (a second one per bounce cost the guide pass).
                    sample, weight = bsdf.sample(ctx, si, dr.select(stop, u1, 1.0), u2)
                    if stop:
                        reflectance = bsdf.eval_diffuse_reflectance(si)
                        # Glossy without a diffuse part (rough glass, rough metal): the directional
                        # albedo, estimated by one BSDF sample per camera sample.
                        estimate = dr.select(sample.pdf > 0, dr.minimum(weight, 1.0), 0.0)
                        reflectance = dr.select(dr.all(reflectance == 0.0), estimate, reflectance)
                        albedo = tint * reflectance
                        normal = mi.Vector3f(si.sh_frame.n)
                        alive = mi.Bool(False)
                    else:
                        # A delta surface: follow the transmitted ray (the reflected one only where
                        # light is totally reflected), deterministically, so that the guides carry
                        # no noise of their own; the tint takes the Fresnel transmittance.
                        transmitted = mi.has_flag(sample.sampled_type, mi.BSDFFlags.Transmission)
                        cos_theta = mi.Frame3f.cos_theta(si.wi)
                        eta = dr.select(cos_theta > 0, sample.eta, dr.rcp(sample.eta))
                        reflected_share = mi.fresnel(cos_theta, eta)[0]
                        tint *= dr.select(transmitted, 1.0 - reflected_share, weight)
                        ray = si.spawn_ray(si.to_world(sample.wo))
                        si = scene.ray_intersect(ray)
                        bounce += 1
                        alive = sample.pdf > 0
                else:
                    if environment is not None:
                        albedo = tint * dr.clip(environment.eval(si), 0.0, 1.0)
                    alive = mi.Bool(False)
            if self.normal_mode == "first":
                normal = first_normal
            part = dr.select(crack, crack_part, first_part)
            return {
                "cryptomatte": [dr.select(part == mi.UInt32(k), 1.0, 0.0) for k in range(len(self.parts))],
                "albedo": [albedo[0], albedo[1], albedo[2]],
                "N": [normal[0], normal[1], normal[2]],
                "depth": [depth],
                "crack": [dr.select(crack, 1.0, 0.0)],
            }

    return AuxiliaryIntegrator


class MitsubaRenderer:
    """Renders the frames of one scene; the Mitsuba scene is built once and updated per frame.

    Args:
        scene: the validated scene.
        layers: extra layers each frame carries (names of :data:`pipeline.layers.AOVS`).
        variant: a working variant (see :func:`choose_variant`).
        resolution, spp: overrides of the scene's settings.
        normal_mode: which normal the N layer holds (see :data:`NORMAL_MODES`).
        moments: also render the samples' second moments (reference renders).
        guide_spp: samples per pixel of the layers' own pass (the scene's ``render.guide_spp``,
            else :func:`guide_sample_count`, when None or 0, and the beauty's count with
            ``moments``; the beauty's count gives layers as fine as before issue 34).
    """

    def __init__(
        self,
        scene: Scene,
        layers: tuple[str, ...],
        variant: str,
        resolution: tuple[int, int] | None = None,
        spp: int | None = None,
        normal_mode: str = "chain",
        moments: bool = False,
        guide_spp: int | None = None,
    ) -> None:
        self.mi, self.dr = mi, dr
        self.moments = moments
        mi.set_variant(variant)
        self.variant = variant
        self.scene = scene
        self.layers = tuple(layer for layer in LAYERS if layer in layers)
        self.resolution = resolution or scene.render.resolution
        self.normal_mode = normal_mode
        settings = scene.render
        # The count asked for is the count used: where the sampler cannot stratify it, passes of
        # counts it can add up to it (sample_passes); Mitsuba's rounding warning is muted.
        level = mi.log_level()
        mi.set_log_level(mi.LogLevel.Error)
        try:
            self.spp = int(spp or settings.spp)

            def stratified(n: int) -> int:
                return int(mi.load_dict({"type": settings.sampler, "sample_count": n}).sample_count())

            self.passes = sample_passes(self.spp, stratified)
            # A render asked for its noise (a reference set's) takes every sample for the layers:
            # the check's crack-mask test is only as sharp as the mask (with a quarter of them, a
            # different crack passed as noise on the tiny ice field).
            # Cryptomatte coverage is a share of samples too: with a quarter of them an edge pixel
            # could only be 0, 1/4, 1/2 ... covered, too coarse a matte.
            every = moments or "cryptomatte" in self.layers
            chosen = int(guide_spp or settings.guide_spp or (self.spp if every else guide_sample_count(self.spp)))
            self.guide_spp = min(chosen, self.spp) if self.layers else 0
            self.guide_passes = sample_passes(self.guide_spp, stratified) if self.layers else ()
        finally:
            mi.set_log_level(level)
        self.absorbing = any(o.material.has_medium or o.crack_material.has_medium for o in scene.objects)
        self.integrator_name = "volpath" if self.absorbing else "path"
        self._inner = mi.load_dict({"type": self.integrator_name, "max_depth": settings.max_depth})
        self._textures: dict = {}
        self._mi_scene = None
        self._pieces: dict[str, tuple[int, ...]] = {}
        self._map_textures: dict = {}
        self._map_sources: dict = {}
        self._params = None
        self._integrator = None
        self._guide_integrator = None

    def settings(self) -> dict[str, str | int | float]:
        return {
            "renderer": f"mitsuba {self.mi.__version__}",
            "variant": self.variant,
            "sampler": self.scene.render.sampler,
            "spp": self.spp,
            "sampling": sampling_text(self.scene.render.sampler, self.passes),
            **(
                {"guideSpp": self.guide_spp, "guideSampling": sampling_text(self.scene.render.sampler, self.guide_passes)}
                if self.layers
                else {}
            ),
            "integrator": self.integrator_name,
            "maxDepth": int(self.scene.render.max_depth),
            "auxNormal": self.normal_mode,
            "clamp": float(self.scene.render.clamp),
        }

    # --- the scene description --------------------------------------------------------------------

    def _bsdf(self, material: Material, walls: bool = False, crushed: int = 0):
        key = (material, walls and material.relief is not None, crushed)
        if key not in self._textures:  # baked textures and BSDFs are made once per sequence
            self._textures[key] = self.mi.load_dict(
                crushed_bsdf_dict(material, crushed) if crushed else bsdf_dict(material, walls)
            )
        return self._textures[key]

    def _mesh(
        self,
        name: str,
        shaded: ShadedMesh,
        material: Material,
        interior,
        smooth: bool,
        textured: bool,
        walls: bool,
        crushed: int = 0,
        bsdf=None,
    ):
        mi = self.mi
        props = mi.Properties()
        props["bsdf"] = bsdf if bsdf is not None else self._bsdf(material, walls, crushed)
        if interior is not None:
            props["interior"] = interior
        vertices, faces, normals, uvs = _arrays(shaded, smooth, textured)
        mesh = mi.Mesh(name, len(vertices), len(faces), props=props, has_vertex_normals=smooth, has_vertex_texcoords=textured)
        params = mi.traverse(mesh)
        _assign(params, "", vertices, faces, normals, uvs)
        params.update()
        return mesh

    def _map_bsdf(self, item: ObjectFrame, spec: SceneObject):
        """The surface BSDF of an object with crack maps; its mask and height textures are kept
        (:attr:`_map_textures`) so later frames hand over new maps without a new scene."""
        mi = self.mi

        def bitmap(values: np.ndarray):
            return mi.load_dict(
                {"type": "bitmap", "bitmap": mi.Bitmap(values), "raw": True, "filter_type": "bilinear", "wrap_mode": "clamp"}
            )

        maps = item.maps
        scale = world_scale(spec.to_world())
        mask, height = bitmap(_map_image(maps.mask)), bitmap(_map_image(maps.height * scale))
        colour = None
        tile = texture_tile(spec.material)
        if tile is not None:
            key = ("atlas colour", item.name, maps.resolution)
            if key not in self._textures:
                repeat = spec.material.texture_repeat() / spec.scale
                image = box_texture_on_atlas(item.surface, np.linalg.inv(spec.to_world()), repeat, maps.resolution, tile)
                self._textures[key] = {"type": "bitmap", "bitmap": mi.Bitmap(image), "raw": True, "filter_type": "bilinear"}
            colour = self._textures[key]
        self._map_textures[item.name] = (mask, height, scale)
        self._map_sources[item.name] = maps
        return mi.load_dict(map_bsdf_dict(spec.material, spec.crack_material, mask, height, colour))

    def _update_maps(self, item: ObjectFrame) -> None:
        """Hand an object's crack maps of this frame to its textures (not when they are the
        frame before's: a finished crack's maps are megabytes to upload for nothing)."""
        before = self._map_sources.get(item.name)
        if before is not None and same_maps(before, item.maps):
            return
        self._map_sources[item.name] = item.maps
        mask, height, scale = self._map_textures[item.name]
        for texture, values in ((mask, item.maps.mask), (height, item.maps.height * scale)):
            params = self.mi.traverse(texture)
            params["data"] = self.mi.TensorXf(_map_image(values))
            params.update()

    def _sensor(self, time: float) -> dict:
        width, height = self.resolution
        camera = self.scene.camera
        key = camera.at(time)
        sensor = {
            "type": "thinlens" if camera.thin_lens else "perspective",
            "fov": camera.fov,
            "fov_axis": "x",
            "to_world": self.mi.ScalarTransform4f().look_at(origin=list(key.origin), target=list(key.target), up=list(key.up)),
            "film": {
                "type": "hdrfilm",
                "width": width,
                "height": height,
                "rfilter": {"type": "box"},
                "component_format": "float32",
                "pixel_format": "rgba",
            },
            "sampler": {"type": self.scene.render.sampler, "sample_count": self.passes[0]},
        }
        if camera.thin_lens:
            sensor.update(aperture_radius=max(key.aperture_radius, 1e-9), focus_distance=key.focus_distance)
        return sensor

    def _scene_dict(self, objects: Sequence[ObjectFrame], time: float) -> dict:
        mi = self.mi
        scene = {"type": "scene", "sensor": self._sensor(time), "environment": environment_dict(mi, self.scene.environment)}
        for k, light in enumerate(self.scene.lights):
            scene.update(light_dicts(mi, light, k))
        specs = {spec.name: spec for spec in self.scene.objects}
        for item in objects:
            spec = specs[item.name]
            interior_spec = medium_dict(spec.material)
            interior = mi.load_dict(interior_spec) if interior_spec else None
            scene[f"{item.name}_surface"] = self._mesh(
                f"{item.name}_surface",
                item.surface,
                spec.material,
                interior,
                spec.smooth,
                spec.material.texture_repeat() is not None or item.maps is not None,
                False,
                bsdf=self._map_bsdf(item, spec) if item.maps is not None else None,
            )
            for part, walls, crushed, _ in _wall_parts(spec, item.crack):
                scene[f"{item.name}_{part}"] = self._mesh(
                    f"{item.name}_{part}",
                    walls,
                    spec.crack_material,
                    interior,
                    False,
                    spec.crack_material.texture_repeat(walls=True) is not None,
                    True,
                    crushed,
                )
        return scene

    def _make_integrators(self):
        """The beauty pass's integrator, and the guide pass's (None without layers)."""
        clamp = self.scene.render.clamp
        guides = self._make_integrator(self.layers, beauty=False) if self.layers else None
        if not clamp and not self.moments:
            return self._inner, guides
        return self._make_integrator((), beauty=True), guides

    def _make_integrator(self, layers: tuple[str, ...], beauty: bool):
        shapes = {shape.id(): shape for shape in self._mi_scene.shapes()}
        specs = {spec.name: spec for spec in self.scene.objects}
        crack_shapes = [shape for key, shape in shapes.items() if key.endswith("_crack")]
        parts = part_names(self.scene, self._pieces)
        index = {name: k for k, name in enumerate(parts)}
        shape_parts, split_shapes = [], []
        for spec in self.scene.objects:
            for part in ("surface", *WALL_PARTS):
                key = f"{spec.name}_{part}"
                if key not in shapes:
                    continue
                if spec.name in self._pieces:
                    split_shapes.append((shapes[key], key))
                else:
                    shape_parts.append((shapes[key], index[spec.name if part == "surface" else f"{spec.name}/crack"]))
        map_shapes = [
            (shapes[f"{name}_surface"], textures[0], index[f"{name}/crack"]) for name, textures in self._map_textures.items()
        ]
        absorbers = []
        for name, spec in specs.items():
            if spec.material.absorbing:
                for part in ("surface", *WALL_PARTS):
                    if f"{name}_{part}" in shapes:
                        absorbers.append((shapes[f"{name}_{part}"], list(spec.material.absorption())))
        integrator_class = _auxiliary_integrator_class(self.variant)
        return integrator_class(
            self._inner,
            layers,
            crack_shapes,
            absorbers,
            parts,
            shape_parts,
            split_shapes,
            map_shapes,
            self.normal_mode,
            self.variant.startswith("scalar"),
            self.scene.render.clamp,
            self.moments,
            beauty,
        )

    # --- frames -----------------------------------------------------------------------------------

    def _update(self, objects: Sequence[ObjectFrame], time: float) -> None:
        mi = self.mi
        if self._mi_scene is None:
            # The parts the ID mattes tell apart stay those of the first frame (named pieces are
            # the same at every frame of a sequence).
            self._pieces = named_pieces(objects)
        if self._mi_scene is None or self.variant.startswith("scalar"):
            self._mi_scene = mi.load_dict(self._scene_dict(objects, time))
            self._params = mi.traverse(self._mi_scene)
            self._integrator, self._guide_integrator = self._make_integrators()
            self._set_face_parts(objects)
            return
        params = self._params
        specs = {spec.name: spec for spec in self.scene.objects}
        for item in objects:
            spec = specs[item.name]
            surface_textured = spec.material.texture_repeat() is not None or item.maps is not None
            _assign(params, f"{item.name}_surface.", *_arrays(item.surface, spec.smooth, surface_textured))
            if item.maps is not None:
                self._update_maps(item)
            textured = spec.crack_material.texture_repeat(walls=True) is not None
            for part, walls, _, _ in _wall_parts(spec, item.crack):
                _assign(params, f"{item.name}_{part}.", *_arrays(walls, False, textured))
        key = self.scene.camera.at(time)
        params["sensor.to_world"] = mi.Transform4f(
            mi.ScalarTransform4f().look_at(origin=list(key.origin), target=list(key.target), up=list(key.up))
        )
        if self.scene.camera.thin_lens:
            params["sensor.aperture_radius"] = max(key.aperture_radius, 1e-9)
            params["sensor.focus_distance"] = key.focus_distance
        params.update()
        self._set_face_parts(objects)

    def _set_face_parts(self, objects: Sequence[ObjectFrame]) -> None:
        """Hand the guide pass each split shape's part per face (objects with pieces)."""
        if self._guide_integrator is None or "cryptomatte" not in self.layers or not self._pieces:
            return
        parts = self._guide_integrator.parts
        buffers = {}
        for item in objects:
            if item.name not in self._pieces:
                continue
            spec = next(spec for spec in self.scene.objects if spec.name == item.name)
            buffers[f"{item.name}_surface"] = face_parts(parts, item.name, item.surface_pieces, False, len(item.surface.faces))
            walls = face_parts(parts, item.name, item.crack_pieces, True, len(item.crack.faces))
            for part, _, _, chosen in _wall_parts(spec, item.crack):
                buffers[f"{item.name}_{part}"] = walls[chosen]
        for name, values in buffers.items():
            # An empty mesh renders as a one-triangle placeholder; two entries keep every buffer
            # a real array (Dr.Jit may fold a gather from one element into another kernel).
            if len(values) < 2:
                buffers[name] = np.concatenate([values, np.full(2 - len(values), NO_PART, dtype=np.uint32)])
        self._guide_integrator.set_face_parts(buffers)

    def render(self, objects: Sequence[ObjectFrame], time: float, seed: int) -> RenderedFrame:
        """Render one frame of ``objects`` at ``time`` with sampler seed ``seed``."""
        recording = not self.variant.startswith("scalar")
        if recording:
            # The kernel history says what the frame compiled (issue 34): recorded for the frame only.
            recorded_before = self.dr.flag(self.dr.JitFlag.KernelHistory)
            self.dr.set_flag(self.dr.JitFlag.KernelHistory, True)
            self.dr.kernel_history()
        try:
            return self._render(objects, time, seed)
        finally:
            if recording:
                self.dr.set_flag(self.dr.JitFlag.KernelHistory, recorded_before)

    def _render(self, objects: Sequence[ObjectFrame], time: float, seed: int) -> RenderedFrame:
        began = clock.perf_counter()
        try:
            self._update(objects, time)
        except RuntimeError as error:
            raise RenderError(f"Mitsuba refused the scene at t = {time:.4g} s: {error}") from None
        build_seconds = clock.perf_counter() - began
        started = clock.perf_counter()
        parts = self._render_passes(self._integrator, self.passes, seed, time)
        guide_seconds = 0.0
        if self._guide_integrator is not None:
            guide_started = clock.perf_counter()
            parts.update(self._render_passes(self._guide_integrator, self.guide_passes, seed, time, with_root=False))
            guide_seconds = clock.perf_counter() - guide_started
        beauty = parts.get("<root>")
        height, width = beauty.shape[:2]
        layers: dict[str, np.ndarray] = {}
        for layer in self.layers:
            if layer == "cryptomatte":
                count = len(self._guide_integrator.parts)
                values = np.stack([parts[crypto_film_layer(k)].reshape(height, width) for k in range(count)], axis=-1)
            else:
                values = parts[layer]
            layers[layer] = values.reshape(height, width, -1)
        averaged = tuple(layer for layer in self.layers if layer not in RANKED)
        moments = {
            name: parts[f"{MOMENT_PREFIX}{name}"].reshape(height, width, -1) for name in ("beauty",) + averaged if self.moments
        }
        seconds = clock.perf_counter() - started
        # Meshes change size every frame: Dr.Jit's allocation cache would keep every size it saw.
        self.dr.flush_malloc_cache()
        return RenderedFrame(beauty, layers, seconds, moments, build_seconds, self._kernel_stats(), guide_seconds)

    def _kernel_stats(self) -> KernelStats:
        if self.variant.startswith("scalar"):
            return KernelStats()
        jit = [entry for entry in self.dr.kernel_history() if str(entry.get("type")).endswith("JIT")]
        compiled = [entry for entry in jit if not entry.get("cache_hit") and not entry.get("cache_disk")]
        from_disk = [entry for entry in jit if entry.get("cache_disk")]
        milliseconds = sum(entry.get("codegen_time", 0.0) for entry in compiled) + sum(
            entry.get("backend_time", 0.0) for entry in compiled + from_disk
        )
        # A render kernel runs one lane per camera sample of its pass.
        width, height = self.resolution
        launches = {width * height * count for count in self.passes + self.guide_passes}
        rendering = [entry for entry in compiled if entry.get("size") in launches]
        return KernelStats(len(jit), len(compiled), len(from_disk), milliseconds / 1000.0, len(rendering))

    def _render_passes(
        self, integrator, passes: tuple[int, ...], seed: int, time: float, with_root: bool = True
    ) -> dict[str, np.ndarray]:
        """The film's channels (``<root>``, unless not ``with_root``, and each AOV) of ``passes``
        renders mixed into one."""
        parts: dict[str, np.ndarray] = {}
        total = sum(passes)
        for number, count in enumerate(passes):
            try:
                self.mi.render(self._mi_scene, integrator=integrator, seed=pass_seed(seed, number), spp=count)
                self.dr.sync_thread()
            except RuntimeError as error:
                raise RenderError(f"Mitsuba failed to render the frame at t = {time:.4g} s: {error}") from None
            bitmap = self._mi_scene.sensors()[0].film().bitmap()
            # Every layer is a per-pixel mean of its samples (box filter): passes mix by their counts.
            share = count / total
            for name, layer in bitmap.split():
                if name == "<root>" and not with_root:
                    continue  # the guide pass's radiance is 0: not worth a copy per frame
                values = np.array(layer, dtype=np.float32)
                parts[name] = values if len(passes) == 1 else parts.get(name, 0.0) + np.float32(share) * values
        return parts

    def close(self) -> None:
        self._mi_scene = self._params = self._integrator = self._guide_integrator = None
        self._textures.clear()
        self._map_textures.clear()
        self._map_sources.clear()


def sample_passes(spp: int, stratified_count: Callable[[int], int]) -> tuple[int, ...]:
    """Sample counts, largest first, that add up to ``spp`` and that the sampler stratifies as
    asked: ``stratified_count(n)`` is the count it would take for ``n`` (multijitter takes 35 for
    32, so 32 is 30 + 2). Their renders, mixed by their counts, are one render of ``spp`` samples.

    Raises:
        RenderError: the sampler stratifies no count up to what is left (not even 1).
    """
    passes, left = [], spp
    while left > 0:
        count = next((n for n in range(left, 0, -1) if stratified_count(n) == n), None)
        if count is None:
            raise RenderError(f"the sampler cannot take {left} samples exactly; use another sampler")
        passes.append(count)
        left -= count
    return tuple(passes)


def pass_seed(seed: int, number: int) -> int:
    """The sampler seed of pass ``number`` of a frame: the frame's own for the first (so a count
    stratified in one pass renders as it always did), derived from it for the rest."""
    if number == 0:
        return seed
    return int(np.random.SeedSequence([seed, number]).generate_state(1)[0] % (2**31 - 1))


def sampling_text(sampler: str, passes: tuple[int, ...]) -> str:
    """How a frame was sampled, for its header: ``multijitter 30 + 2 (32 spp)``."""
    return f"{sampler} {' + '.join(map(str, passes))}" + (f" ({sum(passes)} spp)" if len(passes) > 1 else "")


#: The shapes of an object's crushed crack walls, one per roughness step: ``<object>_crushed1_crack``
#: ... (crack shapes too: their names end in ``_crack``).
CRUSHED_PARTS = tuple(f"crushed{level}_crack" for level in range(1, CRUSHED_LEVELS + 1))
#: Every crack-wall shape an object may have: the clear walls, then the crushed steps.
WALL_PARTS = ("crack", *CRUSHED_PARTS)


def _wall_parts(spec: SceneObject, walls: ShadedMesh) -> list[tuple[str, ShadedMesh, int, np.ndarray]]:
    """An object's crack-wall shapes: ``(part, mesh, crushed level, faces)`` (level 0: the clear
    walls; ``faces`` the indices of ``walls``' faces the mesh holds, in its order); the crushed
    steps only where the object can have them (:func:`crushable`), then always (placeholders
    while nothing is crushed), so the scene keeps its shapes from frame to frame."""
    if not crushable(spec):
        return [("crack", walls, 0, np.arange(len(walls.faces)))]
    meshes = crushed_levels(walls, CRUSHED_LEVELS)
    levels = crushed_face_levels(walls, CRUSHED_LEVELS)
    names = ("crack", *CRUSHED_PARTS)
    return [(names[level], mesh, level, np.flatnonzero(levels == level)) for level, mesh in enumerate(meshes)]


def _arrays(shaded: ShadedMesh, smooth: bool, textured: bool):
    """Positions, faces, normals and UVs for a Mitsuba mesh; a degenerate one-triangle placeholder
    for an empty mesh (zero faces break the LLVM variant); normals/UVs only where the mesh has them."""
    if len(shaded.faces):
        vertices, faces = shaded.vertices, shaded.faces
        normals = shaded.normals if smooth else None
        uvs = shaded.uvs if textured else None
        if smooth and normals is None:
            normals = np.tile([0.0, 0.0, 1.0], (len(vertices), 1))
        if textured and uvs is None:
            uvs = np.zeros((len(vertices), 2))
    else:
        vertices, faces = np.zeros((3, 3)), np.array([[0, 1, 2]])
        normals = np.tile([0.0, 0.0, 1.0], (3, 1)) if smooth else None
        uvs = np.zeros((3, 2)) if textured else None
    return vertices, faces, normals, uvs


#: Bytes a buffer handed to Dr.Jit starts on a multiple of. A buffer that does not is fetched
#: with scalar gathers instead of packet gathers: another kernel, compiled again (issue 34: the
#: ice field compiled its 14,000-operation kernel at 3 of 12 frames, 3.4 s each, as numpy's
#: allocations happened to fall).
ALIGNMENT = 64


def aligned(values: np.ndarray, dtype) -> np.ndarray:
    """``values`` as a C-contiguous 1-D array of ``dtype`` whose data starts on an
    :data:`ALIGNMENT`-byte boundary (a copy where it does not already)."""
    flat = np.ascontiguousarray(values, dtype=dtype).ravel()
    if flat.ctypes.data % ALIGNMENT == 0:
        return flat
    buffer = np.empty(flat.size + ALIGNMENT // flat.itemsize, dtype=flat.dtype)
    start = (-buffer.ctypes.data % ALIGNMENT) // flat.itemsize
    out = buffer[start : start + flat.size]
    out[...] = flat
    return out


def _assign(
    params, prefix: str, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None, uvs: np.ndarray | None
) -> None:
    """Set a mesh's positions, faces, normals and UVs together, in the array types of the current
    variant (Dr.Jit arrays on llvm/cuda, dynamic scalar arrays on scalar variants)."""

    def put(key: str, values: np.ndarray, dtype) -> None:
        full = prefix + key
        params[full] = type(params[full])(aligned(values, dtype))

    put(POSITIONS_KEY, vertices, np.float32)
    put(FACES_KEY, faces, np.uint32)
    if normals is not None:
        put(NORMALS_KEY, normals, np.float32)
    if uvs is not None:
        put(UVS_KEY, uvs, np.float32)


def _map_image(values: np.ndarray) -> np.ndarray:
    """A single-channel crack map as a Mitsuba bitmap's ``(r, r, 1)`` float32 (64-byte aligned)."""
    flat = aligned(values, np.float32)
    return flat.reshape(values.shape[0], values.shape[1], 1)


def _negated(mask):
    """Logical not of a mask: ``~`` on a Dr.Jit mask, ``not`` on a scalar variant's Python bool
    (where ``~True`` is the integer -2)."""
    return (not mask) if isinstance(mask, bool) else ~mask
