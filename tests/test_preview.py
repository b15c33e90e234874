"""crackle preview: pictures, contact sheets and movies of EXR frames (issue 13, part 2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from pipeline.cli import main as crackle
from pipeline.preview import PreviewSettings, layer_picture, srgb_encode, view_rgb

ICEFIELD = REPO / "scenes" / "references" / "icefield"  # two denoised frames with every layer
TINY = REPO / "tests" / "data" / "references" / "tiny_ice" / "tiny_ice.0003.exr"  # one raw frame


def test_the_view_transforms() -> None:
    assert view_rgb(np.full((1, 1, 3), 0.5))[0, 0, 0] == round(255 * srgb_encode(np.array(0.5)))  # 188
    assert view_rgb(np.full((1, 1, 3), 0.25), exposure=1.0)[0, 0, 0] == view_rgb(np.full((1, 1, 3), 0.5))[0, 0, 0]
    # OpenColorIO's ACES 2.0 SDR view: grey ramps up monotonically and rolls off below white.
    ramp = view_rgb(np.linspace(0, 8, 200)[None, :, None].repeat(3, axis=2), view="aces2")[0, :, 0].astype(int)
    assert np.all(np.diff(ramp) >= 0) and ramp[0] == 0 and ramp[-1] < 255
    assert view_rgb(np.full((1, 1, 3), 4.0), view="srgb")[0, 0, 0] == 255
    assert view_rgb(np.full((1, 1, 3), 4.0), view="aces2")[0, 0, 0] < 255
    assert np.array_equal(view_rgb(np.full((1, 1, 3), 0.18), view="filmic"), view_rgb(np.full((1, 1, 3), 0.18), view="aces2"))


def test_the_data_layers_are_shown_as_documented() -> None:
    channels = {
        "N.X": np.array([[0.0, 1.0]]),
        "N.Y": np.array([[0.0, 0.0]]),
        "N.Z": np.array([[0.0, 0.0]]),
        "depth.Z": np.array([[0.0, 2.0]]),
        "crack.Y": np.array([[0.0, 1.0]]),
    }
    normal = layer_picture(channels, PreviewSettings(layer="N"), None, Path("f.exr"))
    assert normal[0, 0].tolist() == [0, 0, 0] and normal[0, 1].tolist() == [255, 128, 128]
    depth = layer_picture(channels, PreviewSettings(layer="depth"), (1.0, 3.0), Path("f.exr"))
    assert depth[0, 0, 0] == 0 and 100 < depth[0, 1, 0] < 200  # halfway between near and far
    assert layer_picture(channels, PreviewSettings(layer="crack"), None, Path("f.exr"))[0, 1].tolist() == [255] * 3


@pytest.mark.parametrize(
    "args,kind,frames",
    [
        ([str(TINY), "-o", "{out}/one.png"], "picture", 1),
        ([str(ICEFIELD), "-o", "{out}/sheet.png", "--sheet", "--columns", "1"], "sheet", 2),
        ([str(ICEFIELD), "-o", "{out}/move.gif", "--layer", "depth"], "movie", 2),
        ([str(ICEFIELD), "-o", "{out}/move.mp4", "--view", "filmic", "--exposure", "1"], "movie", 2),
        ([str(ICEFIELD), "-o", "{out}/one.png", "--frames", "12-12", "--layer", "noisy"], "picture", 1),
    ],
)
def test_pictures_sheets_and_movies(
    tmp_path: Path, capsys: pytest.CaptureFixture, args: list[str], kind: str, frames: int
) -> None:
    import imageio.v3 as imageio

    status = crackle(["preview", *[a.format(out=tmp_path) for a in args], "--json"])
    captured = capsys.readouterr()
    written = json.loads(captured.out)
    assert status == 0 and written["kind"] == kind and written["frames"] == frames
    assert "read" in captured.err  # progress
    out = Path(written["output"])
    if out.suffix == ".png":
        picture = imageio.imread(out)
        assert list(picture.shape[1::-1]) == written["size"] and picture.std() > 5
        if kind == "sheet":  # one column: two frames stacked, each with its label strip
            assert picture.shape[0] > 2 * 54 and picture.shape[1] < 2 * 96
    else:
        movie = imageio.imread(out, index=None)
        assert len(movie) == frames and movie.shape[2] == 96
    assert not list(tmp_path.glob(".*"))  # no temporaries left


@pytest.mark.parametrize(
    "case,message",
    [
        ("empty", "holds no .exr frames"),
        ("many", "holds 2 frames; give --sheet"),
        ("suffix", "write a .png"),
        ("layer", "has no noisy layer"),
        ("missing", "no such file or folder"),
        ("folder", "is a folder"),
        ("frames", "no frame numbered 40..41"),
    ],
)
def test_bad_input_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture, case: str, message: str) -> None:
    source, out, extra = ICEFIELD, tmp_path / "out.png", []
    if case == "empty":
        source = tmp_path / "nothing"
        source.mkdir()
    elif case == "suffix":
        out = tmp_path / "out.jpg"
    elif case == "layer":
        source, extra = TINY, ["--layer", "noisy"]
    elif case == "missing":
        source = tmp_path / "absent"
    elif case == "folder":
        out = tmp_path
    elif case == "frames":
        extra = ["--frames", "40-41", "--sheet"]
    status = crackle(["preview", str(source), "-o", str(out), *extra])
    assert status == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out.png").exists()
