"""Colour a compositor trusts (issue 37, part 3): chromaticities in every frame, ACEScg frames by
OpenColorIO, previews through its ACES 2.0 view."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT

from pipeline.crack.atlas import Atlas
from pipeline.render.color import COLOR_SPACES, conversion_matrix, converted, displayed
from pipeline.scene.model import COLOR_SPACE_NAMES, SceneError

#: Rec.709 to ACES AP1 (both D65-adapted by Bradford as the ACES config does), as published with
#: the ACES documentation (S-2014-004); typed here to check OpenColorIO against, not used by crackle.
REC709_TO_AP1 = np.array([[0.6131, 0.3395, 0.0474], [0.0702, 0.9164, 0.0134], [0.0206, 0.1096, 0.8698]])

SCENE = """version = 1
name = "colours"
seed = 2
[render]
resolution = [24, 16]
spp = 4
aovs = ["albedo", "N", "depth", "crack"]
{space}
[camera]
fov = 40.0
keys = [{{ time = 0.0, origin = [0.0, -3.0, 1.5], target = [0.0, 0.0, 0.3], up = [0.0, 0.0, 1.0] }}]
[environment]
type = "constant"
radiance = [0.9, 0.6, 0.3]
[[objects]]
name = "ball"
primitive = "sphere"
size = [0.6]
material = {{ type = "plastic", color = [0.1, 0.7, 0.2] }}
"""


def test_the_colour_spaces_are_the_ones_scenes_name() -> None:
    assert tuple(COLOR_SPACES) == COLOR_SPACE_NAMES


def test_opencolorio_converts_rec709_to_acescg_as_published() -> None:
    assert np.allclose(conversion_matrix("acescg"), REC709_TO_AP1, atol=6e-4)
    colours = np.random.default_rng(1).random((7, 5, 3)).astype(np.float32)
    there = converted(colours, "acescg")
    assert np.allclose(there, colours @ conversion_matrix("acescg").T, atol=1e-6)
    assert np.allclose(converted(there, "rec709", "acescg"), colours, atol=1e-6)
    assert np.allclose(converted(np.ones((1, 3)), "acescg"), 1.0, atol=1e-6)  # one white point


def test_the_aces_view_rolls_highlights_off() -> None:
    grey = displayed(np.linspace(0.0, 16.0, 64)[:, None].repeat(3, axis=1))
    assert np.all(np.diff(grey[:, 0]) >= -1e-7) and grey[0, 0] == 0.0 and grey[-1, 0] < 1.0


def render(tmp_path: Path, space: str, variant: str):
    from pipeline.render.exr import read_exr
    from pipeline.scene.loader import load_scene
    from pipeline.stages.cache import StageCache
    from pipeline.stages.request import RenderRequest
    from pipeline.stages.sequence import render_sequence

    folder = tmp_path / space
    folder.mkdir()
    path = folder / "colours.toml"
    path.write_text(SCENE.format(space=f'color_space = "{space}"'))
    atlas = Atlas(ATLAS_ROOT)
    summary = render_sequence(load_scene(path, atlas), RenderRequest((0, 0), folder / "out", variant), atlas, StageCache(None))
    return summary.paths[0], *read_exr(summary.paths[0])


def test_frames_say_their_colour_space_and_acescg_frames_are_converted(tmp_path: Path, variant: str) -> None:
    plain_path, plain, plain_header = render(tmp_path, "rec709", variant)
    aces_path, aces, aces_header = render(tmp_path, "acescg", variant)
    assert plain_header["colorSpace"] == "Linear Rec.709 (sRGB)" and aces_header["colorSpace"] == "ACEScg"
    for header, space in ((plain_header, "rec709"), (aces_header, "acescg")):
        assert np.allclose(header["chromaticities"], COLOR_SPACES[space].chromaticities, atol=1e-6)
    rgb = np.stack([plain[c].astype(np.float64) for c in "RGB"], axis=-1)
    expected = rgb @ conversion_matrix("acescg").T
    got = np.stack([aces[c].astype(np.float64) for c in "RGB"], axis=-1)
    assert np.allclose(got, expected, rtol=2e-3, atol=1e-4)  # half floats
    albedo = np.stack([plain[f"albedo.{c}"] for c in "RGB"], axis=-1) @ conversion_matrix("acescg").T
    assert np.allclose(np.stack([aces[f"albedo.{c}"] for c in "RGB"], axis=-1), albedo, atol=1e-5)
    for data in ("A", "N.X", "depth.Z", "crack.Y"):
        assert np.array_equal(plain[data], aces[data])
    # A preview of either frame is the same picture: ACEScg is brought back before the view.
    from pipeline.preview import PreviewSettings, frame_color_space, layer_picture

    for view in ("srgb", "aces2"):
        settings = PreviewSettings("beauty", 0.0, view)
        pictures = [
            layer_picture(channels, settings, None, path, frame_color_space(header))
            for channels, header, path in ((plain, plain_header, plain_path), (aces, aces_header, aces_path))
        ]
        assert np.abs(pictures[0].astype(int) - pictures[1].astype(int)).max() <= 1


def test_an_unknown_colour_space_is_named(tmp_path: Path) -> None:
    from pipeline.scene.loader import load_scene

    path = tmp_path / "colours.toml"
    path.write_text(SCENE.format(space='color_space = "p3"'))
    with pytest.raises(SceneError, match=r"render.color_space: .*'p3'.*rec709, acescg"):
        load_scene(path, Atlas(ATLAS_ROOT))
