"""A shot as a USD stage (Pixar's ``usd-core``): the only module that imports ``pxr``.

Layout of the stage (``defaultPrim`` ``/World``, ``upAxis`` Z, ``metersPerUnit`` 1,
``timeCodesPerSecond`` the scene's fps, a time code per frame number):

* ``/World/Objects/<object>``: a ``Mesh`` per object whose points, face counts and indices,
  normals (face-varying), ``primvars:st`` and extent are time samples, one per frame (a growing
  crack changes the topology); its crack walls are the ``GeomSubset`` ``crack`` (family
  ``materialBind``, its indices time-sampled too) bound to the crack material, the rest the subset
  ``surface`` bound to the surface material (every face in one of the two), which the mesh itself is bound to as
  well; ``primvars:material_index`` says it per face (0 surface, 1 crack: Blender reads it every
  frame, subsets only at import); ``primvars:crushed`` holds the impact's frosted-zone weights.
* ``/World/Looks/<material>``: a ``UsdPreviewSurface`` approximation of each material (glass and
  ice: opacity 0, ior, roughness), textures as ``UsdUVTexture`` over images written beside the
  stage, and crackle's own fields as ``crackle:*`` attributes of the material, so nothing is lost.
* ``/World/Camera``: a time-sampled transform, focal length and apertures from ``fov`` on a 36 mm
  film (tenths of a world unit, USD's lens units), f-stop and focus distance.
* ``/World/Lights/<light>``: UsdLux lights (rectangle: ``RectLight``, disk: ``DiskLight``, sphere:
  ``SphereLight``, point: a small ``SphereLight`` marked ``treatAsPoint``, spot: that with
  ``ShapingAPI``, directional: ``DistantLight``) and the environment as a ``DomeLight``; the
  renderer's own values as ``crackle:*`` attributes beside UsdLux's.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdLux, UsdShade, UsdValidation, Vt

from pipeline.export.shot import (
    SENSOR_WIDTH_MM,
    ExportError,
    ExportMesh,
    direction_frame,
    environment_frame,
    export_mesh,
    f_stop,
    focal_length_mm,
    light_up,
    look_frame,
    mapped_base,
    mapped_colour,
    split_pieces,
)
from pipeline.geometry.crack_maps import same_maps
from pipeline.geometry.object_frame import ObjectFrame
from pipeline.materials import KINDS, kind_names
from pipeline.scene import procedural
from pipeline.scene.model import AreaLight, DirectionalLight, Material, PointLight, Scene, SpotLight

#: Stage file suffixes ``crackle export`` writes (``.usd`` is binary, as ``.usdc``).
USD_SUFFIXES = (".usda", ".usdc", ".usd")
#: Radius (world units) of the sphere a point or spot light is written as: small enough to read
#: as a point, with the radiance that gives the renderer's intensity.
POINT_LIGHT_RADIUS = 0.01
#: Resolution of a baked sky (``sunsky``) when the caller gives one: width x height, 2:1.
SKY_SIZE = (1024, 512)


@dataclass(frozen=True)
class ShotFrame:
    """One frame to export: its number, its time (seconds) and every object as rendered (a
    broken object as at its break, with its pieces' ``transforms``)."""

    frame: int
    time: float
    objects: tuple[ObjectFrame, ...]
    #: object name -> piece id -> (4, 4) world transform of the piece since its break (the
    #: object's frame is then its pieces as they were at the break).
    transforms: dict = field(default_factory=dict)


@dataclass(frozen=True)
class StageSummary:
    """What was written: the stage, the files beside it, and each object's triangles per frame."""

    path: Path
    files: tuple[Path, ...]
    triangles: dict[str, list[int]]


def texture_folder(path: Path) -> Path:
    """The folder beside a stage that holds its textures: ``<stem>_textures``."""
    return Path(path).with_name(f"{Path(path).stem}_textures")


def prim_names(names: Sequence[str]) -> list[str]:
    """USD prim names for scene names: valid identifiers (``Tf.MakeValidIdentifier``), unique."""
    taken: set[str] = set()
    out = []
    for name in names:
        base = Tf.MakeValidIdentifier(name)
        candidate, count = base, 1
        while candidate in taken:
            count += 1
            candidate = f"{base}_{count}"
        taken.add(candidate)
        out.append(candidate)
    return out


def _matrix(transform: np.ndarray) -> Gf.Matrix4d:
    # USD multiplies row vectors: the transpose of a column-vector matrix.
    return Gf.Matrix4d(*np.asarray(transform, dtype=np.float64).T.ravel().tolist())


def _xform(prim_schema, transform: np.ndarray, time: float | None = None) -> None:
    xformable = UsdGeom.Xformable(prim_schema)
    ops = xformable.GetOrderedXformOps()
    op = ops[0] if ops else xformable.AddTransformOp()
    op.Set(_matrix(transform), Usd.TimeCode.Default() if time is None else time)


def _custom(prim: Usd.Prim, name: str, value) -> None:
    """A ``crackle:<name>`` custom attribute of ``value`` (None: not written)."""
    if value is None:
        return
    if isinstance(value, bool):
        kind, stored = Sdf.ValueTypeNames.Bool, value
    elif isinstance(value, int):
        kind, stored = Sdf.ValueTypeNames.Int, value
    elif isinstance(value, float):
        kind, stored = Sdf.ValueTypeNames.Double, value
    elif isinstance(value, (tuple, list)) and len(value) == 3:
        kind, stored = Sdf.ValueTypeNames.Double3, Gf.Vec3d(*map(float, value))
    elif isinstance(value, (tuple, list)):
        kind, stored = Sdf.ValueTypeNames.DoubleArray, Vt.DoubleArray([float(v) for v in value])
    else:
        kind, stored = Sdf.ValueTypeNames.String, str(value)
    prim.CreateAttribute(f"crackle:{name}", kind, custom=True).Set(stored)


def _custom_fields(prim: Usd.Prim, prefix: str, record) -> None:
    """Every field of a frozen dataclass ``record`` as ``crackle:<prefix><field>``."""
    for item in fields(record):
        value = getattr(record, item.name)
        if hasattr(value, "__dataclass_fields__"):
            _custom_fields(prim, f"{prefix}{item.name}:", value)
        else:
            _custom(prim, f"{prefix}{item.name}", str(value) if isinstance(value, Path) else value)


# --- materials --------------------------------------------------------------------------------------


class _Looks:
    """The stage's materials, one per distinct scene material and shading network (crack walls
    with relief are a network of their own), named by kind as Cryptomatte names materials
    (``glass``, then ``glass_2``: :func:`pipeline.materials.kind_names`), and the texture files
    they need."""

    def __init__(self, stage: Usd.Stage, folder: Path, relative: str, scene: Scene) -> None:
        self.stage, self.folder, self.relative = stage, folder, relative
        keys = [
            self.key(m, walls) for spec in scene.objects for m, walls in ((spec.material, False), (spec.crack_material, True))
        ]
        self.names = kind_names((key, key[0].type) for key in keys)
        self.defined: dict[tuple, UsdShade.Material] = {}
        self.files: list[Path] = []
        self.map_state: dict[str, dict] = {}
        UsdGeom.Scope.Define(stage, "/World/Looks")

    @staticmethod
    def key(material: Material, walls: bool) -> tuple[Material, bool]:
        return (material, walls and material.relief is not None)

    def material(self, material: Material, walls: bool) -> UsdShade.Material:
        key = self.key(material, walls)
        if key not in self.defined:
            self.defined[key] = self._define(Tf.MakeValidIdentifier(self.names[key]), material, key[1])
        return self.defined[key]

    def mapped(self, spec) -> UsdShade.Material:
        """The surface material of an object whose cracks are drawn as maps (issue 39): its own
        material's settings, the colour from a texture over the object's atlas that changes with
        the frames (:meth:`map_frame`), the crack material's colour where the crack is."""
        key = ("maps", spec.name)
        if key not in self.defined:
            name = Tf.MakeValidIdentifier(f"{spec.name}_maps")
            look = self._define(name, replace(spec.material, texture=None), False)
            path = look.GetPath()
            # The file is time-sampled by map_frame; an atlas does not tile.
            texture = self._texture(path, "crack_maps", None, "sRGB", self._st_reader(path), wrap="clamp")
            colour = texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
            preview = UsdShade.Shader(self.stage.GetPrimAtPath(path.AppendChild("preview")))
            preview.GetInput("diffuseColor").ConnectToSource(colour)
            _custom(look.GetPrim(), "crackMaps", "the crack drawn as maps: colour only, its relief is not exported")
            self.defined[key] = look
            self.map_state[spec.name] = {"file": texture.GetInput("file"), "maps": None, "base": None}
        return self.defined[key]

    def map_frame(self, spec, item: ObjectFrame, frame: int) -> None:
        """Write the object's maps colour at ``frame`` where its maps changed since the last
        written (an asset path is held, not interpolated, between samples)."""
        state = self.map_state[spec.name]
        if state["maps"] is not None and same_maps(state["maps"], item.maps):
            return
        if state["base"] is None or state["base"][0] != item.maps.resolution:
            state["base"] = (item.maps.resolution, mapped_base(item, spec))
        name = Tf.MakeValidIdentifier(f"{spec.name}_maps") + f".{frame:04d}"
        asset = self._image(name, np.clip(mapped_colour(item, spec, state["base"][1]), 0.0, 1.0), srgb=True)
        state["file"].Set(Sdf.AssetPath(asset), Usd.TimeCode(frame))
        state["maps"] = item.maps

    def _image(self, name: str, pixels: np.ndarray, srgb: bool) -> str:
        import imageio.v3 as iio

        from pipeline.preview import srgb_encode, to_8bit

        values = np.asarray(pixels, dtype=np.float64)
        # A colour texture in 8 bits is read as sRGB: linear reflectance is encoded for it.
        path = self.folder / f"{name}.png"
        iio.imwrite(path, to_8bit(srgb_encode(values) if srgb else values))
        self.files.append(path)
        return f"{self.relative}/{path.name}"

    def _texture(
        self, looks: Sdf.Path, name: str, asset: str | None, color_space: str, st, wrap: str = "repeat"
    ) -> UsdShade.Shader:
        """A ``UsdUVTexture`` of ``asset`` (None: its file input made, its value set later)."""
        texture = UsdShade.Shader.Define(self.stage, looks.AppendChild(name))
        texture.CreateIdAttr("UsdUVTexture")
        file_input = texture.CreateInput("file", Sdf.ValueTypeNames.Asset)
        if asset is not None:
            file_input.Set(asset)
        texture.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(color_space)
        texture.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set(wrap)
        texture.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set(wrap)
        texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(st)
        return texture

    def _st_reader(self, looks: Sdf.Path):
        """The material's reader of the mesh's ``st`` primvar: its output."""
        reader = UsdShade.Shader.Define(self.stage, looks.AppendChild("st"))
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
        return reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)

    def _define(self, name: str, material: Material, relief: bool) -> UsdShade.Material:
        path = Sdf.Path("/World/Looks").AppendChild(name)
        look = UsdShade.Material.Define(self.stage, path)
        shader = UsdShade.Shader.Define(self.stage, path.AppendChild("preview"))
        shader.CreateIdAttr("UsdPreviewSurface")
        family = KINDS[material.type].family
        surface = shader.CreateInput
        surface("useSpecularWorkflow", Sdf.ValueTypeNames.Int).Set(0)
        roughness = 1.0 if family == "diffuse" else (material.roughness if material.roughness is not None else 0.0)
        surface("roughness", Sdf.ValueTypeNames.Float).Set(float(min(max(roughness, 0.0), 1.0)))
        surface("metallic", Sdf.ValueTypeNames.Float).Set(1.0 if family == "conductor" else 0.0)
        if family == "dielectric":
            # Clear glass by UsdPreviewSurface's rule: fully transparent, lit by its specular
            # response; the tint (what light takes inside) as its colour.
            surface("opacity", Sdf.ValueTypeNames.Float).Set(0.0)
            surface("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*(material.tint or (1.0, 1.0, 1.0))))
        else:
            surface("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*material.color))
        if material.ior is not None:
            surface("ior", Sdf.ValueTypeNames.Float).Set(float(material.ior))
        st = self._st_reader(path) if material.texture is not None or relief else None
        if material.texture is not None and family != "dielectric":
            texture = material.texture
            if texture.kind == "file":
                copy = self.folder / f"{name}_color{texture.file.suffix.lower()}"
                shutil.copyfile(texture.file, copy)
                self.files.append(copy)
                asset = f"{self.relative}/{copy.name}"
            else:
                baked = procedural.baked_texture(texture.kind, texture.resolution, texture.seed, material.color)
                asset = self._image(f"{name}_color", baked, srgb=True)
            color = self._texture(path, "color", asset, "sRGB" if texture.kind != "file" else "auto", st)
            surface("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
                color.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
            )
        if relief:
            normals = procedural.relief_normals(material.relief.resolution, material.relief.seed, material.relief.strength)
            # USD's t runs against Mitsuba's v (see pipeline.export.shot): the same image rows
            # land on the same points, and the tangent frame's second axis flips.
            normals = normals.copy()
            normals[..., 1] = 1.0 - normals[..., 1]
            asset = self._image(f"{name}_relief", normals, srgb=False)
            relief_map = self._texture(path, "relief", asset, "raw", st)
            # UsdPreviewSurface reads tangent-space normals from 8-bit maps through scale and bias.
            relief_map.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(2.0, 2.0, 2.0, 1.0))
            relief_map.CreateInput("bias", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(-1.0, -1.0, -1.0, 0.0))
            surface("normal", Sdf.ValueTypeNames.Normal3f).ConnectToSource(
                relief_map.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
            )
        look.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        _custom_fields(look.GetPrim(), "", material)
        _custom(look.GetPrim(), "family", family)
        return look


# --- the stage --------------------------------------------------------------------------------------


def _set_mesh(mesh: UsdGeom.Mesh, subsets: tuple[UsdGeom.Subset, UsdGeom.Subset], shape: ExportMesh, time: float) -> None:
    mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(shape.points), time)
    mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(len(shape.faces), 3, dtype=np.int32)), time)
    mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(shape.faces.ravel()), time)
    mesh.GetNormalsAttr().Set(Vt.Vec3fArray.FromNumpy(shape.normals), time)
    extent = shape.extent()
    mesh.GetExtentAttr().Set(Vt.Vec3fArray.FromNumpy(extent), time)
    primvars = UsdGeom.PrimvarsAPI(mesh)
    if shape.uvs is not None:
        st = primvars.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
        st.Set(Vt.Vec2fArray.FromNumpy(shape.uvs), time)
    elif primvars.HasPrimvar("st"):  # a mesh without them now (a piece not there): as many as its points
        primvars.GetPrimvar("st").Set(Vt.Vec2fArray.FromNumpy(np.zeros((len(shape.points), 2), np.float32)), time)
    if shape.crushed is not None:
        crushed = primvars.CreatePrimvar("crushed", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
        crushed.Set(Vt.FloatArray.FromNumpy(shape.crushed), time)
    elif primvars.HasPrimvar("crushed"):
        primvars.GetPrimvar("crushed").Set(Vt.FloatArray.FromNumpy(np.zeros(len(shape.points), np.float32)), time)
    surface, crack = subsets
    # The partition again as one index per face (0 surface, 1 crack walls: the subsets' order):
    # Blender reads GeomSubsets once, at import, but this primvar every frame, into its
    # material_index attribute; any other tool can select crack walls by it.
    index = primvars.CreatePrimvar("material_index", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform)
    index.Set(Vt.IntArray.FromNumpy(shape.crack_mask.astype(np.int32)), time)
    surface.GetIndicesAttr().Set(Vt.IntArray.FromNumpy(np.flatnonzero(~shape.crack_mask).astype(np.int32)), time)
    crack.GetIndicesAttr().Set(Vt.IntArray.FromNumpy(shape.crack_faces), time)


def _same_mesh(first: ExportMesh, second: ExportMesh) -> bool:
    def same(a, b) -> bool:
        return (a is None and b is None) or (a is not None and b is not None and a.shape == b.shape and np.array_equal(a, b))

    return all(
        same(getattr(first, name), getattr(second, name))
        for name in ("points", "faces", "crack_faces", "normals", "uvs", "crushed")
    )


#: A piece where it is not: no points, no faces.
NO_MESH = ExportMesh(
    np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros(0, np.int32), np.zeros((0, 3), np.float32), None, None
)


class _MeshPrim:
    """One exported mesh (an object, or one of its pieces): its prim, subsets and bindings, and
    the last sample written. A sample is written only where the mesh or its transform changed,
    and then the last value again at the frame before, where that one was not written: USD
    interpolates points and matrices linearly between samples, so a held value needs a step."""

    def __init__(self, stage: Usd.Stage, path: str, spec, looks: _Looks, mapped: bool = False) -> None:
        self.stage = stage
        self.mesh = UsdGeom.Mesh.Define(stage, path)
        self.mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # triangles as they are, no subdivision
        self.mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        self.mesh.SetNormalsInterpolation(UsdGeom.Tokens.faceVarying)
        self.mesh.CreateDoubleSidedAttr(bool(spec.material.two_sided))
        # The mesh's own binding is the surface material; the subsets say it again per face, so
        # an importer that reads subsets only (Blender) gives every face its material.
        surface_look = looks.mapped(spec) if mapped else looks.material(spec.material, walls=False)
        UsdShade.MaterialBindingAPI.Apply(self.mesh.GetPrim()).Bind(surface_look)
        pair = []
        for part, look in (("surface", surface_look), ("crack", looks.material(spec.crack_material, walls=True))):
            subset = UsdGeom.Subset.Define(stage, self.mesh.GetPath().AppendChild(part))
            subset.CreateElementTypeAttr(UsdGeom.Tokens.face)
            subset.CreateFamilyNameAttr(UsdShade.Tokens.materialBind)
            UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(look)
            pair.append(subset)
        UsdGeom.Subset.SetFamilyType(self.mesh, UsdShade.Tokens.materialBind, UsdGeom.Tokens.nonOverlapping)
        self.subsets = tuple(pair)
        self.previous: ExportMesh | None = None
        self.written_at: int | None = None  # the frame of the last mesh sample
        self.seen_at: int | None = None  # the last frame the mesh was given
        self.cracked = False
        self.transform: np.ndarray | None = None
        self.placed_at: int | None = None
        self.moved_at: int | None = None
        self.visible: bool | None = None

    def write(self, shape: ExportMesh, frame: int) -> None:
        if self.previous is None or not _same_mesh(self.previous, shape):
            if self.previous is not None and self.written_at != self.seen_at:
                _set_mesh(self.mesh, self.subsets, self.previous, self.seen_at)  # held until here
            _set_mesh(self.mesh, self.subsets, shape, frame)
            self.previous, self.written_at = shape, frame
        self.seen_at = frame
        self.cracked = self.cracked or bool(len(shape.crack_faces))

    def place(self, transform: np.ndarray, frame: int) -> None:
        """The piece's world transform at ``frame`` (written where it changed)."""
        if self.transform is None or not np.array_equal(self.transform, transform):
            if self.transform is not None and self.moved_at != self.placed_at:
                _xform(self.mesh, self.transform, self.placed_at)  # held until here
            _xform(self.mesh, transform, frame)
            self.transform, self.moved_at = transform, frame
        self.placed_at = frame

    def show(self, visible: bool, frame: int) -> None:
        if self.visible != visible:
            token = UsdGeom.Tokens.inherited if visible else UsdGeom.Tokens.invisible
            self.mesh.GetVisibilityAttr().Set(token, frame)
            self.visible = visible

    def finish(self) -> None:
        if not self.cracked:  # no crack walls in any frame: the mesh's binding says it all
            prim = self.mesh.GetPrim()
            for subset in self.subsets:
                self.stage.RemovePrim(subset.GetPath())
            prim.RemoveProperty("primvars:material_index")
            prim.RemoveProperty(f"subsetFamily:{UsdShade.Tokens.materialBind}:familyType")


class _ObjectWriter:
    """An object's prims: one ``Mesh`` at its path, or, for an object whose frames know its
    pieces (a ``pieces`` table or a ``break``), an ``Xform`` there with a ``Mesh`` per piece,
    ``piece_<id>``, made the first time the piece is there: in frames where it is not (before it
    splits off, or removed) it has no faces and is invisible (an importer that does not read
    visibility, Blender 5.0, still draws nothing there), and its motion after a break is
    time-sampled transforms of geometry held as it was at the break."""

    def __init__(self, stage: Usd.Stage, path: str, spec, looks: _Looks) -> None:
        self.stage, self.path, self.spec, self.looks = stage, path, spec, looks
        self.split = spec.pieces is not None or spec.breaking is not None
        # Cracks drawn as maps: the colour they carry, on opaque surfaces (glass keeps its own).
        self.mapped = spec.has_maps and KINDS[spec.material.type].family != "dielectric"
        self.single = None if self.split else _MeshPrim(stage, path, spec, looks, self.mapped)
        if self.split:
            UsdGeom.Xform.Define(stage, path)
        _custom(stage.GetPrimAtPath(path), "name", spec.name)
        self.pieces: dict[int, _MeshPrim] = {}
        self.first_frame: int | None = None
        self.last_frame: int | None = None

    def write(self, item: ObjectFrame, frame: int, transforms: dict[int, np.ndarray]) -> int:
        """Write the object at ``frame``; returns its triangles."""
        if self.first_frame is None:
            self.first_frame = frame
        if self.single is not None:
            shape = export_mesh(item)
            self.single.write(shape, frame)
            if self.mapped and item.maps is not None:
                self.looks.map_frame(self.spec, item, frame)
            return int(len(shape.faces))
        parts = split_pieces(item)
        for piece, part in parts.items():
            if piece not in self.pieces:
                prim = _MeshPrim(self.stage, f"{self.path}/piece_{piece}", self.spec, self.looks)
                _custom(prim.mesh.GetPrim(), "piece", int(piece))
                if frame != self.first_frame:
                    prim.write(NO_MESH, self.first_frame)
                    prim.seen_at = self.last_frame
                    prim.show(False, self.first_frame)
                self.pieces[piece] = prim
            prim = self.pieces[piece]
            prim.write(export_mesh(part), frame)
            prim.place(transforms.get(piece, np.eye(4)), frame)
            prim.show(True, frame)
        for piece, prim in self.pieces.items():
            if piece not in parts:
                prim.write(NO_MESH, frame)
                prim.show(False, frame)
        self.last_frame = frame
        return int(len(item.surface.faces) + len(item.crack.faces))

    def finish(self) -> None:
        for prim in [self.single] if self.single is not None else self.pieces.values():
            prim.finish()


def _camera(stage: Usd.Stage, scene: Scene, times: Sequence[tuple[int, float]], resolution: tuple[int, int]) -> None:
    camera = UsdGeom.Camera.Define(stage, "/World/Camera")
    focal = focal_length_mm(scene.camera.fov)
    # USD's lens and film units are tenths of a world unit: a metre's tenth is 100 mm.
    tenth = 100.0
    width, height = resolution
    camera.CreateFocalLengthAttr(focal / tenth)
    camera.CreateHorizontalApertureAttr(SENSOR_WIDTH_MM / tenth)
    camera.CreateVerticalApertureAttr(SENSOR_WIDTH_MM * height / width / tenth)
    camera.CreateClippingRangeAttr(Gf.Vec2f(1e-3, 1e4))
    fstop, focus = camera.CreateFStopAttr(), camera.CreateFocusDistanceAttr()
    for frame, time in times:
        key = scene.camera.at(time)
        _xform(camera, look_frame(key.origin, key.target, key.up), frame)
        fstop.Set(float(f_stop(scene.camera.fov, key.aperture_radius)), frame)
        focus.Set(float(key.focus_distance), frame)
    prim = camera.GetPrim()
    _custom(prim, "fov", float(scene.camera.fov))
    _custom(prim, "resolution", [float(width), float(height)])


def _intensity(prim_light, colour: Sequence[float], scale: float = 1.0) -> None:
    """UsdLux's intensity and colour for an RGB emission: the largest channel, and the colour
    relative to it."""
    peak = float(max(colour)) if max(colour) > 0 else 0.0
    prim_light.CreateIntensityAttr(peak * scale)
    prim_light.CreateColorAttr(Gf.Vec3f(*[(c / peak if peak else 0.0) for c in colour]))


def _lights(stage: Usd.Stage, scene: Scene, environment_asset: str | None) -> None:
    UsdGeom.Scope.Define(stage, "/World/Lights")
    for index, light in enumerate(scene.lights):
        path = f"/World/Lights/light{index}"
        if isinstance(light, DirectionalLight):
            usd_light = UsdLux.DistantLight.Define(stage, path)
            usd_light.CreateAngleAttr(0.0)
            _intensity(usd_light, light.irradiance)
            _xform(usd_light, direction_frame(light.direction))
        elif isinstance(light, (PointLight, SpotLight)):
            usd_light = UsdLux.SphereLight.Define(stage, path)
            usd_light.CreateRadiusAttr(POINT_LIGHT_RADIUS)
            usd_light.CreateTreatAsPointAttr(True)
            # A sphere of radiance L and radius r has intensity L pi r^2 (W/sr) in every direction.
            _intensity(usd_light, light.intensity, 1.0 / (math.pi * POINT_LIGHT_RADIUS**2))
            if isinstance(light, SpotLight):
                _xform(usd_light, look_frame(light.position, light.target, light_up(light.position, light.target)))
                shaping = UsdLux.ShapingAPI.Apply(usd_light.GetPrim())
                shaping.CreateShapingConeAngleAttr(float(light.cutoff_angle))
                shaping.CreateShapingConeSoftnessAttr(float(max(0.0, 1.0 - light.beam_width / light.cutoff_angle)))
            else:
                translate = np.eye(4)
                translate[:3, 3] = light.position
                _xform(usd_light, translate)
        else:
            assert isinstance(light, AreaLight)
            if light.shape != "sphere":
                frame = look_frame(light.position, light.target, light_up(light.position, light.target))
            if light.shape == "rectangle":
                usd_light = UsdLux.RectLight.Define(stage, path)
                usd_light.CreateWidthAttr(float(light.size[0]))
                usd_light.CreateHeightAttr(float(light.size[1]))
            elif light.shape == "disk":
                usd_light = UsdLux.DiskLight.Define(stage, path)
                usd_light.CreateRadiusAttr(float(light.size[0]))
            else:
                usd_light = UsdLux.SphereLight.Define(stage, path)
                usd_light.CreateRadiusAttr(float(light.size[0]))
                frame = np.eye(4)
                frame[:3, 3] = light.position
            _intensity(usd_light, light.radiance)  # UsdLux intensity of an area light is its radiance
            _xform(usd_light, frame)
        usd_light.CreateNormalizeAttr(False)
        _custom_fields(usd_light.GetPrim(), "", light)
    environment = scene.environment
    dome = UsdLux.DomeLight.Define(stage, "/World/Lights/environment")
    dome.CreateNormalizeAttr(False)
    if environment.type == "constant":
        _intensity(dome, environment.radiance)
    else:
        dome.CreateIntensityAttr(float(environment.strength if environment.type == "envmap" else 1.0))
        dome.CreateTextureFormatAttr(UsdLux.Tokens.latlong)
        if environment_asset is not None:
            dome.CreateTextureFileAttr(Sdf.AssetPath(environment_asset))
        _xform(dome, environment_frame(environment.rotation if environment.type == "envmap" else 0.0))
    _custom_fields(dome.GetPrim(), "environment:", environment)


def write_stage(
    path: Path,
    scene: Scene,
    frames: Iterable[ShotFrame],
    frame_count: int,
    resolution: tuple[int, int],
    environment_image: np.ndarray | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> StageSummary:
    """Write the shot's frames as a USD stage at ``path`` (``.usda`` text, ``.usdc``/``.usd``
    binary) and its textures into :func:`texture_folder`, atomically (a failure leaves both as
    they were).

    Args:
        frames: the frames in order (each object as the renderer received it).
        frame_count: how many ``frames`` yields (for progress).
        resolution: the frames' ``(width, height)`` in pixels (the camera's film aspect).
        environment_image: ``(h, w, 3)`` float32 latitude-longitude radiance of an environment the
            stage cannot point at a file for (a baked sky), written as EXR beside the stage.
    """
    from pipeline.atomic import replacing_folder

    path = Path(path)
    if path.suffix.lower() not in USD_SUFFIXES:
        raise ExportError(f"-o {path}: a USD stage ends in {', '.join(USD_SUFFIXES)} (or give --format ply, obj or glb)")
    folder = texture_folder(path)
    check_texture_folder(folder)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".crackle-tmp.export.", dir=path.parent) as scratch:
        staging = Path(scratch)
        stage, files, times, triangles = _build_stage(
            scene, frames, frame_count, resolution, environment_image, progress, staging, f"./{folder.name}"
        )
        if files:
            with replacing_folder(folder) as final:
                (final / TEXTURE_MARKER).write_text(
                    "textures of a stage crackle export wrote; replaced whole by the next export\n"
                )
                for file in files:
                    shutil.move(file, final / file.name)
                _export(stage, path)
        else:
            _export(stage, path)
    written = tuple(folder / file.name for file in files)
    return StageSummary(path, written, triangles)


#: The file that marks a texture folder as crackle's own, so an export may replace it whole.
TEXTURE_MARKER = ".crackle-export"


def check_texture_folder(folder: Path) -> None:
    """Refuse to replace a folder crackle did not write: an export replaces ``<stem>_textures``
    whole, so one that is not a texture folder of an earlier export (no :data:`TEXTURE_MARKER`)
    is the user's."""
    if folder.exists() and not (folder / TEXTURE_MARKER).is_file():
        raise ExportError(
            f"{folder}: exists and is not a texture folder crackle wrote (no {TEXTURE_MARKER} in it); "
            "move it away or choose another -o"
        )


def _export(stage: Usd.Stage, path: Path) -> None:
    from pipeline.atomic import replacing

    with replacing(path) as temporary:
        if not stage.GetRootLayer().Export(str(temporary)):
            raise ExportError(f"-o {path}: USD could not write the stage")


def _build_stage(scene, frames, frame_count, resolution, environment_image, progress, staging: Path, relative: str):
    from pipeline.render.exr import write_image

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
    stage.SetTimeCodesPerSecond(float(scene.render.fps))
    stage.SetFramesPerSecond(float(scene.render.fps))
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    _custom(world.GetPrim(), "scene", str(scene.path))
    _custom(world.GetPrim(), "digest", scene.digest)
    looks = _Looks(stage, staging, relative, scene)
    UsdGeom.Scope.Define(stage, "/World/Objects")
    names = prim_names([spec.name for spec in scene.objects])
    writers = {spec.name: _ObjectWriter(stage, f"/World/Objects/{name}", spec, looks) for spec, name in zip(scene.objects, names)}
    times, triangles = [], {spec.name: [] for spec in scene.objects}
    for done, shot_frame in enumerate(frames, 1):
        for item in shot_frame.objects:
            triangles[item.name].append(
                writers[item.name].write(item, shot_frame.frame, shot_frame.transforms.get(item.name, {}))
            )
        times.append((shot_frame.frame, shot_frame.time))
        if progress:
            progress(done, frame_count, f"frame {shot_frame.frame}")
    if not times:
        raise ExportError(f"{scene.path}: no frames to export")
    for writer in writers.values():
        writer.finish()
    stage.SetStartTimeCode(times[0][0])
    stage.SetEndTimeCode(times[-1][0])
    _camera(stage, scene, times, resolution)
    environment_asset = None
    if scene.environment.type == "envmap":
        copy = staging / f"environment{scene.environment.file.suffix.lower()}"
        shutil.copyfile(scene.environment.file, copy)
        looks.files.append(copy)
        environment_asset = f"{relative}/{copy.name}"
    elif environment_image is not None:
        copy = staging / "environment.exr"
        write_image(copy, np.asarray(environment_image, dtype=np.float32))
        looks.files.append(copy)
        environment_asset = f"{relative}/{copy.name}"
    _lights(stage, scene, environment_asset)
    return stage, list(looks.files), times, triangles


def validation_errors(path: Path) -> list[str]:
    """Every problem USD's validators (the checks ``usdchecker`` runs: ``UsdValidation``, which
    replaced ``UsdUtils.ComplianceChecker``) find in the stage at ``path``, over all its time
    samples: ``"<validator>: <message>"``, empty when it is clean."""
    stage = Usd.Stage.Open(str(path))
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    context = UsdValidation.ValidationContext(validators)
    errors = context.Validate(stage, UsdValidation.ValidationTimeRange())
    return [f"{error.GetValidator().GetMetadata().name}: {error.GetMessage()}" for error in errors if not error.HasNoError()]
