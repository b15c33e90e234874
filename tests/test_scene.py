"""Scene descriptions: the shipped scenes load; every bad scene of the corpus fails clearly."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO

from pipeline.crack.atlas import Atlas
from pipeline.errors import CrackleError
from pipeline.geometry.primitives import primitive_mesh
from pipeline.scene.loader import load_scene
from pipeline.scene.model import SceneError
from pipeline.stages.frames import frame_geometry, prepare

BAD = REPO / "tests" / "data" / "bad_scenes"

# file -> what its message must say (after the file's path).
BAD_SCENES = {
    "not_toml.toml": "not valid TOML",
    "empty.toml": "the scene is empty",
    "unknown_material.toml": "objects[0].material.type: unknown material 'glas' (did you mean 'glass'?)",
    "missing_mesh.toml": "objects[0].mesh: no mesh file at",
    "negative_spp.toml": "render.spp: must be a whole number in 1..2147483647, got -4",
    "bad_frames.toml": "render.frames: must be [first, last]",
    "misspelt_template.toml": "objects[0].cracks[0].template: template 'ice/impakt': not in the atlas (did you mean 'impact'?)",
    "anchor_off_mesh.toml": "objects[0].cracks[0].at: anchor [0.0, 0.0, 5.0] is 4 from the surface",
    "bad_version.toml": "version: must be 1",
    "unknown_field.toml": "objects[0].colour: unknown field",
    "bad_variant.toml": "render.variant: unknown variant 'cuda'",
    "no_camera.toml": "camera: needs a [camera] table",
    "camera_looks_nowhere.toml": "camera.keys[0].target: must differ from origin",
    "two_anchors.toml": "objects[0].cracks[0]: give exactly one anchor",
    "bad_aov.toml": "render.aovs: unknown AOV 'normals'",
    "ray_misses.toml": "objects[0].cracks[0].ray: the ray from [5.0, 5.0, 5.0] along [1.0, 0.0, 0.0] misses the mesh",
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
}


def test_the_corpus_is_complete() -> None:
    assert sorted(p.name for p in BAD.glob("*.toml")) == sorted(BAD_SCENES)
    assert len(BAD_SCENES) >= 45


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args], capture_output=True, text=True,
                          env={**os.environ, "CRACKLE_ATLAS": str(ATLAS_ROOT)}, check=False, timeout=600)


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


@pytest.mark.parametrize("name", ["vase.toml", "icefield.toml"])
def test_shipped_scenes_load_and_make_geometry(name: str) -> None:
    scene = load_scene(REPO / "scenes" / name, Atlas(ATLAS_ROOT))
    prepared = prepare(scene, Atlas(ATLAS_ROOT))
    last = scene.frame_time(scene.render.frames[1])
    frames = frame_geometry(prepared, last)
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


@pytest.mark.parametrize("kind,size", [("box", ()), ("pane", (2.0, 1.0, 0.1)), ("sphere", (0.5,)), ("vase", ())])
def test_primitives_are_closed_solids(kind: str, size: tuple) -> None:
    from pipeline.geometry.surface import signed_volume

    mesh = primitive_mesh(kind, size)
    assert mesh.boundary_edge_count == 0 and signed_volume(mesh.vertices, mesh.faces) > 0


def test_object_transforms(tmp_path: Path) -> None:
    text = (REPO / "scenes" / "icefield.toml").read_text().replace('translate = [0.0, 0.0, -0.15]',
                                                                   'translate = [1.0, 0.0, -0.15]\nrotate = [0.0, 0.0, 90.0]\nscale = 2.0')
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
