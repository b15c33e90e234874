"""The crushed zone at a crack's impact node (issue 36, part 2): crater, frosted walls, their look."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.crack.atlas import Atlas
from pipeline.geometry.carve import cutter_solid
from pipeline.geometry.impact import (
    CRATER_DEPTH_SHARE,
    CRATER_THICKNESS_SHARE,
    ImpactZone,
    crater_volume,
    crushed_levels,
    crushed_weights,
    impact_zone,
)
from pipeline.geometry.primitives import primitive_mesh
from pipeline.geometry.shading import ShadedMesh
from pipeline.geometry.surface import signed_volume
from pipeline.materials import KINDS
from pipeline.render.mitsuba_backend import CRUSHED_LEVELS, CRUSHED_PARTS, MitsubaRenderer, crushed_bsdf_dict, crushed_roughness
from pipeline.scene.loader import load_scene
from pipeline.scene.model import NO_IMPACT, Impact, SceneError
from pipeline.stages.frames import frame_geometry, prepare

HEADER = """version = 1
name = "impact"
[render]
resolution = [{width}, {width}]
spp = {spp}
max_depth = 12
aovs = ["crack"]
[camera]
fov = 3.0
keys = [{{ time = 0.0, origin = [0.0, -0.01, 4.0], target = [0.0, 0.0, 0.0], up = [0.0, 1.0, 0.0] }}]
"""

PANE = """
[[objects]]
name = "pane"
primitive = "pane"
size = [2.0, 2.0, 0.2]
material = "{material}"
[[objects.cracks]]
template = "{template}"
at = [0.0, 0.0, 0.1]
toward = [1.0, 0.0, 0.0]
scale = 0.8
{extra}
"""


def pane_scene(
    tmp_path: Path, template: str = "glass/star", extra: str = "", material: str = "glass", width: int = 8, spp: int = 1
):
    path = tmp_path / "impact.toml"
    path.write_text(HEADER.format(width=width, spp=spp) + PANE.format(template=template, extra=extra, material=material))
    return load_scene(path, Atlas(ATLAS_ROOT))


def zone(radius: float = 0.1, depth: float = 0.03, crushed: float = 0.2, seed: int = 0) -> ImpactZone:
    return ImpactZone(np.zeros(3), np.array([0.0, 0.0, 1.0]), crushed, radius, depth, seed)


# --- the crater ------------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(
    radius=st.floats(1e-3, 10.0),
    depth_share=st.floats(0.05, 1.0),
    seed=st.integers(0, 2**31),
    normal=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(lambda n: np.linalg.norm(n) > 0.1),
)
def test_the_crater_is_one_closed_outward_solid_inside_its_ellipsoid(radius, depth_share, seed, normal) -> None:
    normal = np.array(normal) / np.linalg.norm(normal)
    centre = np.array([0.3, -0.2, 1.0])
    chip = ImpactZone(centre, normal, 0.0, radius, radius * depth_share, seed)
    crater = crater_volume(chip)
    assert crater is not None
    assert signed_volume(crater.vertices, crater.faces) > 0
    solid = cutter_solid(crater)  # manifold's checks: closed, oriented
    assert solid.genus() == 0 and solid.volume() > 0
    # Its extent: the chipped radius (at most 1.3 times) across, the depth along the normal.
    offsets = crater.vertices - centre
    along = offsets @ normal
    across = np.linalg.norm(offsets - along[:, None] * normal, axis=1)
    assert np.abs(along).max() <= 1.3 * chip.crater_depth * (1 + 1e-9)
    assert across.max() <= 1.3 * radius * (1 + 1e-9)


def test_the_crater_is_seeded_and_none_without_a_radius_or_depth() -> None:
    first, again, other = crater_volume(zone(seed=3)), crater_volume(zone(seed=3)), crater_volume(zone(seed=4))
    assert np.array_equal(first.vertices, again.vertices) and not np.array_equal(first.vertices, other.vertices)
    assert crater_volume(zone(radius=0.0)) is None and crater_volume(zone(depth=0.0)) is None


def test_the_crater_stays_shallower_than_the_pane_the_crack_and_its_radius() -> None:
    pane = primitive_mesh("pane", (2.0, 2.0, 0.02))  # 0.02 thick
    top = np.array([0.0, 0.0, 0.01])
    up = np.array([0.0, 0.0, 1.0])
    thin = impact_zone(pane, top, up, 0.2, 0.1, crack_depth=1.0)
    assert thin.crater_depth == pytest.approx(CRATER_THICKNESS_SHARE * 0.02, rel=1e-6)
    assert impact_zone(pane, top, up, 0.2, 0.01, crack_depth=1.0).crater_depth == pytest.approx(CRATER_DEPTH_SHARE * 0.01)
    assert impact_zone(pane, top, up, 0.2, 0.1, crack_depth=1e-4).crater_depth == pytest.approx(1e-4)


# --- the crushed walls -----------------------------------------------------------------------------


def test_crushed_weights_fall_smoothly_from_the_impact_to_the_zones_edge() -> None:
    radii = np.linspace(0.0, 0.3, 31)
    points = np.stack([radii, np.zeros_like(radii), np.zeros_like(radii)], axis=1)
    weights = crushed_weights(points, [zone(crushed=0.2)])
    assert weights[0] == 1.0 and np.all(np.diff(weights) <= 0) and np.all(weights[radii >= 0.2] == 0.0)
    assert weights[10] == pytest.approx(0.5)  # smoothstep at half the radius
    # Two zones: the larger weight wins; none at all gives zeros.
    other = ImpactZone(np.array([0.3, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.2, 0.0, 0.0)
    both = crushed_weights(points, [zone(crushed=0.2), other])
    assert both[-1] == 1.0 and both[0] == 1.0
    assert not crushed_weights(points, []).any() and not crushed_weights(points, [zone(crushed=0.0)]).any()


def test_crushed_levels_keep_every_face_once_by_its_mean_weight() -> None:
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 0, 0], [2, 1, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [1, 3, 2], [1, 4, 3], [4, 5, 3]])
    weights = np.array([1.0, 1.0, 0.7, 0.0, 0.0, 0.0])  # face means 0.9, 0.567, 0.333, 0
    clear, low, middle, high = crushed_levels(ShadedMesh(vertices, faces, uvs=vertices[:, :2], crushed=weights), 3)
    assert [len(part.faces) for part in (clear, low, middle, high)] == [1, 1, 1, 1]
    for part, face in ((clear, 3), (low, 2), (middle, 1), (high, 0)):
        assert np.array_equal(part.vertices[part.faces[0]], vertices[faces[face]])
        assert np.array_equal(part.uvs, part.vertices[:, :2])
        assert np.array_equal(part.crushed[part.faces[0]], weights[faces[face]])
    # Without weights: all clear, and empty crushed parts (the renderer's placeholders).
    clear, *steps = crushed_levels(ShadedMesh(vertices, faces), 3)
    assert len(clear.faces) == 4 and all(len(step.faces) == 0 for step in steps)


# --- scenes -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "extra, template, expected",
    [
        ("", "glass/star", KINDS["glass"].impact),
        ("", "ice/impact", KINDS["ice"].impact),
        ("", "stone/branching", (0.0, 0.0)),  # stone opens without a blow
        ("impact = false", "glass/star", (0.0, 0.0)),
        ("impact = true", "glass/star", KINDS["glass"].impact),
        ("impact = { crater = 0.1 }", "glass/star", (KINDS["glass"].impact[0], 0.1)),
        ("impact = { crushed = 0.3, crater = 0 }", "stone/branching", (0.3, 0.0)),
    ],
)
def test_a_cracks_impact_defaults_to_its_template_materials(tmp_path: Path, extra: str, template: str, expected) -> None:
    crack = pane_scene(tmp_path, template, extra).objects[0].cracks[0]
    assert crack.impact.resolved(template.split("/")[0]) == pytest.approx(expected)


@pytest.mark.parametrize(
    "extra, message",
    [
        ('impact = "yes"', r"cracks\[0\].impact: must be a table like true, false or \{ crushed, crater \}"),
        ("impact = { size = 1 }", r"cracks\[0\].impact.size: unknown field"),
        ("impact = { crushed = -0.1 }", r"cracks\[0\].impact.crushed: must be a finite number >= 0 and <= 1, got -0.1"),
        ("impact = { crater = 0.6 }", r"cracks\[0\].impact.crater: must be a finite number >= 0 and <= 0.5, got 0.6"),
    ],
)
def test_a_bad_impact_is_named(tmp_path: Path, extra: str, message: str) -> None:
    with pytest.raises(SceneError, match=message):
        pane_scene(tmp_path, extra=extra)


def test_an_impact_carves_a_crater_and_crushes_the_walls_near_it(tmp_path: Path) -> None:
    scene = pane_scene(tmp_path)
    item = prepare(scene, Atlas(ATLAS_ROOT))[0]
    crack = item.cracks[0]
    crushed, crater = KINDS["glass"].impact
    assert crack.impact is not None
    assert crack.impact.crushed_radius == pytest.approx(crushed * 0.8) and crack.impact.crater_radius == pytest.approx(
        crater * 0.8
    )
    assert np.allclose(crack.impact.centre, [0.0, 0.0, 0.1], atol=1e-6)
    cutters = crack.cutters_at(0.0)
    assert len(cutters) == 2 and len(cutters[1].faces) == 80
    pane = frame_geometry((item,), 0.0)[0]
    weights = pane.crack.crushed
    assert weights is not None and pane.surface.crushed is None
    distance = np.linalg.norm(pane.crack.vertices - [0.0, 0.0, 0.1], axis=1)
    assert weights.max() > 0.9 and np.all(weights[distance >= crushed * 0.8] == 0.0)
    assert np.all(weights[distance < 0.5 * crushed * 0.8] > 0.5)
    # The crater is a dent below the impact point: walls deeper than the crack's own faces there.
    assert pane.crack.vertices[distance < crater * 0.8, 2].min() < 0.1 - 0.5 * crack.impact.crater_depth

    off = prepare(pane_scene(tmp_path, extra="impact = false"), Atlas(ATLAS_ROOT))[0]
    assert off.cracks[0].impact is None and len(off.cracks[0].cutters_at(0.0)) == 1
    assert frame_geometry((off,), 0.0)[0].crack.crushed is None


def test_the_impact_opens_with_the_root_and_not_before_the_crack_starts(tmp_path: Path) -> None:
    scene = pane_scene(tmp_path, extra="start_time = 1.0\nduration = 1.0\ngrowth_time = 0.5")
    crack = prepare(scene, Atlas(ATLAS_ROOT))[0].cracks[0]
    assert crack.impact_at(0.5) is None and len(crack.cutters_at(0.5)) == 0
    early, later, done = crack.impact_at(1.1), crack.impact_at(1.3), crack.impact_at(3.0)
    assert 0 < early.crater_radius < later.crater_radius < done.crater_radius == crack.impact.crater_radius
    assert early.crushed_radius < done.crushed_radius
    # A grown crater holds the earlier one: the same shape about the same centre, larger.
    small, large = crater_volume(early), crater_volume(done)
    share = early.crater_radius / done.crater_radius
    assert np.allclose(small.vertices - early.centre, share * (large.vertices - done.centre))


# --- the look -----------------------------------------------------------------------------------------


def test_crushed_walls_step_from_their_materials_roughness_to_the_kinds() -> None:
    from pipeline.scene.model import Material, Relief

    clear = Material("glass", (1.0, 1.0, 1.0), None, 1.5, relief=Relief(strength=0.3))
    frosted = Material("glass", (1.0, 1.0, 1.0), 0.2, 1.5)
    assert crushed_roughness(clear, 1.0) == KINDS["glass"].crushed_roughness and crushed_roughness(clear, 0.0) < 0.02
    assert crushed_roughness(frosted, 0.0) == 0.2 and crushed_roughness(frosted, 2.0) == KINDS["glass"].crushed_roughness
    alphas = [crushed_bsdf_dict(clear, level)["bsdf"]["alpha"] for level in range(1, CRUSHED_LEVELS + 1)]
    assert alphas == sorted(alphas) and len(set(alphas)) == CRUSHED_LEVELS
    assert crushed_bsdf_dict(clear, 1)["type"] == "normalmap" and crushed_bsdf_dict(frosted, 1)["type"] == "roughdielectric"


def test_the_renderer_gives_the_crushed_walls_their_own_crack_shapes(tmp_path: Path, variant: str) -> None:
    """Three more shapes per object (``pane_crushed1_crack`` ...) hold the crushed faces, rougher
    step by step; they count as crack in the mask, and stay placeholders while nothing is crushed
    (the shapes of the scene do not change from frame to frame). No NaN comes out of them."""
    scene = pane_scene(tmp_path, extra="start_time = 1.0\nduration = 1.0", width=24, spp=4)
    prepared = prepare(scene, Atlas(ATLAS_ROOT))
    renderer = MitsubaRenderer(scene, ("crack",), variant)
    try:
        before = renderer.render(frame_geometry(prepared, 0.0), 0.0, 1)
        assert not before.layers["crack"].any()
        objects = frame_geometry(prepared, 4.0)
        frame = renderer.render(objects, 4.0, 1)
        shapes = {shape.id(): shape for shape in renderer._mi_scene.shapes()}
        expected = crushed_levels(objects[0].crack, CRUSHED_LEVELS)
        assert shapes["pane_crack"].face_count() == len(expected[0].faces)
        counts = [shapes[f"pane_{part}"].face_count() for part in CRUSHED_PARTS]
        assert counts == [max(1, len(step.faces)) for step in expected[1:]] and sum(counts) > 3
        assert "roughdielectric" in str(shapes["pane_crushed3_crack"].bsdf()).lower()
        # The impact is in the middle of the picture, and the mask has it.
        mask = frame.layers["crack"][..., 0]
        assert mask[11:13, 11:13].min() > 0.9
        assert np.isfinite(frame.beauty).all()
    finally:
        renderer.close()


def test_no_impact_keeps_two_shapes_per_object(tmp_path: Path, variant: str) -> None:
    scene = pane_scene(tmp_path, extra="impact = false")
    assert scene.objects[0].cracks[0].impact == NO_IMPACT and Impact() != NO_IMPACT
    renderer = MitsubaRenderer(scene, (), variant)
    try:
        renderer.render(frame_geometry(prepare(scene, Atlas(ATLAS_ROOT)), 0.0), 0.0, 1)
        names = {shape.id() for shape in renderer._mi_scene.shapes()}
        assert names == {"pane_surface", "pane_crack"}
    finally:
        renderer.close()


# --- the command line -----------------------------------------------------------------------------------


def test_carve_takes_no_impact_as_a_scene_takes_impact_false(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    import trimesh

    from pipeline.cli import main as crackle

    mesh = REPO / "tests" / "data" / "cube.off"
    carve = ["carve", str(mesh), "--template", "glass/star", "--at", "0,0,1", "--toward", "1,0,0", "--scale", "0.8"]
    assert crackle([*carve, "-o", str(tmp_path / "struck.ply")]) == 0
    assert crackle([*carve, "--no-impact", "-o", str(tmp_path / "plain.ply")]) == 0
    scene = tmp_path / "cube.toml"
    scene.write_text(
        HEADER.format(width=8, spp=1)
        + f'[[objects]]\nname = "cube"\nmesh = "{mesh}"\nmaterial = "glass"\n'
        + '[[objects.cracks]]\ntemplate = "glass/star"\nat = [0.0, 0.0, 1.0]\ntoward = [1.0, 0.0, 0.0]\nscale = 0.8\n'
        + "impact = false\n"
    )
    assert (
        crackle(["carve", str(scene), "--object", "cube", "--frame", "0", "-o", str(tmp_path / "scene.ply"), "--no-cache"]) == 0
    )
    assert crackle(["carve", str(scene), "--object", "cube", "--no-impact", "-o", str(tmp_path / "x.ply"), "--no-cache"]) == 2
    assert "--no-impact: a scene's carve takes its cracks from the scene" in capsys.readouterr().err
    struck, plain, from_scene = (
        trimesh.load(tmp_path / name, process=False) for name in ("struck.ply", "plain.ply", "scene.ply")
    )
    assert len(plain.faces) == len(from_scene.faces) and plain.volume == pytest.approx(from_scene.volume, rel=1e-12)
    # The crater takes material out where the crack's root is.
    assert struck.volume < plain.volume - 1e-6
