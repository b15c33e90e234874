"""Scene descriptions: the shipped scenes load; every bad scene of the corpus fails clearly."""

from __future__ import annotations

import functools
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO
from helpers.cli import run_crackle

from pipeline.crack.atlas import Atlas
from pipeline.errors import CrackleError
from pipeline.geometry.primitives import primitive_mesh
from pipeline.scene.loader import load_scene
from pipeline.scene.model import SceneError

BAD = REPO / "tests" / "data" / "bad_scenes"

# file -> what its message must say (after the file's path).
BAD_SCENES = {
    "not_toml.toml": "not valid TOML",
    "empty.toml": "the scene is empty",
    "unknown_material.toml": "objects[0].material.type: unknown material 'glas' (did you mean 'glass'?)",
    "missing_mesh.toml": "objects[0].mesh: no mesh file at",
    "negative_spp.toml": "render.spp: must be a whole number in 1..2147483647, got -4",
    "bad_frames.toml": "render.frames: must be [first, last]",
    "misspelt_template.toml": ("objects[0].cracks[0].template: template 'ice/impakt': not in the atlas (did you mean 'impact'?)"),
    "anchor_off_mesh.toml": "objects[0].cracks[0].at: anchor [0.0, 0.0, 5.0] is 4 from the surface",
    "bad_version.toml": "version: must be 1",
    "unknown_field.toml": "objects[0].colour: unknown field",
    "bad_variant.toml": "render.variant: unknown variant 'cuda'",
    "no_camera.toml": "camera: needs a [camera] table",
    "camera_looks_nowhere.toml": "camera.keys[0].target: must differ from origin",
    "two_anchors.toml": "objects[0].cracks[0]: give exactly one anchor",
    "guide_spp_over_spp.toml": "render.guide_spp: 32 is more than spp = 8",
    "bad_aov.toml": "render.aovs: unknown AOV 'normals'",
    "ray_misses.toml": (
        "objects[0].cracks[0].ray: the ray from [5.0, 5.0, 5.0] along [1.0, 0.0, 0.0] misses the "
        "object (it points away from the object); the object's nearest point to it is [1.0, 1.0, 1.0], 6.93 "
        "from the ray; this ray hits it: ray = [5.0, 5.0, 5.0, -0.86, -1.0, -1.0]"
    ),
    "bad_resolution.toml": "render.resolution: must be [width, height]",
    "duplicate_names.toml": "objects[1].name: 'block' is used by an earlier object",
    "bad_edit_node.toml": "objects[0].cracks[0].edits[0].node: must be a node of the template (0..195)",
    "unknown_primitive.toml": "objects[0].primitive: unknown primitive 'cube'",
    "open_mesh.toml": "the mesh is not watertight",
    # issue 8: render settings, lights, environments, materials, lenses
    "bad_sampler.toml": "render.sampler: unknown sampler 'sobol'; known: multijitter, stratified, independent",
    "bad_denoise.toml": "render.denoise: must be true or false, got 'yes'",
    "bad_denoise_quality.toml": "render.denoise_quality: unknown denoiser quality 'best'",
    "missing_hdr.toml": "environment.file: no file at",
    "envmap_not_hdr.toml": "environment.file: '../cube.off' is not an HDR image (.exr or .hdr)",
    "bad_environment_type.toml": "environment.type: unknown environment type 'skydome'",
    "envmap_field_on_constant.toml": "environment.file: unknown field",
    "bad_turbidity.toml": "environment.turbidity: must be a finite number >= 1 and <= 10, got 40",
    "unknown_light.toml": "lights[0].type: unknown light 'laser'",
    "spot_beam_wider_than_cutoff.toml": "lights[0].beam_width: must not exceed cutoff_angle (20), got 30",
    "area_light_without_size.toml": "lights[0].size: a rectangle light needs size",
    "area_light_facing_itself.toml": "lights[0].target: must differ from position",
    "zero_light_direction.toml": "lights[0].direction: must not be the zero vector",
    "tinted_stone.toml": "objects[0].material.tint: only glass and ice absorb light inside",
    "textured_glass.toml": "objects[0].material.texture: glass is clear and takes no colour texture",
    "missing_texture_file.toml": "objects[0].material.texture.file: no file at",
    "unknown_texture.toml": "objects[0].material.texture.type: unknown texture 'granite'",
    "frosted_stone.toml": "objects[0].material.frosted: only glass and ice can be frosted",
    "two_sided_glass.toml": "objects[0].material.two_sided: glass lets light through both sides already",
    "black_tint.toml": "objects[0].material.tint: every channel must be > 0",
    "aperture_and_f_number.toml": "camera.f_number: give aperture_radius or f_number, not both",
    "focus_behind_camera.toml": "camera.focus_point: lies behind the camera",
    "bad_focus_distance.toml": "camera.keys[0].focus_distance: must be a finite number > 0, got -1.0",
    "sphere_with_three_sizes.toml": "objects[1].size: a sphere takes size = [radius] (1 number(s)), got 3",
    "bad_crease_angle.toml": "objects[0].crease_angle: must be a finite number >= 0 and <= 180, got 270",
    # issue 10: bounded work, every bad input a clear error naming its field
    "huge_crack_scale.toml": "objects[0].cracks[0].scale: the crack is far larger than its object",
    "negative_crack_width.toml": "objects[0].cracks[0].width: must be a finite number > 0",
    "toward_along_normal.toml": ("objects[0].cracks[0].toward: toward [0.0, 0.0, 1.0] is zero or along the surface normal"),
    "edits_not_a_list.toml": ("objects[0].cracks[0].edits: must be a list of { node, delay, growth_scale } tables, got 5"),
    "version_true.toml": "version: must be 1 (the only scene version this crackle reads), got True",
    "not_utf8.toml": ":2: the scene is not UTF-8 text (byte 0xe9 at offset 23); save it as UTF-8",
    "deeply_nested.toml": "not valid TOML for crackle: arrays or tables nested too deeply to read",
    "camera_through_target.toml": "camera.keys: at frame 24 (t = 1 s) the interpolated camera sits on its target",
    "camera_up_flips.toml": "camera.keys: at frame 24 (t = 1 s) the interpolated up vector is zero or along the view",
    # issue 32: timing by duration, repair in a scene, file and geometry problems in one pass
    "duration_and_speed.toml": "objects[0].cracks[0].duration: give speed or duration, not both",
    "zero_duration.toml": "objects[0].cracks[0].duration: must be a finite number > 0, got 0.0",
    "repair_on_primitive.toml": "objects[0].repair: only a mesh file can be repaired",
    "ray_without_direction.toml": "objects[0].cracks[0].ray: its direction [0.0, 0.0, 0.0] is zero",
    "file_and_geometry_problems.toml": ("objects[0].cracks[0].ray: the ray from [5.0, 5.0, 5.0] along [1.0, 0.0, 0.0] misses"),
}


def test_the_corpus_is_complete() -> None:
    assert sorted(p.name for p in BAD.glob("*.toml")) == sorted(BAD_SCENES)
    assert len(BAD_SCENES) >= 45


run = functools.partial(run_crackle, timeout=600)


@pytest.mark.parametrize("name", sorted(BAD_SCENES))
def test_bad_scenes_fail_validation_with_their_message(name: str) -> None:
    result = run("validate", str(BAD / name))
    assert result.returncode == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stderr
    first = result.stderr.splitlines()[0]
    assert first.startswith(f"crackle: error: {BAD / name}")
    assert BAD_SCENES[name] in result.stderr


@pytest.mark.parametrize("name", ["negative_spp.toml", "anchor_off_mesh.toml", "misspelt_template.toml", "empty.toml"])
def test_bad_scenes_do_not_render_and_write_nothing(tmp_path: Path, name: str) -> None:
    result = run("render", str(BAD / name), "--out", str(tmp_path / "out"))
    assert result.returncode == 2 and BAD_SCENES[name] in result.stderr
    assert not (tmp_path / "out").exists()


def test_validate_reports_every_file_and_every_problem(tmp_path: Path) -> None:
    result = run("validate", str(REPO / "scenes" / "vase.toml"), str(BAD / "negative_spp.toml"), str(BAD / "bad_aov.toml"))
    assert result.returncode == 2
    assert "vase.toml: ok" in result.stdout
    assert "negative_spp.toml" in result.stderr and "bad_aov.toml" in result.stderr


def test_many_problems_at_once(tmp_path: Path) -> None:
    scene = tmp_path / "many.toml"
    scene.write_text((BAD / "negative_spp.toml").read_text().replace("version = 1", "version = 3").replace('"ice"', '"ise"'))
    with pytest.raises(SceneError) as caught:
        load_scene(scene, Atlas(ATLAS_ROOT))
    text = str(caught.value)
    assert "version" in text and "spp" in text and "did you mean 'ice'" in text
    assert len(caught.value.problems) >= 3
    assert all(line.startswith(str(scene)) for line in caught.value.problems)


SHIPPED = sorted(path.name for path in (REPO / "scenes").glob("*.toml"))
#: The pan glass's 6,670-node star takes ~30 s to map and carve: it is loaded, not carved, here.
CARVED_HERE = [name for name in SHIPPED if name != "panglass.toml"]


def test_every_figure_has_its_scene() -> None:
    figures = {
        re.search(r"Fig\. (\d+)", (REPO / "scenes" / name).read_text()).group(1)
        for name in SHIPPED
        if re.search(r"Fig\. (\d+)", (REPO / "scenes" / name).read_text())
    }
    assert {"1", "8", "11", "12", "13", "14", "15", "16", "17", "19", "20"} <= figures
    for name in SHIPPED:
        load_scene(REPO / "scenes" / name, Atlas(ATLAS_ROOT))


@pytest.mark.parametrize("name", CARVED_HERE)
def test_shipped_scenes_load_and_make_geometry(name: str) -> None:
    from pipeline.stages.cache import StageCache, default_cache_root
    from pipeline.stages.graph import SceneGraph

    scene = load_scene(REPO / "scenes" / name, Atlas(ATLAS_ROOT))
    # Through the session's stage cache, which the reference checks of test_reference.py then reuse.
    frames = SceneGraph(scene, Atlas(ATLAS_ROOT), StageCache(default_cache_root())).objects_at(scene.render.frames[1])
    assert {f.name for f in frames} == {o.name for o in scene.objects}
    cracked = [f for f in frames if len(f.crack.faces)]
    assert cracked, "the cracked object has crack walls at the last frame"
    assert scene.frame_seed(3) == scene.frame_seed(3) != scene.frame_seed(4)
    assert len(scene.digest) == 16


def test_camera_keys_interpolate(tmp_path: Path) -> None:
    scene = load_scene(REPO / "scenes" / "icefield.toml", Atlas(ATLAS_ROOT))
    first, last = scene.camera.keys[0], scene.camera.keys[-1]
    middle = scene.camera.at(0.5 * (first.time + last.time))
    np.testing.assert_allclose(middle.origin, 0.5 * (np.array(first.origin) + np.array(last.origin)))
    assert scene.camera.at(-1.0) == first and scene.camera.at(99.0) == last


@pytest.mark.parametrize(
    "kind,size",
    [
        ("box", ()),
        ("pane", (2.0, 1.0, 0.1)),
        ("sphere", (0.5,)),
        ("vase", ()),
        ("wineglass", ()),
        ("egg", ()),
        ("mushroom", ()),
        ("wineglass", (0.3, 0.8, 0.01)),
    ],
)
def test_primitives_are_closed_solids(kind: str, size: tuple) -> None:
    from pipeline.geometry.solid_check import crossing_pairs
    from pipeline.geometry.surface import signed_volume

    mesh = primitive_mesh(kind, size)
    assert mesh.boundary_edge_count == 0 and signed_volume(mesh.vertices, mesh.faces) > 0
    if kind in ("vase", "wineglass", "egg", "mushroom"):  # turned outlines: no wall may cross another
        assert len(crossing_pairs(mesh.vertices, mesh.faces).pairs) == 0


def test_object_transforms(tmp_path: Path) -> None:
    text = (
        (REPO / "scenes" / "icefield.toml")
        .read_text()
        .replace("translate = [0.0, 0.0, -0.15]", "translate = [1.0, 0.0, -0.15]\nrotate = [0.0, 0.0, 90.0]\nscale = 2.0")
    )
    path = tmp_path / "moved.toml"
    path.write_text(text)
    scene = load_scene(path, Atlas(ATLAS_ROOT))
    ice = next(o for o in scene.objects if o.name == "ice")
    matrix = ice.to_world()
    np.testing.assert_allclose(matrix[:3, :3] @ [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(matrix[:3, 3], [1.0, 0.0, -0.15])


def test_unreadable_scene(tmp_path: Path) -> None:
    with pytest.raises(CrackleError, match="cannot read the scene"):
        load_scene(tmp_path / "missing.toml")


def test_over_long_paths_are_a_clear_error(tmp_path: Path) -> None:
    result = run("validate", str(tmp_path / ("x" * 300 + ".toml")))
    assert result.returncode == 2 and "cannot read the scene: File name too long" in result.stderr
    assert "Traceback" not in result.stderr


def test_a_huge_crack_fails_fast_on_the_command_line(tmp_path: Path) -> None:
    import time

    started = time.perf_counter()
    result = run_crackle(
        "carve",
        str(REPO / "tests" / "data" / "cube.off"),
        "--template",
        "stone/branching",
        "--at",
        "0,0,1",
        "--toward",
        "1,0,0",
        "--scale",
        "1e9",
        "-o",
        str(tmp_path / "out.ply"),
    )
    assert result.returncode == 2 and "the crack is far larger than its object" in result.stderr
    assert "use a scale of at most" in result.stderr and not (tmp_path / "out.ply").exists()
    assert time.perf_counter() - started < 60  # it used to run without end (a bound, not a benchmark)


def test_a_crack_that_removes_much_of_its_object_is_reported() -> None:
    from pipeline.geometry.mesh_files import load_mesh
    from pipeline.geometry.skeleton import anchor_at
    from pipeline.stages.cracking import crack_mesh

    mesh = load_mesh(REPO / "tests" / "data" / "cube.off").mesh
    template = Atlas(ATLAS_ROOT).load("stone/branching")
    result = crack_mesh(mesh, template, anchor_at(mesh, [0.0, 0.0, 1.0]), np.array([1.0, 0.2, 0.0]), 25.0)
    assert any("the crack removes" in notice and "% of the object's volume" in notice for notice in result.notices)


def test_a_crack_that_removes_the_whole_object_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """When the Boolean leaves nothing (a cutter that swallows the object), crack_mesh says so
    instead of writing an empty mesh marked watertight (what --scale 1000 on a cube once did)."""
    from pipeline.geometry.carve import CarveError, CrackedMesh
    from pipeline.geometry.mesh_files import load_mesh
    from pipeline.geometry.skeleton import anchor_at
    from pipeline.stages import cracking

    nothing = CrackedMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=bool), 0.0)
    monkeypatch.setattr(cracking, "weld_safe_result", lambda result, solid, mesh: nothing)
    mesh = load_mesh(REPO / "tests" / "data" / "cube.off").mesh
    template = Atlas(ATLAS_ROOT).load("stone/branching")
    with pytest.raises(CarveError, match="the crack removes the whole object: lower the scale"):
        cracking.crack_mesh(mesh, template, anchor_at(mesh, [0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), 0.5)


def test_a_crack_without_timing_is_complete_in_a_still_and_one_with_timing_grows(tmp_path: Path) -> None:
    from pipeline.stages.frames import frame_geometry, prepare

    base = (BAD / "anchor_off_mesh.toml").read_text().replace("at = [0.0, 0.0, 5.0]", "at = [0.0, 0.0, 1.0]")
    base = base.replace('mesh = "../cube.off"', f'mesh = "{REPO / "tests" / "data" / "cube.off"}"')
    still = tmp_path / "still.toml"
    still.write_text(base)
    growing = tmp_path / "growing.toml"
    growing.write_text(base + "speed = 1.0\n")
    crack_faces = []
    for path in (still, growing):
        scene = load_scene(path, Atlas(ATLAS_ROOT))
        objects = frame_geometry(prepare(scene, Atlas(ATLAS_ROOT)), 0.0)
        crack_faces.append(sum(len(o.crack.faces) for o in objects))
    assert crack_faces[0] > 0  # the still shows the whole crack at frame 0
    assert crack_faces[1] == 0  # a growing crack starts at t = 0 with nothing yet


def _resting_contacts(scene) -> list[str]:
    """Clear objects whose bounding box lies flat on another object's (a glass on a table): the
    contact faces are coplanar, and through the glass the renderer sees whichever one float
    rounding picks, which differs between CPUs (the vase's reference failed on an AVX-512 machine)."""
    from pipeline.geometry.object_frame import apply_transform
    from pipeline.materials import KINDS
    from pipeline.stages.cache import StageCache
    from pipeline.stages.graph import SceneGraph

    graph = SceneGraph(scene, Atlas(ATLAS_ROOT), StageCache(None))
    boxes = []
    for index, spec in enumerate(scene.objects):
        points = apply_transform(spec.to_world(), graph.mesh(index).vertices)
        boxes.append((spec, points.min(axis=0), points.max(axis=0)))
    contacts = []
    for spec, low, high in boxes:
        if KINDS[spec.material.type].family != "dielectric":
            continue
        for other, other_low, other_high in boxes:
            for axis in range(3):
                rest = [k for k in range(3) if k != axis]
                overlaps = np.all(low[rest] < other_high[rest]) and np.all(high[rest] > other_low[rest])
                for side, other_side in ((low, other_high), (high, other_low)):
                    if other is not spec and overlaps and abs(side[axis] - other_side[axis]) < 1e-7:
                        contacts.append(f"{spec.name} lies on {other.name} (axis {axis} at {side[axis]:.6g})")
    return contacts


@pytest.mark.parametrize("name", SHIPPED)
def test_no_clear_object_lies_flat_on_another(name: str) -> None:
    scene = load_scene(REPO / "scenes" / name, Atlas(ATLAS_ROOT))
    assert _resting_contacts(scene) == [], "leave a gap of about 0.5 mm (see scenes/vase.toml's table)"


def test_the_contact_check_finds_a_glass_on_a_table() -> None:
    import dataclasses

    scene = load_scene(REPO / "scenes" / "vase.toml", Atlas(ATLAS_ROOT))
    table = scene.objects[0]
    touching = dataclasses.replace(table, translate=(0.0, 0.0, -0.05))
    assert _resting_contacts(dataclasses.replace(scene, objects=(touching, *scene.objects[1:]))) == [
        "vase lies on table (axis 2 at 0)"
    ]
