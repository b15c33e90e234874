"""Look development: lights that reach under glass, environments, materials (absorption, textures,
two-sided crack walls), depth of field, and auxiliary layers a denoiser can use.

Each test renders a small scene written on the fly (32 x 24 pixels or so) and checks a property a
user would see, measured on the image: brighter where a light points, colour by thickness, the
albedo of what lies under glass, the crack mask of a crack seen through a glass wall.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO

from pipeline.crack.atlas import Atlas
from pipeline.materials import ATLAS_MATERIALS, KINDS
from pipeline.render.exr import read_exr, write_image
from pipeline.render.mitsuba_backend import MitsubaRenderer, bsdf_dict
from pipeline.scene import procedural
from pipeline.scene.loader import load_scene
from pipeline.scene.model import Material
from pipeline.stages.frames import frame_geometry, prepare
from pipeline.stages.request import RenderRequest
from pipeline.stages.sequence import render_sequence

pytestmark = pytest.mark.render

HEADER = """version = 1
name = "look"
[render]
resolution = [{width}, {height}]
spp = {spp}
max_depth = 12
aovs = ["albedo", "N", "depth", "crack"]
[camera]
fov = 40.0
keys = [{{ time = 0.0, origin = [0.0, -0.01, 4.0], target = [0.0, 0.0, 0.0], up = [0.0, 1.0, 0.0] }}]
"""

FLOOR = """
[[objects]]
name = "floor"
primitive = "box"
size = [6.0, 6.0, 0.2]
translate = [0.0, 0.0, -0.1]
material = {floor}
"""


def render(
    tmp_path: Path,
    body: str,
    variant: str,
    width: int = 32,
    height: int = 24,
    spp: int = 32,
    layers: tuple[str, ...] = ("albedo", "N", "depth", "crack"),
    name: str = "look.toml",
) -> dict[str, np.ndarray]:
    path = tmp_path / name
    path.write_text(HEADER.format(width=width, height=height, spp=spp) + body)
    scene = load_scene(path, Atlas(ATLAS_ROOT))
    objects = frame_geometry(prepare(scene, Atlas(ATLAS_ROOT)), 0.0)
    renderer = MitsubaRenderer(scene, layers, variant)
    frame = renderer.render(objects, 0.0, 1)
    renderer.close()
    return {"beauty": frame.beauty, **frame.layers}


def luminance(image: np.ndarray) -> np.ndarray:
    return image[..., :3] @ np.array([0.2126, 0.7152, 0.0722])


# --- materials ------------------------------------------------------------------------------------


def test_the_registry_is_one_table() -> None:
    from pipeline.crack.template import MATERIALS

    assert MATERIALS == ATLAS_MATERIALS == ("glass", "ice", "stone", "wood", "clay", "metal")
    for name, kind in KINDS.items():
        bsdf = bsdf_dict(Material(name, kind.color, kind.roughness, kind.ior))
        assert bsdf["type"] in ("dielectric", "diffuse", "roughconductor", "roughplastic", "plastic", "conductor"), name


@pytest.mark.parametrize(
    "material,expected",
    [
        (Material("glass", (1, 1, 1), ior=1.5), {"type": "dielectric", "int_ior": 1.5}),
        (Material("ice", (1, 1, 1), ior=1.31), {"type": "dielectric", "int_ior": 1.31}),
        (Material("ice", (1, 1, 1), roughness=0.3, ior=1.31), {"type": "roughdielectric", "alpha": 0.3}),
        (Material("stone", (0.5, 0.5, 0.5)), {"type": "diffuse"}),
        (Material("stone", (0.5, 0.5, 0.5), two_sided=True), {"type": "twosided"}),
        (Material("marble", (0.8, 0.8, 0.8), 0.08, 1.49), {"type": "roughplastic", "alpha": 0.08}),
        (Material("metal", (0.9, 0.9, 0.9), 0.2), {"type": "roughconductor", "material": "Al"}),
    ],
)
def test_bsdfs(material: Material, expected: dict) -> None:
    bsdf = bsdf_dict(material)
    assert all(bsdf[k] == v for k, v in expected.items())


def test_scene_materials_get_their_defaults(tmp_path: Path) -> None:
    path = tmp_path / "defaults.toml"
    path.write_text(
        HEADER.format(width=8, height=8, spp=1)
        + FLOOR.format(floor='"marble"')
        + '\n[[objects]]\nname = "pane"\nprimitive = "pane"\nmaterial = { type = "glass", frosted = true }\n'
    )
    scene = load_scene(path, Atlas(ATLAS_ROOT))
    floor, pane = scene.objects
    assert floor.material.texture is not None and floor.material.texture.kind == "marble"
    assert floor.material.roughness == KINDS["marble"].roughness and floor.material.ior == 1.49
    assert pane.material.ior == 1.5 and pane.material.roughness == KINDS["glass"].frosted_roughness


def test_absorption_colours_by_thickness(tmp_path: Path, variant: str) -> None:
    """A thick blue-tinted slab is bluer than a thin one; both are clear in red only where thin."""
    body = (
        FLOOR.format(floor='{ type = "diffuse", color = 0.8 }')
        + """
[environment]
radiance = 1.0
[[objects]]
name = "thin"
primitive = "pane"
size = [0.9, 1.8, 0.02]
translate = [-0.5, 0.0, 0.02]
material = { type = "glass", tint = [0.3, 0.6, 0.95], tint_distance = 0.1 }
[[objects]]
name = "thick"
primitive = "pane"
size = [0.9, 1.8, 0.4]
translate = [0.5, 0.0, 0.2]
material = { type = "glass", tint = [0.3, 0.6, 0.95], tint_distance = 0.1 }
"""
    )
    image = render(tmp_path, body, variant, width=48, height=32, spp=64)["beauty"]
    thin, thick = image[12:20, 14:19, :3].mean(axis=(0, 1)), image[12:20, 29:34, :3].mean(axis=(0, 1))
    assert thick[0] < 0.5 * thin[0]  # red is absorbed along the path: much more through 0.4 than 0.02
    assert thick[2] / thick[0] > 2 * thin[2] / thin[0]  # the thick slab is far bluer


def test_textures_vary_and_follow_the_object(tmp_path: Path, variant: str) -> None:
    plain = render(
        tmp_path,
        FLOOR.format(floor='{ type = "wood", color = [0.6, 0.4, 0.2] }') + "\n[environment]\nradiance = 1.0\n",
        variant,
        layers=("albedo",),
    )
    wood = render(
        tmp_path,
        FLOOR.format(floor='{ type = "wood", color = [0.6, 0.4, 0.2], texture = { type = "wood", scale = 4.0 } }')
        + "\n[environment]\nradiance = 1.0\n",
        variant,
        layers=("albedo",),
    )
    spread = lambda image: image[4:20, 4:28].std(axis=(0, 1)).max()  # noqa: E731  per channel, over pixels
    assert spread(plain["albedo"]) < 0.01 < spread(wood["albedo"])


def test_a_texture_from_a_file(tmp_path: Path, variant: str) -> None:
    import imageio.v3 as iio

    stripes = np.zeros((16, 16, 3), np.uint8)
    stripes[:, :8] = 255
    iio.imwrite(tmp_path / "stripes.png", stripes)
    image = render(
        tmp_path,
        FLOOR.format(floor='{ type = "stone", texture = { file = "stripes.png", scale = 1.0 } }')
        + "\n[environment]\nradiance = 1.0\n",
        variant,
        layers=("albedo",),
    )
    albedo = image["albedo"][..., 0]
    assert albedo.max() > 0.9 and albedo.min() < 0.1


# --- auxiliary layers ------------------------------------------------------------------------------


GLASS_OVER_FLOOR = (
    FLOOR.format(floor='{ type = "diffuse", color = [0.2, 0.6, 0.3] }')
    + """
[environment]
radiance = 1.0
[[objects]]
name = "glass"
primitive = "pane"
size = [6.0, 6.0, 0.1]
translate = [0.0, 0.0, 0.2]
material = "glass"
"""
)


def test_albedo_under_glass_is_what_lies_under_it(tmp_path: Path, variant: str) -> None:
    layers = render(tmp_path, GLASS_OVER_FLOOR, variant)
    albedo = layers["albedo"][6:18, 8:24].mean(axis=(0, 1))
    # The floor's colour times the glass's transmission (about 0.92 in, 0.92 out at normal incidence).
    assert albedo[1] > 0.4 and albedo[0] < albedo[1] and albedo[2] < albedo[1]
    assert np.allclose(albedo / albedo[1], np.array([0.2, 0.6, 0.3]) / 0.6, atol=0.08)
    normal = layers["N"][6:18, 8:24].mean(axis=(0, 1))
    assert normal[2] > 0.95  # the floor's normal: up
    assert np.all(layers["depth"][6:18, 8:24] > 3.0)  # the first hit is the glass, 3.8 away


def test_the_crack_mask_sees_through_glass(variant: str, tmp_path: Path) -> None:
    """The vase's crack seen through its glass wall counts: an opaque vase (first hits only) covers
    far less of the crack than the glass one."""
    vase = REPO / "scenes" / "vase.toml"
    scene = load_scene(vase, Atlas(ATLAS_ROOT))
    scene = dataclasses.replace(scene, render=dataclasses.replace(scene.render, denoise=False))
    opaque_objects = tuple(
        dataclasses.replace(o, material=Material("stone", (0.5, 0.5, 0.5)), crack_material=Material("stone", (0.5, 0.5, 0.5)))
        if o.name == "vase"
        else o
        for o in scene.objects
    )
    masks = {}
    for label, candidate in (("glass", scene), ("opaque", dataclasses.replace(scene, objects=opaque_objects))):
        objects = frame_geometry(prepare(candidate, Atlas(ATLAS_ROOT)), 0.0)
        # Every sample for the mask (guide_spp): what is tested is the chain, not the coverage steps.
        renderer = MitsubaRenderer(candidate, ("crack",), variant, resolution=(120, 90), spp=16, guide_spp=16)
        masks[label] = renderer.render(objects, 0.0, 3).layers["crack"][..., 0]
        renderer.close()
    assert masks["glass"].max() == 1.0
    # The whole star, not a sliver: 1.14 % of the pixels before issue 36's hairline tips, 0.96 %
    # with them (the walls narrow and grow shallow towards every tip); a sliver is a tenth of that.
    assert (masks["glass"] > 0.5).mean() > 0.008
    assert masks["glass"].sum() > 1.5 * masks["opaque"].sum()


# --- lights, environments, camera -------------------------------------------------------------------


@pytest.mark.parametrize(
    "light",
    [
        'type = "rectangle"\nposition = [1.0, 0.0, 1.0]\ntarget = [1.0, 0.0, 0.0]\nsize = [0.6, 0.6]\nradiance = 20.0',
        'type = "disk"\nposition = [1.0, 0.0, 1.0]\ntarget = [1.0, 0.0, 0.0]\nradius = 0.4\nradiance = 20.0',
        'type = "sphere"\nposition = [1.0, 0.0, 0.6]\nradius = 0.2\nradiance = 20.0',
        'type = "spot"\nposition = [1.0, 0.0, 2.0]\ntarget = [1.0, 0.0, 0.0]\nintensity = 20.0\n'
        "cutoff_angle = 15.0\nbeam_width = 10.0",
        'type = "point"\nposition = [1.0, 0.0, 0.5]\nintensity = 3.0',
    ],
)
def test_lights_light_where_they_are(tmp_path: Path, variant: str, light: str) -> None:
    body = (
        FLOOR.format(floor='{ type = "diffuse", color = 0.8 }') + "\n[environment]\nradiance = 0.0\n[[lights]]\n" + light + "\n"
    )
    image = luminance(render(tmp_path, body, variant, layers=())["beauty"])
    right, left = image[:, 20:].mean(), image[:, :12].mean()
    assert right > 3 * left and right > 0.02


def test_an_area_light_lights_under_glass(tmp_path: Path, variant: str) -> None:
    """Delta lights cannot reach a floor under smooth glass in a path tracer; an area light can."""
    glass = GLASS_OVER_FLOOR.replace("radiance = 1.0", "radiance = 0.0")
    sun = glass + '\n[[lights]]\ntype = "directional"\ndirection = [0.0, 0.0, -1.0]\nirradiance = 3.0\n'
    box = (
        glass + '\n[[lights]]\ntype = "rectangle"\nposition = [2.5, 0.0, 1.5]\ntarget = [0.0, 0.0, 0.0]\n'
        "size = [1.5, 1.5]\nradiance = 6.0\n"
    )
    # (beside the view, so that the light's back does not hide the floor from the camera)
    under_sun = luminance(render(tmp_path, sun, variant, layers=())["beauty"])[6:18, 8:24].mean()
    under_box = luminance(render(tmp_path, box, variant, layers=())["beauty"])[6:18, 8:24].mean()
    assert under_sun < 0.02 < under_box


def test_two_sided_area_lights_emit_both_ways(tmp_path: Path, variant: str) -> None:
    base = FLOOR.format(floor='{ type = "diffuse", color = 0.8 }') + "\n[environment]\nradiance = 0.0\n[[lights]]\n"
    facing_up = 'type = "rectangle"\nposition = [0.0, 0.0, 1.0]\ntarget = [0.0, 0.0, 2.0]\nsize = [1.0, 1.0]\nradiance = 10.0\n'
    one = luminance(render(tmp_path, base + facing_up, variant, layers=())["beauty"])
    two = luminance(render(tmp_path, base + facing_up + "two_sided = true\n", variant, layers=())["beauty"])
    assert two[:, :6].mean() > 0.01 and one[:, :6].mean() < 0.2 * two[:, :6].mean()


def test_environment_maps_have_z_up_and_rotate(tmp_path: Path, variant: str) -> None:
    sky = np.zeros((32, 64, 3), np.float32)
    sky[:6] = 4.0  # the top rows: straight up
    write_image(tmp_path / "top.exr", sky)
    body = FLOOR.format(floor='{ type = "diffuse", color = 0.8 }') + '\n[environment]\ntype = "envmap"\nfile = "top.exr"\n'
    lit_from_above = luminance(render(tmp_path, body, variant, layers=())["beauty"]).mean()
    assert lit_from_above > 0.5
    facing = np.zeros((32, 64, 3), np.float32)
    facing[10:22, 28:36] = 20.0  # the centre column, at the horizon: faces -y
    write_image(tmp_path / "front.exr", facing)
    camera = "\n".join(
        line
        if not line.startswith("keys")
        else "keys = [{{ time = 0.0, origin = [0.0, 0.0, 0.0], target = [0.0, -1.0, 0.0], up = [0.0, 0.0, 1.0] }}]"
        for line in HEADER.splitlines()
    )
    for rotation, expected in ((0.0, True), (180.0, False)):
        path = tmp_path / f"front{int(rotation)}.toml"
        path.write_text(
            camera.format(width=16, height=12, spp=4)
            + f'\n[environment]\ntype = "envmap"\nfile = "front.exr"\nrotation = {rotation}\n'
            + '[[objects]]\nname = "dot"\nprimitive = "sphere"\nsize = [0.01]\ntranslate = [0.0, 0.0, -5.0]\n'
        )
        scene = load_scene(path, Atlas(ATLAS_ROOT))
        renderer = MitsubaRenderer(scene, (), variant)
        seen = luminance(renderer.render(frame_geometry(prepare(scene, Atlas(ATLAS_ROOT)), 0.0), 0.0, 1).beauty).mean()
        assert (seen > 1.0) == expected, (rotation, seen)


def test_the_sun_and_sky(tmp_path: Path, variant: str) -> None:
    body = (
        FLOOR.format(floor='{ type = "diffuse", color = 0.8 }')
        + """
[environment]
type = "sunsky"
sun_direction = [0.3, 0.2, 0.9]
[[objects]]
name = "post"
primitive = "box"
size = [0.3, 0.3, 1.5]
translate = [0.0, 0.0, 0.75]
material = "stone"
"""
    )
    image = luminance(render(tmp_path, body, variant, layers=())["beauty"])
    assert image.mean() > 0.05
    # The post's shadow falls away from the sun (towards -x, -y): darker there than opposite.
    assert image[14:18, 10:14].mean() < image[6:10, 18:22].mean()


def test_depth_of_field(tmp_path: Path, variant: str) -> None:
    """With a wide aperture focused on the floor, a raised object is blurred; a pinhole keeps it sharp."""
    body = (
        FLOOR.format(floor='{ type = "diffuse", color = 0.1 }')
        + """
[environment]
radiance = 1.0
[[objects]]
name = "card"
primitive = "box"
size = [0.6, 0.6, 0.05]
translate = [0.0, 0.0, 2.5]
material = { type = "diffuse", color = 0.9 }
"""
    )
    sharp = luminance(render(tmp_path, body, variant, layers=(), width=48, height=36, spp=64)["beauty"])
    lens = body.replace("[environment]", "[environment]") + ""
    path_text = HEADER.replace("fov = 40.0", "fov = 40.0\naperture_radius = 0.15\nfocus_point = [0.0, 0.0, 0.0]")
    path = tmp_path / "lens.toml"
    path.write_text(path_text.format(width=48, height=36, spp=64) + lens)
    scene = load_scene(path, Atlas(ATLAS_ROOT))
    assert scene.camera.thin_lens and np.isclose(scene.camera.keys[0].focus_distance, 4.0, atol=1e-3)
    renderer = MitsubaRenderer(scene, (), variant)
    blurred = luminance(renderer.render(frame_geometry(prepare(scene, Atlas(ATLAS_ROOT)), 0.0), 0.0, 1).beauty)
    edge = lambda image: float(np.abs(np.diff(image, axis=1)).max())  # noqa: E731
    assert edge(blurred) < 0.6 * edge(sharp)


def test_f_numbers_and_keyed_focus(tmp_path: Path) -> None:
    text = HEADER.replace("fov = 40.0", "fov = 40.0\nf_number = 2.0").replace(
        "keys = [{{ time = 0.0, origin = [0.0, -0.01, 4.0], target = [0.0, 0.0, 0.0], up = [0.0, 1.0, 0.0] }}]",
        "keys = [{{ time = 0.0, origin = [0.0, -0.01, 4.0], target = [0.0, 0.0, 0.0], up = [0.0, 1.0, 0.0], "
        "focus_distance = 2.0 }},\n"
        "        {{ time = 1.0, origin = [0.0, -0.01, 4.0], target = [0.0, 0.0, 0.0], up = [0.0, 1.0, 0.0], "
        "focus_distance = 4.0 }}]",
    )
    path = tmp_path / "pull.toml"
    path.write_text(text.format(width=8, height=8, spp=1) + FLOOR.format(floor='"stone"'))
    camera = load_scene(path, Atlas(ATLAS_ROOT)).camera
    focal = 0.018 / np.tan(np.radians(20.0))  # a 36 mm sensor across 40 degrees, in metres
    assert np.isclose(camera.keys[0].aperture_radius, focal / 4.0)
    assert np.isclose(camera.at(0.5).focus_distance, 3.0)  # a focus pull, interpolated


def test_the_studio_environment_is_made_by_crackle(tmp_path: Path) -> None:
    from pipeline.cli import main

    assert main(["environment", "studio", "-o", str(tmp_path / "studio.exr")]) == 0
    committed, _ = read_exr(REPO / "scenes" / "hdri" / "studio.exr")
    made, _ = read_exr(tmp_path / "studio.exr")
    for channel in "RGB":
        assert np.array_equal(committed[channel], made[channel]), channel
    assert np.array_equal(made["G"], procedural.studio_environment()[..., 1])


@pytest.mark.parametrize("name", ["vase.toml", "icefield.toml"])
def test_the_shipped_scenes_denoise_and_keep_their_cracks(tmp_path: Path, variant: str, name: str) -> None:
    scene = load_scene(REPO / "scenes" / name, Atlas(ATLAS_ROOT))
    last = scene.render.frames[1]
    summary = render_sequence(scene, RenderRequest((last, last), tmp_path, variant, resolution=(96, 64)), Atlas(ATLAS_ROOT))
    channels, header = read_exr(summary.paths[0])
    assert header["denoiser"].startswith("oidn") and "noisy.R" in channels
    crack = channels["crack.Y"] > 0.5
    assert crack.mean() > 0.005
    beauty = np.stack([channels[c] for c in "RGB"], -1).astype(np.float64)
    assert np.isfinite(beauty).all() and beauty.mean() > 0.02


# --- relief on crack walls (issue 36, part 2) ---------------------------------------------------------

PANE = """
[[objects]]
name = "pane"
primitive = "pane"
size = [2.0, 2.0, 0.2]
material = {material}
{crack_material}
[[objects.cracks]]
template = "glass/star"
at = [0.0, 0.0, 0.1]
toward = [1.0, 0.0, 0.0]
scale = 0.8
"""


def pane_scene(tmp_path: Path, material: str = '"glass"', crack_material: str = "", width: int = 8, spp: int = 1):
    path = tmp_path / "relief.toml"
    path.write_text(
        HEADER.format(width=width, height=width, spp=spp)
        + PANE.format(material=material, crack_material=f"crack_material = {crack_material}" if crack_material else "")
    )
    return load_scene(path, Atlas(ATLAS_ROOT))


@pytest.mark.parametrize(
    "crack_material, expected",
    [
        ("", (0.1, KINDS["glass"].relief, 0)),  # glass walls carry the material's relief by default
        ('{ type = "ice" }', (0.1, KINDS["ice"].relief, 0)),
        ('{ type = "glass", relief = false }', None),
        ('{ type = "stone" }', None),  # the other kinds: flat unless asked
        ('{ type = "stone", relief = true }', (0.1, 0.35, 0)),
        ('{ type = "glass", relief = { scale = 0.02, strength = 0.8, seed = 4 } }', (0.02, 0.8, 4)),
    ],
)
def test_crack_walls_get_their_materials_relief(tmp_path: Path, crack_material: str, expected) -> None:
    relief = pane_scene(tmp_path, crack_material=crack_material).objects[0].crack_material.relief
    assert (None if relief is None else (relief.scale, relief.strength, relief.seed)) == expected


@pytest.mark.parametrize(
    "crack_material, message",
    [
        ('{ type = "glass", relief = 3 }', r"crack_material.relief: must be a table like true, false or"),
        ('{ type = "glass", relief = { depth = 1 } }', r"crack_material.relief.depth: unknown field"),
        (
            '{ type = "glass", relief = { strength = 2.0 } }',
            r"crack_material.relief.strength: must be a finite number > 0 and <= 1, got 2.0",
        ),
        ('{ type = "glass", relief = { scale = 0 } }', r"crack_material.relief.scale: must be a finite number > 0, got 0"),
        (
            '{ type = "glass", relief = { resolution = 4 } }',
            r"crack_material.relief.resolution: must be a whole number in 16..4096, got 4",
        ),
    ],
)
def test_a_bad_relief_is_named(tmp_path: Path, crack_material: str, message: str) -> None:
    from pipeline.scene.model import SceneError

    with pytest.raises(SceneError, match=message):
        pane_scene(tmp_path, crack_material=crack_material)


def test_the_relief_map_tiles_is_seeded_and_leans_as_strong_as_asked() -> None:
    first, again, other = (
        procedural.relief_normals(64, 2, 0.4),
        procedural.relief_normals(64, 2, 0.4),
        procedural.relief_normals(64, 3, 0.4),
    )
    assert np.array_equal(first, again) and not np.array_equal(first, other)
    normals = first.astype(np.float64) * 2.0 - 1.0
    assert np.allclose(np.linalg.norm(normals, axis=-1), 1.0, atol=1e-6) and normals[..., 2].min() > 0
    steepest = np.degrees(np.arccos(normals[..., 2].min()))
    assert steepest == pytest.approx(np.degrees(np.arctan(2 * 0.4)), abs=0.01)
    # It tiles: across the wrap the map changes no more than between neighbours inside it.
    inside = np.abs(np.diff(first, axis=0)).mean()
    assert np.abs(first[0] - first[-1]).mean() < 1.5 * inside
    assert np.abs(first[:, 0] - first[:, -1]).mean() < 1.5 * np.abs(np.diff(first, axis=1)).mean()


def test_the_relief_is_on_the_crack_walls_only(tmp_path: Path, variant: str) -> None:
    """The walls' BSDF is a normal map over the material's and their mesh has texture coordinates;
    the object's surface of the same material has neither. With relief off the walls are flat."""
    glass = pane_scene(tmp_path).objects[0].material
    assert bsdf_dict(glass, walls=True)["type"] == "normalmap" and bsdf_dict(glass)["type"] == "dielectric"
    for crack_material, relieved in (("", True), ('{ type = "glass", relief = false }', False)):
        scene = pane_scene(tmp_path, crack_material=crack_material)
        objects = frame_geometry(prepare(scene, Atlas(ATLAS_ROOT)), 0.0)
        pane = objects[0]
        assert len(pane.crack.faces) > 0
        assert (pane.crack.uvs is not None) == relieved and pane.surface.uvs is None
        renderer = MitsubaRenderer(scene, (), variant)
        renderer.render(objects, 0.0, 1)
        shapes = {shape.id(): shape for shape in renderer._mi_scene.shapes()}
        walls, surface = shapes["pane_crack"], shapes["pane_surface"]
        assert ("normalmap" in str(walls.bsdf()).lower()) == relieved
        assert "normalmap" not in str(surface.bsdf()).lower()
        assert walls.has_vertex_texcoords() == relieved
        renderer.close()


def test_relief_changes_the_crack_walls_not_the_rest(tmp_path: Path, variant: str) -> None:
    """Clear glass walls seen from above: the relief moves the crack's pixels only (the crack mask,
    grown by a pixel for the reconstruction filter), and keeps the guides' mask as it was."""
    looks = {}
    for name, crack_material in (
        ("flat", '{ type = "glass", relief = false }'),
        ("relief", '{ type = "glass", relief = { strength = 0.8 } }'),
    ):
        scene = pane_scene(tmp_path, crack_material=crack_material, width=48, spp=16)
        objects = frame_geometry(prepare(scene, Atlas(ATLAS_ROOT)), 0.0)
        renderer = MitsubaRenderer(scene, ("crack",), variant, guide_spp=16)
        frame = renderer.render(objects, 0.0, 1)
        renderer.close()
        looks[name] = (frame.beauty[..., :3].astype(np.float64), frame.layers["crack"][..., 0])
    (flat, flat_mask), (relief, relief_mask) = looks["flat"], looks["relief"]
    assert np.array_equal(flat_mask, relief_mask)
    from scipy import ndimage

    near = ndimage.binary_dilation(flat_mask > 0, iterations=1)
    changed = np.abs(relief - flat).max(axis=-1) > 1e-6
    assert changed[near].any()
    assert not changed[~near].any()


# --- scattering ice (issue 36, part 3) ----------------------------------------------------------------


def test_a_scattering_dielectric_gets_a_scattering_medium(tmp_path: Path) -> None:
    from pipeline.render.mitsuba_backend import medium_dict

    ice = (
        pane_scene(tmp_path, material='{ type = "ice", tint = [0.6, 0.8, 0.95], tint_distance = 0.3, scatter = 0.5 }')
        .objects[0]
        .material
    )
    assert ice.scatter == 0.5 and ice.has_medium
    medium = medium_dict(ice)
    sigma_a, sigma_s = np.array(ice.absorption()), np.full(3, 2.0)
    sigma_t = np.array(medium["sigma_t"]["value"]) * medium["scale"]
    assert np.allclose(sigma_t, sigma_a + sigma_s)
    assert np.allclose(medium["albedo"]["value"], sigma_s / (sigma_a + sigma_s)) and medium["phase"]["g"] == 0.6
    clear = pane_scene(tmp_path, material='{ type = "ice", scatter = 1.0 }').objects[0].material
    assert clear.has_medium and not clear.absorbing and np.allclose(medium_dict(clear)["albedo"]["value"], 1.0)
    tinted = pane_scene(tmp_path, material='{ type = "ice", tint = [0.6, 0.8, 0.95] }').objects[0].material
    assert medium_dict(tinted)["albedo"] == 0.0 and "phase" not in medium_dict(tinted)  # absorption only, as before
    assert medium_dict(pane_scene(tmp_path).objects[0].material) is None


def test_only_glass_and_ice_scatter(tmp_path: Path) -> None:
    from pipeline.scene.model import SceneError

    with pytest.raises(SceneError, match=r"material.scatter: only glass and ice scatter light inside; stone is opaque"):
        pane_scene(tmp_path, material='{ type = "stone", scatter = 0.5 }')
    with pytest.raises(SceneError, match=r"material.scatter: must be a finite number > 0, got 0"):
        pane_scene(tmp_path, material='{ type = "ice", scatter = 0 }')


def test_scattering_ice_renders_with_volpath_and_lightens_its_depth(tmp_path: Path, variant: str) -> None:
    """Seen from above over a dark floor, a scattering pane sends light back out of its depth: it
    is brighter than the same pane clear, and the renderer uses volpath."""
    looks = {}
    for name, ice in (("clear", '{ type = "ice" }'), ("scatter", '{ type = "ice", scatter = 0.3 }')):
        body = FLOOR.format(floor='{ type = "stone", color = [0.05, 0.05, 0.05] }') + PANE.format(material=ice, crack_material="")
        path = tmp_path / f"{name}.toml"
        path.write_text(
            HEADER.format(width=16, height=16, spp=16)
            + body.replace("translate = [0.0, 0.0, -0.1]", "translate = [0.0, 0.0, -0.3]")
        )
        scene = load_scene(path, Atlas(ATLAS_ROOT))
        renderer = MitsubaRenderer(scene, (), variant)
        looks[name] = (
            renderer.render(frame_geometry(prepare(scene, Atlas(ATLAS_ROOT)), 0.0), 0.0, 1).beauty,
            renderer.integrator_name,
        )
        renderer.close()
    assert looks["scatter"][1] == "volpath" and looks["clear"][1] == "path"
    assert luminance(looks["scatter"][0]).mean() > 1.2 * luminance(looks["clear"][0]).mean()
