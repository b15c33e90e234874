"""The scene model: renderer-agnostic, frozen, fully resolved (every default filled in).

A scene names objects (a mesh file or a built-in primitive, a transform, a material, cracks), a
camera with keyframes, lights, an environment and render settings. :mod:`pipeline.scene.loader`
reads and validates ``scenes/*.toml`` into these types; the schema is in ``scenes/README.md``.
Positions and directions are world space, lengths world units (metres where a physical camera
needs them), times seconds, angles degrees, colours linear RGB.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.errors import CrackleError
from pipeline.geometry.primitives import PRIMITIVE_SIZES
from pipeline.materials import KINDS

VERSION = 1
VARIANTS = ("auto", "cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")
#: Samplers a scene may choose; multijitter (stratified, unbiased) is the default. A count it cannot
#: stratify in one pass is rendered in passes it can (32: 30 + 2); EXR headers record the passes.
#: How a crack is drawn (:attr:`CrackSpec.lod`).
LODS = ("geometry", "maps", "auto")
SAMPLERS = ("multijitter", "stratified", "independent")
DENOISE_QUALITIES = ("high", "balanced", "fast")
#: Built-in meshes (the one table of them is :data:`pipeline.geometry.primitives.PRIMITIVE_SIZES`).
PRIMITIVES = tuple(PRIMITIVE_SIZES)


class SceneError(CrackleError):
    """A scene description is invalid."""


#: ``render.color_space`` values (pipeline.render.color converts between them).
COLOR_SPACE_NAMES = ("rec709", "acescg")


@dataclass(frozen=True)
class RenderSettings:
    """How frames are rendered.

    Attributes:
        resolution: ``(width, height)`` pixels.
        spp: samples per pixel, used exactly (in several stratified passes where one cannot take it).
        max_depth: longest light path (glass and ice want 16 or more).
        frames: first and last frame, inclusive.
        fps: frames per second: frame ``n`` is at ``n / fps`` seconds.
        variant: Mitsuba variant, or ``auto``.
        aovs: extra layers to write (see :data:`pipeline.layers.AOVS`).
        sampler: one of :data:`SAMPLERS`.
        denoise: run the denoiser; the raw image is kept in the ``noisy`` layer.
        denoise_quality: one of :data:`DENOISE_QUALITIES`.
        clamp: largest radiance one sample may carry (0: no clamp). Biased: it darkens caustics a
            little, and removes the fireflies glass and small bright lights cause.
        guide_spp: samples per pixel of the auxiliary layers' own pass (albedo, N, depth,
            crack); 0: a quarter of ``spp``, at least 4, at most ``spp`` (see
            :func:`pipeline.render.mitsuba_backend.guide_sample_count`).
        color_space: the colour space frames are written in (a key of
            :data:`pipeline.render.color.COLOR_SPACES`: ``rec709``, what the renderer makes, or
            ``acescg``).
        lod_pixels: a crack whose ``lod`` is ``auto`` is drawn as maps in a frame where its widest
            cross section spans fewer pixels than this on screen, as geometry where it spans more
            than :data:`pipeline.stages.lod.BAND` times this (in between, as in the frame before).
    """

    resolution: tuple[int, int] = (480, 270)
    spp: int = 32
    max_depth: int = 16
    frames: tuple[int, int] = (0, 0)
    fps: float = 24.0
    variant: str = "auto"
    aovs: tuple[str, ...] = ("albedo", "N", "depth", "crack")
    sampler: str = "multijitter"
    denoise: bool = False
    denoise_quality: str = "high"
    clamp: float = 0.0
    guide_spp: int = 0
    color_space: str = "rec709"
    lod_pixels: float = 2.0


@dataclass(frozen=True)
class CameraKey:
    """The camera at one time.

    Attributes:
        aperture_radius: thin-lens aperture radius, world units (0: a pinhole, everything sharp).
        focus_distance: distance from the camera to the plane in focus, world units.
    """

    time: float
    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    aperture_radius: float = 0.0
    focus_distance: float = 1.0


@dataclass(frozen=True)
class Camera:
    """A perspective camera (thin lens when any key has an aperture) with keyframes.

    Attributes:
        fov: horizontal field of view, degrees.
        keys: keyframes by increasing time.
    """

    fov: float
    keys: tuple[CameraKey, ...]

    @property
    def thin_lens(self) -> bool:
        return any(key.aperture_radius > 0 for key in self.keys)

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

        def mix(p: tuple[float, ...], q: tuple[float, ...]) -> tuple[float, ...]:
            return tuple(float(x + s * (y - x)) for x, y in zip(p, q))

        return CameraKey(
            time,
            mix(a.origin, b.origin),
            mix(a.target, b.target),
            mix(a.up, b.up),
            float(a.aperture_radius + s * (b.aperture_radius - a.aperture_radius)),
            float(a.focus_distance + s * (b.focus_distance - a.focus_distance)),
        )


# --- lights and environments ----------------------------------------------------------------------


@dataclass(frozen=True)
class DirectionalLight:
    """A distant light (the sun): ``irradiance`` arriving along ``direction``. It cannot light
    what lies under smooth glass or ice (a delta light through a delta surface): use an area
    light or an environment there."""

    direction: tuple[float, float, float]
    irradiance: tuple[float, float, float]
    type: str = "directional"


@dataclass(frozen=True)
class PointLight:
    position: tuple[float, float, float]
    intensity: tuple[float, float, float]
    type: str = "point"


@dataclass(frozen=True)
class SpotLight:
    """A spot at ``position`` aimed at ``target``: full ``intensity`` inside ``beam_width`` degrees
    of its axis, falling off to nothing at ``cutoff_angle``."""

    position: tuple[float, float, float]
    target: tuple[float, float, float]
    intensity: tuple[float, float, float]
    cutoff_angle: float = 30.0
    beam_width: float = 20.0
    type: str = "spot"


@dataclass(frozen=True)
class AreaLight:
    """An emitting shape: a ``rectangle`` (``size = (w, h)``) or ``disk`` (``size = (radius,)``) at
    ``position`` facing ``target``, or a ``sphere`` (``size = (radius,)``). ``radiance`` is what it
    emits per unit area and solid angle; rectangles and disks emit from their front only unless
    ``two_sided``."""

    shape: str
    position: tuple[float, float, float]
    target: tuple[float, float, float]
    size: tuple[float, ...]
    radiance: tuple[float, float, float]
    two_sided: bool = False
    type: str = "area"


Light = DirectionalLight | PointLight | SpotLight | AreaLight
AREA_SHAPES = ("rectangle", "disk", "sphere")
LIGHT_TYPES = ("directional", "point", "spot") + AREA_SHAPES


@dataclass(frozen=True)
class Environment:
    """What surrounds the scene.

    * ``constant``: ``radiance`` from every direction;
    * ``envmap``: a latitude-longitude HDR image (``file``, EXR or Radiance .hdr) with +z up, its
      centre column facing -y before ``rotation`` degrees counter-clockwise about z, times ``strength``;
    * ``sunsky``: a physical sky with sun (Hosek-Wilkie): ``sun_direction`` points at the sun,
      ``turbidity`` 1-10 (haze), ``sun_scale`` and ``sky_scale`` multiply the two parts, ``albedo``
      is the ground's.
    """

    type: str = "constant"
    radiance: tuple[float, float, float] = (0.5, 0.5, 0.5)
    file: Path | None = None
    rotation: float = 0.0
    strength: float = 1.0
    sun_direction: tuple[float, float, float] = (0.0, 0.5, 0.8)
    turbidity: float = 3.0
    sun_scale: float = 1.0
    sky_scale: float = 1.0
    albedo: float = 0.3


ENVIRONMENT_TYPES = ("constant", "envmap", "sunsky")


# --- materials -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Texture:
    """A colour texture on a material.

    Attributes:
        kind: ``marble``, ``wood`` or ``chessboard`` (procedural, baked to a bitmap, seeded) or ``file``.
        file: the image for ``file`` (PNG, JPEG or EXR; linear for EXR, sRGB otherwise).
        scale: world units one repeat of the texture covers.
        seed: the procedural texture's seed.
        resolution: pixels per side of a baked procedural texture.
    """

    kind: str
    file: Path | None = None
    scale: float = 1.0
    seed: int = 0
    resolution: int = 512


TEXTURE_KINDS = ("marble", "wood", "chessboard", "file")


@dataclass(frozen=True)
class Relief:
    """Fine relief on crack walls (issue 36): a procedural normal map (Wallner lines, hackle) that
    breaks their reflections up, in the walls' box-projected texture coordinates.

    Attributes:
        scale: world units one repeat of the relief covers (six ridges per repeat).
        strength: how far the normals lean, in (0, 1] (the steepest ``atan(2 strength)``).
        seed: the map's seed.
        resolution: pixels per side of the baked map.
    """

    scale: float = 0.1
    strength: float = 0.35
    seed: int = 0
    resolution: int = 256


@dataclass(frozen=True)
class Material:
    """A material with every default resolved (see :mod:`pipeline.materials`).

    Attributes:
        type: the material kind.
        color: base colour (diffuse reflectance; a metal's tint; ignored by clear dielectrics).
        roughness: microfacet roughness; None for smooth (dielectric, conductor) or matte.
        ior: refractive index (dielectrics and plastics).
        tint: for a dielectric, the colour light takes after ``tint_distance`` inside it (absorption:
            a thin crack wall stays clear, a thick slab turns blue); None for clear.
        tint_distance: world units.
        texture: a colour texture replacing ``color``, or None.
        two_sided: an opaque material reflects on both sides of its faces (crack walls inside a
            clear solid: white fracture planes of crushed ice seen through it).
        relief: the relief crack walls of this material carry (None: flat walls); an object's
            surface never does.
        scatter: for a dielectric, the mean distance (world units) light travels inside before it
            scatters (bubbles and flaws in ice: a homogeneous medium, forward scattering); None for
            none.
    """

    type: str
    color: tuple[float, float, float]
    roughness: float | None = None
    ior: float | None = None
    tint: tuple[float, float, float] | None = None
    tint_distance: float = 1.0
    texture: Texture | None = None
    two_sided: bool = False
    relief: Relief | None = None
    scatter: float | None = None

    @property
    def absorbing(self) -> bool:
        return self.tint is not None and any(c < 1.0 for c in self.tint)

    def texture_repeat(self, walls: bool = False) -> float | None:
        """World units one texture repeat covers on this material's surfaces, or on its crack
        ``walls`` (where its relief also needs texture coordinates; a texture's repeat serves the
        relief too); None where the mesh needs no texture coordinates."""
        if self.texture is not None:
            return self.texture.scale
        if walls and self.relief is not None:
            return self.relief.scale
        return None

    @property
    def has_medium(self) -> bool:
        """Light is absorbed or scattered inside (rendered with a participating medium)."""
        return self.absorbing or self.scatter is not None

    def absorption(self) -> tuple[float, float, float]:
        """``σ_a`` per world unit, RGB: ``exp(-σ_a d) = tint`` at ``d = tint_distance``."""
        if self.tint is None:
            return (0.0, 0.0, 0.0)
        return tuple(-math.log(max(c, 1e-6)) / self.tint_distance for c in self.tint)


# --- objects and cracks ------------------------------------------------------------------------------


@dataclass(frozen=True)
class TimingEdit:
    node: int
    delay: float = 0.0
    growth_scale: float = 1.0


@dataclass(frozen=True)
class Impact:
    """The crushed zone at a crack's impact node (its root), in shares of the crack's ``scale``
    (pattern units): where crack walls are frosted, and the crater's radius. A field left None
    takes the template material's default (:attr:`pipeline.materials.MaterialKind.impact`).

    Attributes:
        crushed: radius of the frosted walls around the impact point (0: none).
        crater: radius of the crater chipped out there (0: none).
    """

    crushed: float | None = None
    crater: float | None = None

    def resolved(self, material: str) -> tuple[float, float]:
        """``(crushed, crater)`` for a template of atlas ``material``."""
        default = KINDS[material].impact if material in KINDS else (0.0, 0.0)
        return (
            default[0] if self.crushed is None else float(self.crushed),
            default[1] if self.crater is None else float(self.crater),
        )


#: No crushed zone, whatever the template's material.
NO_IMPACT = Impact(0.0, 0.0)


@dataclass(frozen=True)
class CrackSpec:
    """One crack on an object, as the scene gives it.

    The one description of a crack: scenes load into it and ``crackle carve``/``grow`` build it
    from their options (see :func:`pipeline.stages.cracking.prepare_crack`).

    Timing: with none of ``speed``, ``duration``, ``growth_time``, ``start_time`` the crack is
    complete at every frame (a still shows it); giving any of them makes it grow, starting at
    ``start_time`` (0 when not given). It reaches its farthest node ``duration`` seconds after it
    starts (1 s when neither ``duration`` nor ``speed`` is given); ``speed`` (world units per
    second along the surface) is the other way to say it. Each cross section then takes
    ``growth_time`` to open, so the crack is complete ``growth_time`` after its farthest node.
    """

    template: str | None
    template_file: Path | None
    at: tuple[float, float, float] | None
    ray: tuple[float, ...] | None
    toward: tuple[float, float, float]
    scale: float | None = None
    seed: int | None = None
    speed: float | None = None
    growth_time: float | None = None
    start_time: float | None = None
    carrier: bool = False
    edits: tuple[TimingEdit, ...] = ()
    depth: float | None = None
    #: Make the widest cross section this wide (world units): lookdev widens a crack without a new template.
    width: float | None = None
    #: Adaptive resampling of the skeleton (Section 3.4); only ``crackle carve --no-resample`` turns it off.
    resample: bool = True
    #: Seconds from ``start_time`` until the crack reaches its farthest node (the speed follows).
    duration: float | None = None
    #: The crushed zone at the impact node (issue 36): the template material's by default.
    impact: Impact = Impact()
    #: How the crack is drawn (issue 39): ``geometry`` (carved), ``maps`` (a bump map and a mask
    #: on the uncarved surface) or ``auto`` (by its width on screen, frame by frame).
    lod: str = "geometry"

    @property
    def grows(self) -> bool:
        """Whether the crack grows over the frames (any timing field given)."""
        return any(value is not None for value in (self.speed, self.duration, self.growth_time, self.start_time))


@dataclass(frozen=True)
class PieceSelector:
    """Which pieces of a broken object (issue 38): the union of what each field names.

    Attributes:
        ids: pieces by id (:mod:`pipeline.geometry.pieces`: 0 is the largest once every crack has
            fully grown).
        smallest: the ``smallest`` pieces by volume at the frame.
        largest: the ``largest`` pieces by volume at the frame.
        containing: world points; the pieces that hold any of them.
        within: ``(centre, radius)`` world: the pieces whose centre of mass lies within.
        every: every piece.
    """

    ids: tuple[int, ...] = ()
    smallest: int = 0
    largest: int = 0
    containing: tuple[tuple[float, float, float], ...] = ()
    within: tuple[tuple[float, float, float], float] | None = None
    every: bool = False


@dataclass(frozen=True)
class Pieces:
    """What an object's pieces become (issue 38).

    Attributes:
        remove: the pieces left out of the frame (a hole: the eggshell's missing shards), or None.
        keep: only these pieces stay (the rest are removed), or None.
        min_share: a component below this share of the object's volume is dust, no piece.
        small: dust is ``merge``d into the nearest piece (kept, moving with it) or ``drop``ped.
    """

    remove: PieceSelector | None = None
    keep: PieceSelector | None = None
    min_share: float = 1e-3
    small: str = "merge"


@dataclass(frozen=True)
class Break:
    """From ``time`` the chosen pieces of an object fall as rigid bodies (issue 38).

    Attributes:
        time: seconds; before it the cracks grow as they do without a break, after it they are
            as they were then.
        pieces: which pieces move (None: every piece but the largest, which stays put, as a
            pane's frame does).
        impulse_point: world point the blow comes from, or None for none.
        impulse_strength: speed (m/s) given to a piece at the point, falling off with distance
            as ``exp(-d / falloff)``, ``falloff`` a quarter of the object's size, away from it.
        gravity: m/s^2, world (+z up).
        substeps: simulation steps per frame.
    """

    time: float
    pieces: PieceSelector | None = None
    impulse_point: tuple[float, float, float] | None = None
    impulse_strength: float = 0.0
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    substeps: int = 64


@dataclass(frozen=True)
class SceneObject:
    """One object.

    Attributes:
        smooth: shade the object's surface with smooth normals (crack walls stay flat).
        crease_angle: degrees; edges between faces turning more than this stay hard.
        repair: close the mesh file's holes before cracking it (``crackle carve --repair``).
        pieces: what its pieces become (None: one mesh, as carved).
        breaking: when its pieces fall (the scene's ``break``), or None.
    """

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
    smooth: bool = True
    crease_angle: float = 40.0
    repair: bool = False
    pieces: Pieces | None = None
    breaking: Break | None = None

    @property
    def has_maps(self) -> bool:
        """Whether any of the object's cracks may be drawn as maps (issue 39): its surface then
        carries an atlas and crack maps at every frame (empty ones where none is), so its renderer
        scene keeps one structure through the sequence."""
        return any(crack.lod != "geometry" for crack in self.cracks)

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
    environment: Environment
    lights: tuple[Light, ...]
    objects: tuple[SceneObject, ...]
    digest: str = field(default="")
    #: The scene file's text, to name the line of a field in messages; never part of a cache key.
    text: str = field(default="", repr=False, compare=False)

    def frame_time(self, frame: int) -> float:
        return frame / self.render.fps

    def frame_seed(self, frame: int) -> int:
        """The sampler seed of a frame, derived from the scene's seed (re-renders are identical)."""
        return int(np.random.SeedSequence([self.seed, frame]).generate_state(1)[0] % (2**31 - 1))
