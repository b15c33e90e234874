"""``crackle export`` (issue 37, part 1): the stage holds exactly what the renderer received, USD's
own validators find nothing, and every field of the hand-off (materials, camera, lights, time)
reads back as the scene states it."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT

from pipeline.cli import main
from pipeline.crack.atlas import Atlas

REPO = Path(__file__).resolve().parents[1]
TINY_ICE = REPO / "tests" / "data" / "scenes" / "tiny_ice.toml"
STUDIO = REPO / "scenes" / "hdri" / "studio.exr"

#: A small scene with every light type, a thin lens on a moving camera, a textured surface, an
#: environment map and a growing glass crack with its relief and impact zone.
LOOK_SCENE = """
version = 1
name = "handoff"
seed = 3
[render]
resolution = [32, 24]
spp = 1
frames = [0, 2]
fps = 12
[camera]
fov = 50.0
keys = [
  {{ time = 0.0, origin = [0.0, -3.0, 1.2], target = [0.0, 0.0, 0.2], aperture_radius = 0.01, focus_distance = 3.0 }},
  {{ time = 0.2, origin = [0.5, -2.8, 1.0], target = [0.0, 0.0, 0.2], aperture_radius = 0.02, focus_distance = 2.5 }},
]
[environment]
type = "envmap"
file = "{studio}"
rotation = 30.0
strength = 0.7
[[lights]]
type = "rectangle"
position = [-1.0, -1.0, 2.0]
target = [0.0, 0.0, 0.0]
size = [0.6, 0.4]
radiance = [4.0, 3.0, 2.0]
[[lights]]
type = "disk"
position = [1.0, -1.0, 2.0]
target = [0.0, 0.0, 0.0]
radius = 0.3
radiance = 5.0
[[lights]]
type = "sphere"
position = [0.0, 1.5, 1.5]
radius = 0.2
radiance = 2.0
[[lights]]
type = "point"
position = [1.0, 1.0, 1.0]
intensity = 3.0
[[lights]]
type = "spot"
position = [0.0, -2.0, 2.0]
target = [0.0, 0.0, 0.0]
intensity = 8.0
cutoff_angle = 25.0
beam_width = 15.0
[[lights]]
type = "directional"
direction = [0.2, 0.3, -1.0]
irradiance = [1.0, 0.9, 0.8]
[[objects]]
name = "floor"
primitive = "box"
size = [3.0, 3.0, 0.1]
translate = [0.0, 0.0, -0.05]
material = {{ type = "stone", texture = "marble" }}
[[objects]]
name = "pane"
primitive = "pane"
size = [1.0, 1.0, 0.06]
translate = [0.0, 0.0, 0.5]
rotate = [90.0, 0.0, 0.0]
material = "glass"
[[objects.cracks]]
template = "glass/star"
ray = [0.05, -2.0, 0.55, 0.0, 1.0, 0.0]
toward = [1.0, 0.0, 0.0]
scale = 0.3
speed = 2.0
"""


@pytest.fixture(scope="module")
def look_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("handoff")
    path = folder / "handoff.toml"
    path.write_text(LOOK_SCENE.format(studio=STUDIO))
    return path


@pytest.fixture(scope="module")
def look_stage(look_scene: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("stage") / "handoff.usda"
    assert main(["export", str(look_scene), "-o", str(out), "--atlas", str(ATLAS_ROOT), "-q"]) == 0
    return out


def open_stage(path: Path):
    from pxr import Usd

    return Usd.Stage.Open(str(path))


# --- the geometry is the renderer's -------------------------------------------------------------------


def test_each_frames_points_and_faces_are_what_mitsuba_held(tmp_path: Path, variant: str, monkeypatch) -> None:
    """Render the ice field's growing crack, read back every shape Mitsuba held after each frame,
    export the same frames, and compare vertex for vertex: the surface exactly, the crack walls
    (which the renderer splits into clear and crushed shapes) as the same set of triangles."""
    from pipeline.render import mitsuba_backend
    from pipeline.scene.loader import load_scene
    from pipeline.stages.cache import StageCache
    from pipeline.stages.request import RenderRequest
    from pipeline.stages.sequence import render_sequence

    held: list[dict[str, tuple[np.ndarray, np.ndarray]]] = []
    original = mitsuba_backend.MitsubaRenderer._render

    def recording(self, objects, time, seed):
        frame = original(self, objects, time, seed)
        params = mitsuba_backend.mi.traverse(self._mi_scene)
        shapes = {}
        for key in params.keys():
            if key.endswith(f".{mitsuba_backend.POSITIONS_KEY}"):
                name = key[: -len(mitsuba_backend.POSITIONS_KEY) - 1]
                points = np.array(params[key], dtype=np.float32).reshape(-1, 3)
                faces = np.array(params[f"{name}.{mitsuba_backend.FACES_KEY}"], dtype=np.int64).reshape(-1, 3)
                shapes[name] = (points, faces)
        held.append(shapes)
        return frame

    monkeypatch.setattr(mitsuba_backend.MitsubaRenderer, "_render", recording)
    atlas = Atlas(ATLAS_ROOT)
    cache = StageCache(tmp_path / "cache")
    scene = load_scene(TINY_ICE, atlas)
    render_sequence(scene, RenderRequest((1, 3), tmp_path / "frames", variant, resolution=(16, 12), spp=1), atlas, cache)
    assert len(held) == 3
    stage_path = tmp_path / "ice.usdc"
    assert (
        main(["export", str(TINY_ICE), "-o", str(stage_path), "--frames", "1-3", "--cache", str(tmp_path / "cache"), "-q"]) == 0
    )

    from pxr import UsdGeom

    stage = open_stage(stage_path)
    grew = []
    for frame, shapes in zip((1, 2, 3), held):
        for spec in scene.objects:
            mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/Objects/{spec.name}"))
            points = np.array(mesh.GetPointsAttr().Get(frame), dtype=np.float32)
            counts = np.array(mesh.GetFaceVertexCountsAttr().Get(frame))
            faces = np.array(mesh.GetFaceVertexIndicesAttr().Get(frame)).reshape(-1, 3)
            assert (counts == 3).all()
            subset = stage.GetPrimAtPath(f"/World/Objects/{spec.name}/crack")
            crack = np.array(UsdGeom.Subset(subset).GetIndicesAttr().Get(frame)) if subset else np.zeros(0, int)
            is_crack = np.zeros(len(faces), bool)
            is_crack[crack] = True
            surface_points, surface_faces = shapes[f"{spec.name}_surface"]
            # The surface: the renderer's vertices and triangles, bit for bit and in order.
            used = np.unique(faces[~is_crack])
            assert np.array_equal(points[: len(surface_points)], surface_points)
            assert np.array_equal(faces[~is_crack], surface_faces)
            assert used.max() < len(surface_points)
            # The crack walls: every triangle of the renderer's crack shapes (placeholders aside).
            held_walls = [
                value
                for key, value in shapes.items()
                if key.startswith(f"{spec.name}_") and key.endswith("_crack") and not np.all(value[0] == 0.0)
            ]
            exported = np.sort(points[faces[is_crack]].reshape(-1, 9), axis=0)
            rendered = (
                np.sort(np.concatenate([p[f].reshape(-1, 9) for p, f in held_walls]), axis=0) if held_walls else np.zeros((0, 9))
            )
            assert exported.shape == rendered.shape
            assert np.array_equal(exported, rendered)
            if spec.name == "ice":
                grew.append(int(is_crack.sum()))
    assert grew[0] < grew[1] < grew[2], grew  # the crack grows, and the topology changes with it


def test_frames_come_from_the_stage_cache_after_a_render(tmp_path: Path, capsys) -> None:
    cache = tmp_path / "cache"
    arguments = ["--frames", "1-2", "--cache", str(cache), "--json", "-q"]
    assert main(["export", str(TINY_ICE), "-o", str(tmp_path / "first.usda"), *arguments]) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert main(["export", str(TINY_ICE), "-o", str(tmp_path / "second.usda"), *arguments]) == 0
    second = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert first["frames_carved"] > 0
    assert second["frames_carved"] == 0 and second["frames_from_cache"] > 0
    text = (tmp_path / "first.usda").read_text().replace("first_textures", "second_textures")
    assert text == (tmp_path / "second.usda").read_text()  # the same stage, whether carved or read


# --- USD's own checks ---------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
def test_usds_validators_find_nothing(tmp_path: Path, look_scene: Path, suffix: str) -> None:
    from pipeline.export.usd import validation_errors

    out = tmp_path / f"shot{suffix}"
    assert main(["export", str(look_scene), "-o", str(out), "--atlas", str(ATLAS_ROOT), "-q"]) == 0
    assert validation_errors(out) == []
    text_or_binary = out.read_bytes()[:8]
    assert text_or_binary.startswith(b"#usda") == (suffix == ".usda")


def test_the_validators_do_find_a_broken_stage(tmp_path: Path) -> None:
    """The check is not blind: a stage without its metadata and with a dangling texture fails it."""
    from pxr import Sdf, Usd, UsdGeom, UsdShade

    from pipeline.export.usd import validation_errors

    path = tmp_path / "broken.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.Mesh.Define(stage, "/mesh")
    shader = UsdShade.Shader.Define(stage, "/look/texture")
    shader.CreateIdAttr("UsdUVTexture")
    shader.CreateInput("file", Sdf.ValueTypeNames.Asset).Set("./missing.png")
    stage.Save()
    found = " ".join(validation_errors(path))
    for expected in ("upAxis", "metersPerUnit", "defaultPrim"):
        assert expected in found


# --- what the stage says --------------------------------------------------------------------------------


def test_stage_metadata_and_time(look_stage: Path) -> None:
    from pxr import UsdGeom

    stage = open_stage(look_stage)
    assert UsdGeom.GetStageUpAxis(stage) == "Z"
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 12.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 2.0)
    assert stage.GetDefaultPrim().GetPath() == "/World"


def test_crack_walls_are_a_subset_bound_to_the_crack_material(look_stage: Path) -> None:
    from pxr import UsdGeom, UsdShade

    stage = open_stage(look_stage)
    pane = stage.GetPrimAtPath("/World/Objects/pane")
    crack = UsdGeom.Subset(stage.GetPrimAtPath("/World/Objects/pane/crack"))
    assert crack.GetFamilyNameAttr().Get() == "materialBind"
    assert crack.GetElementTypeAttr().Get() == "face"
    surface_look = UsdShade.MaterialBindingAPI(pane).GetDirectBinding().GetMaterial()
    crack_look = UsdShade.MaterialBindingAPI(crack.GetPrim()).GetDirectBinding().GetMaterial()
    assert surface_look.GetPath() == "/World/Looks/glass"
    assert crack_look.GetPath() == "/World/Looks/glass_2"  # the walls' material differs: its relief
    surface = UsdGeom.Subset(stage.GetPrimAtPath("/World/Objects/pane/surface"))
    assert UsdShade.MaterialBindingAPI(surface.GetPrim()).GetDirectBinding().GetMaterial().GetPath() == "/World/Looks/glass"
    counts = UsdGeom.Mesh(pane).GetFaceVertexCountsAttr()
    index = UsdGeom.PrimvarsAPI(pane).GetPrimvar("material_index")
    assert index.GetInterpolation() == "uniform"
    for frame in (1, 2):
        indices = np.array(crack.GetIndicesAttr().Get(frame))
        faces = len(counts.Get(frame))
        assert len(indices) and indices.max() < faces and len(np.unique(indices)) == len(indices)
        rest = np.array(surface.GetIndicesAttr().Get(frame))
        assert sorted(np.concatenate([rest, indices]).tolist()) == list(range(faces))  # every face in one subset
        per_face = np.array(index.Get(frame))
        assert np.array_equal(np.flatnonzero(per_face == 1), np.sort(indices)) and set(per_face.tolist()) == {0, 1}
    # The floor has no crack in any frame: no subset (USD calls an empty family invalid).
    assert not stage.GetPrimAtPath("/World/Objects/floor/crack")


def test_normals_are_face_varying_and_flat_on_crack_walls(look_stage: Path) -> None:
    from pxr import UsdGeom

    stage = open_stage(look_stage)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Objects/pane"))
    assert mesh.GetNormalsInterpolation() == "faceVarying"
    points = np.array(mesh.GetPointsAttr().Get(2), dtype=np.float64)
    faces = np.array(mesh.GetFaceVertexIndicesAttr().Get(2)).reshape(-1, 3)
    normals = np.array(mesh.GetNormalsAttr().Get(2)).reshape(-1, 3, 3)
    assert normals.shape[0] == len(faces)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=2), 1.0, atol=1e-5)
    crack = np.array(UsdGeom.Subset(stage.GetPrimAtPath("/World/Objects/pane/crack")).GetIndicesAttr().Get(2))
    corners = points[faces[crack]]
    own = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(own, axis=1)
    keep = length > 1e-2 * np.median(length)  # slivers' float32 normals are noise (they were computed in float64)
    own = own[keep] / length[keep, None]
    for corner in range(3):  # every corner of a crack wall carries its face's own normal
        assert np.min(np.einsum("ij,ij->i", normals[crack][keep, corner], own)) > 0.999


def test_uvs_follow_usds_convention(look_stage: Path, look_scene: Path) -> None:
    """``primvars:st`` is the renderer's box projection with v turned up."""
    from pxr import UsdGeom

    from pipeline.stages.cache import StageCache
    from pipeline.stages.graph import SceneGraph, checked_scene

    atlas = Atlas(ATLAS_ROOT)
    scene = checked_scene(look_scene, atlas, StageCache(None))
    floor = SceneGraph(scene, atlas, StageCache(None)).object_at(0, 0)
    stage = open_stage(look_stage)
    st = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/World/Objects/floor")).GetPrimvar("st")
    assert st.GetInterpolation() == "vertex"
    values = np.array(st.Get(0))
    np.testing.assert_array_equal(values[: len(floor.surface.uvs), 0], floor.surface.uvs[:, 0].astype(np.float32))
    np.testing.assert_array_equal(values[: len(floor.surface.uvs), 1], (1.0 - floor.surface.uvs[:, 1]).astype(np.float32))


def test_materials_keep_every_crackle_field_and_approximate_glass(look_stage: Path) -> None:
    from pxr import UsdShade

    stage = open_stage(look_stage)
    glass = stage.GetPrimAtPath("/World/Looks/glass")
    assert glass.GetAttribute("crackle:type").Get() == "glass"
    assert glass.GetAttribute("crackle:family").Get() == "dielectric"
    preview = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/glass/preview"))
    assert preview.GetIdAttr().Get() == "UsdPreviewSurface"
    assert preview.GetInput("opacity").Get() == 0.0
    assert preview.GetInput("ior").Get() == pytest.approx(glass.GetAttribute("crackle:ior").Get())
    walls = stage.GetPrimAtPath("/World/Looks/glass_2")
    assert walls.GetAttribute("crackle:relief:strength").Get() > 0
    relief = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/glass_2/relief"))
    assert relief.GetInput("sourceColorSpace").Get() == "raw"
    relief_file = look_stage.parent / relief.GetInput("file").Get().path
    assert relief_file.is_file()
    stone = stage.GetPrimAtPath("/World/Looks/stone")
    assert stone.GetAttribute("crackle:texture:kind").Get() == "marble"
    colour = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/stone/color"))
    colour_file = look_stage.parent / colour.GetInput("file").Get().path
    import imageio.v3 as iio

    image = iio.imread(colour_file)
    assert image.dtype == np.uint8 and image.shape[2] == 3 and image.std() > 1.0  # a baked marble, not a flat colour
    source = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/stone/preview")).GetInput("diffuseColor")
    assert source.HasConnectedSource()


def test_relief_normal_map_keeps_the_renderers_normals(look_stage: Path, look_scene: Path) -> None:
    """The 8-bit relief map decodes (scale 2, bias -1) to the renderer's normals with the second
    tangent axis turned (USD's t runs against Mitsuba's v)."""
    import imageio.v3 as iio

    from pipeline.scene import procedural
    from pipeline.scene.loader import load_scene

    scene = load_scene(look_scene, Atlas(ATLAS_ROOT))
    relief = scene.objects[1].crack_material.relief
    expected = procedural.relief_normals(relief.resolution, relief.seed, relief.strength) * 2.0 - 1.0
    decoded = iio.imread(look_stage.parent / "handoff_textures" / "glass_2_relief.png").astype(np.float64) / 255.0 * 2.0 - 1.0
    np.testing.assert_allclose(decoded[..., 0], expected[..., 0], atol=1.01 / 255.0 * 2)
    np.testing.assert_allclose(decoded[..., 1], -expected[..., 1], atol=1.01 / 255.0 * 2)
    np.testing.assert_allclose(decoded[..., 2], expected[..., 2], atol=1.01 / 255.0 * 2)


def test_camera_matches_the_renderers_view(look_stage: Path, look_scene: Path) -> None:
    from pxr import Gf, UsdGeom

    from pipeline.scene.loader import load_scene

    scene = load_scene(look_scene, Atlas(ATLAS_ROOT))
    stage = open_stage(look_stage)
    camera = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera"))
    for frame in (0, 1, 2):
        key = scene.camera.at(scene.frame_time(frame))
        gf = camera.GetCamera(frame)
        # The horizontal field of view, from the focal length and aperture in USD's lens units.
        assert gf.GetFieldOfView(Gf.Camera.FOVHorizontal) == pytest.approx(scene.camera.fov, abs=1e-4)
        world = np.array(camera.ComputeLocalToWorldTransform(frame)).T
        np.testing.assert_allclose(world[:3, 3], key.origin, atol=1e-9)
        forward = np.subtract(key.target, key.origin)
        np.testing.assert_allclose(-world[:3, 2], forward / np.linalg.norm(forward), atol=1e-9)
        assert world[2, 1] > 0  # the camera's up leans toward the scene's
        focal_m = camera.GetFocalLengthAttr().Get() * 0.1  # tenths of a metre
        assert focal_m / (2 * camera.GetFStopAttr().Get(frame)) == pytest.approx(key.aperture_radius, rel=1e-5)
        assert camera.GetFocusDistanceAttr().Get(frame) == pytest.approx(key.focus_distance)
    assert camera.GetHorizontalApertureAttr().Get() / camera.GetVerticalApertureAttr().Get() == pytest.approx(32 / 24)


def test_lights_are_usdlux_with_the_renderers_values(look_stage: Path) -> None:
    from pxr import UsdLux

    stage = open_stage(look_stage)
    kinds = [stage.GetPrimAtPath(f"/World/Lights/light{k}").GetTypeName() for k in range(6)]
    assert kinds == ["RectLight", "DiskLight", "SphereLight", "SphereLight", "SphereLight", "DistantLight"]
    rect = UsdLux.RectLight(stage.GetPrimAtPath("/World/Lights/light0"))
    assert (rect.GetWidthAttr().Get(), rect.GetHeightAttr().Get()) == pytest.approx((0.6, 0.4))
    assert rect.GetIntensityAttr().Get() == pytest.approx(4.0)
    assert np.array(rect.GetColorAttr().Get()) == pytest.approx([1.0, 0.75, 0.5])
    world = np.array(rect.ComputeLocalToWorldTransform(0)).T
    to_target = -np.array([-1.0, -1.0, 2.0]) / np.linalg.norm([-1.0, -1.0, 2.0])
    np.testing.assert_allclose(-world[:3, 2], to_target, atol=1e-9)  # emits down its -z, at the target
    point = UsdLux.SphereLight(stage.GetPrimAtPath("/World/Lights/light3"))
    assert point.GetTreatAsPointAttr().Get()
    radius = point.GetRadiusAttr().Get()
    assert point.GetIntensityAttr().Get() * math.pi * radius**2 == pytest.approx(3.0, rel=1e-6)
    spot = stage.GetPrimAtPath("/World/Lights/light4")
    shaping = UsdLux.ShapingAPI(spot)
    assert shaping.GetShapingConeAngleAttr().Get() == pytest.approx(25.0)
    assert spot.GetAttribute("crackle:beam_width").Get() == pytest.approx(15.0)
    sun = stage.GetPrimAtPath("/World/Lights/light5")
    sun_world = np.array(UsdLux.DistantLight(sun).ComputeLocalToWorldTransform(0)).T
    direction = np.array([0.2, 0.3, -1.0]) / np.linalg.norm([0.2, 0.3, -1.0])
    np.testing.assert_allclose(-sun_world[:3, 2], direction, atol=1e-9)


def test_the_environment_is_a_dome_with_its_image_beside_the_stage(look_stage: Path) -> None:
    from pxr import UsdLux

    stage = open_stage(look_stage)
    dome = UsdLux.DomeLight(stage.GetPrimAtPath("/World/Lights/environment"))
    assert dome.GetTextureFormatAttr().Get() == "latlong"
    image = look_stage.parent / dome.GetTextureFileAttr().Get().path
    assert image.read_bytes() == STUDIO.read_bytes()
    assert dome.GetIntensityAttr().Get() == pytest.approx(0.7)
    world = np.array(dome.ComputeLocalToWorldTransform(0)).T
    np.testing.assert_allclose(world[:3, 1], [0.0, 0.0, 1.0], atol=1e-12)  # the map's pole is world +z
    # Its centre column (local +z) faces -y turned 30 degrees counter-clockwise about z.
    angle = math.radians(30.0)
    np.testing.assert_allclose(world[:3, 2], [math.sin(angle), -math.cos(angle), 0.0], atol=1e-12)


def test_a_sky_is_baked_for_the_dome(tmp_path: Path, variant: str) -> None:
    """``sunsky`` has no USD counterpart: the renderer's own sky, baked into a lat-long EXR."""
    from pxr import UsdLux

    from pipeline.render.exr import read_exr

    scene = tmp_path / "sky.toml"
    text = TINY_ICE.read_text().replace(
        "[environment]\nradiance = [0.45, 0.55, 0.7]", '[environment]\ntype = "sunsky"\nsun_direction = [0.3, 0.5, 0.6]'
    )
    assert "sunsky" in text
    scene.write_text(text)
    out = tmp_path / "sky.usdc"
    assert main(["export", str(scene), "-o", str(out), "--frames", "0-0", "--no-cache", "--variant", variant, "-q"]) == 0
    stage = open_stage(out)
    dome = UsdLux.DomeLight(stage.GetPrimAtPath("/World/Lights/environment"))
    channels, _ = read_exr(out.parent / dome.GetTextureFileAttr().Get().path)
    red = channels["R"]
    assert red.shape == (512, 1024)
    assert red[:256].mean() > 0 and red[256:].max() == 0  # sky above the horizon (pole +y = world +z), none below
    row, column = np.unravel_index(np.argmax(red), red.shape)
    theta, phi = math.pi * (row + 0.5) / 512, 2 * math.pi * (column + 0.5) / 1024
    local = np.array([math.sin(phi) * math.sin(theta), math.cos(theta), -math.cos(phi) * math.sin(theta)])
    world = np.array(dome.ComputeLocalToWorldTransform(0)).T[:3, :3] @ local
    sun = np.array([0.3, 0.5, 0.6]) / np.linalg.norm([0.3, 0.5, 0.6])
    assert float(world @ sun) > math.cos(math.radians(1.0))  # the brightest pixel is the sun


# --- folders of meshes, and refusals ---------------------------------------------------------------------


@pytest.mark.parametrize("mesh_format", ["ply", "obj", "glb"])
def test_mesh_folders_hold_the_same_geometry(tmp_path: Path, mesh_format: str) -> None:
    import trimesh

    cache = ["--cache", str(tmp_path / "cache"), "-q"]
    stage_path = tmp_path / "ice.usdc"
    assert main(["export", str(TINY_ICE), "-o", str(stage_path), "--frames", "2-3", *cache]) == 0
    folder = tmp_path / "meshes"
    assert main(["export", str(TINY_ICE), "-o", str(folder), "--frames", "2-3", "--format", mesh_format, *cache]) == 0
    from pxr import UsdGeom

    stage = open_stage(stage_path)
    for frame in (2, 3):
        for name in ("ground", "ice"):
            mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/Objects/{name}"))
            points = np.array(mesh.GetPointsAttr().Get(frame), dtype=np.float64)
            faces = np.array(mesh.GetFaceVertexIndicesAttr().Get(frame)).reshape(-1, 3)
            loaded = trimesh.load(folder / f"{name}.{frame:04d}.{mesh_format}", process=False, force="mesh")
            assert len(loaded.faces) == len(faces)
            tolerance = 0.0 if mesh_format == "ply" else 1e-6
            np.testing.assert_allclose(
                np.sort(loaded.vertices[loaded.faces].reshape(-1, 9), axis=0),
                np.sort(points[faces].reshape(-1, 9), axis=0),
                atol=tolerance,
            )


def test_an_export_never_replaces_a_folder_it_did_not_write(tmp_path: Path, capsys) -> None:
    keep = tmp_path / "shot_textures"
    keep.mkdir()
    (keep / "mine.txt").write_text("a user's file")
    assert main(["export", str(TINY_ICE), "-o", str(tmp_path / "shot.usda"), "--frames", "0-0", "--no-cache"]) == 2
    error = capsys.readouterr().err
    assert "shot_textures" in error and "not a texture folder crackle wrote" in error
    assert (keep / "mine.txt").read_text() == "a user's file"
    assert not (tmp_path / "shot.usda").exists()


def test_a_second_export_replaces_its_own_textures(tmp_path: Path) -> None:
    out = tmp_path / "shot.usda"
    for _ in range(2):
        assert main(["export", str(TINY_ICE), "-o", str(out), "--frames", "2-2", "--no-cache", "-q"]) == 0
    assert sorted(path.name for path in (tmp_path / "shot_textures").iterdir()) == [".crackle-export", "ice_2_relief.png"]
    assert [path.name for path in tmp_path.iterdir() if path.name.startswith(".crackle-tmp")] == []


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["-o", "{tmp}/shot.abc"], "a USD stage ends in .usda, .usdc, .usd"),
        (["-o", "{tmp}"], "is a folder"),
        (["-o", "{tmp}/file.txt", "--format", "ply"], "writes a folder of meshes"),
    ],
)
def test_bad_outputs_are_refused_before_any_work(tmp_path: Path, capsys, arguments: list[str], message: str) -> None:
    (tmp_path / "file.txt").write_text("x")
    if "{tmp}" in arguments[1] and arguments[1] == "{tmp}":
        arguments = ["-o", str(tmp_path / "folder.usda")]
        (tmp_path / "folder.usda").mkdir()
    arguments = [part.replace("{tmp}", str(tmp_path)) for part in arguments]
    assert main(["export", str(TINY_ICE), *arguments, "--no-cache"]) == 2
    assert message in capsys.readouterr().err


def test_a_mesh_format_is_checked(tmp_path: Path) -> None:
    from pipeline.export.shot import ExportError, export_mesh, write_mesh_frame
    from pipeline.geometry.object_frame import ObjectFrame
    from pipeline.geometry.shading import ShadedMesh

    item = ObjectFrame("thing", ShadedMesh(np.eye(3), np.array([[0, 1, 2]])), ShadedMesh(np.zeros((0, 3)), np.zeros((0, 3), int)))
    with pytest.raises(ExportError, match="--format 'stl'"):
        write_mesh_frame(tmp_path, "thing", 0, "stl", export_mesh(item))


def test_no_frames_is_an_error(tmp_path: Path) -> None:
    from pipeline.export.shot import ExportError
    from pipeline.export.usd import write_stage
    from pipeline.scene.loader import load_scene

    scene = load_scene(TINY_ICE, Atlas(ATLAS_ROOT))
    with pytest.raises(ExportError, match="no frames to export"):
        write_stage(tmp_path / "empty.usda", scene, iter(()), 0, (16, 12))
    assert not (tmp_path / "empty.usda").exists()


def test_a_write_that_fails_leaves_nothing(tmp_path: Path, monkeypatch) -> None:
    from pxr import Sdf

    from pipeline.export.shot import ExportError

    monkeypatch.setattr(Sdf.Layer, "Export", lambda self, path: False)
    out = tmp_path / "shot.usda"
    with pytest.raises(ExportError, match="USD could not write the stage"):
        main_raise(["export", str(TINY_ICE), "-o", str(out), "--frames", "2-2", "--no-cache", "-q"])
    assert sorted(path.name for path in tmp_path.iterdir()) == []


def main_raise(argv: list[str]) -> None:
    from pipeline.cli import build_parser

    arguments = build_parser().parse_args(argv)
    arguments.run(arguments)


def test_prim_names_are_valid_and_unique() -> None:
    from pipeline.export.usd import prim_names

    assert prim_names(["vase", "my object", "my-object", "3d"]) == ["vase", "my_object", "my_object_2", "_d"]


def test_the_shipped_scene_exports_with_its_textures(tmp_path: Path) -> None:
    """The chessboard scene (a file texture? a baked one) exports and validates."""
    from pipeline.export.usd import validation_errors

    out = tmp_path / "chess.usdc"
    scene = REPO / "scenes" / "chessboard.toml"
    assert main(["export", str(scene), "-o", str(out), "--frames", "0-0", "--no-cache", "-q"]) == 0
    assert validation_errors(out) == []
    assert (tmp_path / "chess_textures").is_dir()
    shutil.rmtree(tmp_path / "chess_textures")


def test_cracks_drawn_as_maps_export_as_an_atlas_colour_per_frame(tmp_path: Path) -> None:
    """Issue 39: the wall's crack drawn as maps is not carved; the stage binds the wall to a
    material whose colour is a texture over its atlas, written where the maps change, and dark
    where the crack is (the crack material's colour), the marble around it."""
    import imageio.v3 as iio
    from pxr import UsdShade

    from pipeline.export.usd import validation_errors

    text = (REPO / "scenes" / "ramp.toml").read_text()
    scene = tmp_path / "ramp.toml"
    scene.write_text(text.replace('template = "stone/branching"', 'template = "stone/branching"\nlod = "maps"', 1))
    out = tmp_path / "ramp.usda"
    assert main(["export", str(scene), "-o", str(out), "--no-cache", "-q", "--atlas", str(ATLAS_ROOT)]) == 0
    assert validation_errors(out) == []
    stage = open_stage(out)
    wall = stage.GetPrimAtPath("/World/Objects/wall")
    bound, _ = UsdShade.MaterialBindingAPI(wall).ComputeBoundMaterial()
    assert bound.GetPath().name == "wall_maps"
    file_input = UsdShade.Shader(stage.GetPrimAtPath("/World/Looks/wall_maps/crack_maps")).GetInput("file")
    samples = file_input.GetAttr().GetTimeSamples()
    assert samples == [0.0]  # one frame, one picture
    picture = iio.imread(tmp_path / file_input.GetAttr().Get(0).path)
    assert picture.shape[0] == picture.shape[1] >= 256
    dark = picture[..., :3].max(axis=2) < 120  # the crack material, [0.12, 0.11, 0.1]: 97 in sRGB
    assert 0 < dark.mean() < 0.01 and np.median(picture[..., :3]) > 150  # a crack on marble
    # Nothing was carved: the wall is its box.
    from pxr import UsdGeom

    assert len(UsdGeom.Mesh(wall).GetFaceVertexCountsAttr().Get(0)) == 12
