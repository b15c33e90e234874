"""``crackle diff``: frames against references, every verdict and every bad input (issue 12, part 1)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from helpers.frames import frame, write

from pipeline.check.diff import DiffError, Thresholds, diff, frame_files
from pipeline.cli import main as crackle
from pipeline.render.exr import write_exr

H, W = 24, 32


@pytest.fixture
def reference(tmp_path: Path) -> Path:
    for number in range(3):
        write(tmp_path / "ref", number, frame())
    return tmp_path / "ref"


@pytest.mark.parametrize(
    "change,failing",
    [
        ({}, None),
        ({"noise": 0.003, "seed": 3}, None),  # noise of the kind two seeds give passes
        ({"brightness": 1.3}, "beauty"),
        ({"crack_shift": 6}, "crack.iou"),
        ({"depth_scale": 1.05}, "depth.share_off"),
    ],
)
def test_verdicts(tmp_path: Path, reference: Path, change: dict, failing: str | None) -> None:
    for number in range(3):
        write(tmp_path / "test", number, frame(**change) if number == 1 else frame())
    report = diff(reference, tmp_path / "test")
    assert [f.passed for f in report.frames] == [True, failing is None, True]
    if failing:
        assert any(failing in failure for failure in report.frames[1].failures), report.frames[1].failures


def test_a_frame_missing_on_either_side_is_named(tmp_path: Path, reference: Path, capsys: pytest.CaptureFixture) -> None:
    write(tmp_path / "test", 0, frame())
    write(tmp_path / "test", 1, frame())
    write(tmp_path / "test", 7, frame())
    status = crackle(["diff", str(reference), str(tmp_path / "test")])
    table = capsys.readouterr().out
    assert status == 1
    assert f"missing from {tmp_path / 'test'}" in table and f"missing from {reference}" in table
    assert "2 of 4 frame(s) differ" in table and table.index("DIFFERS") < table.index(" ok ")  # failing first


def test_json_and_pictures(tmp_path: Path, reference: Path, capsys: pytest.CaptureFixture) -> None:
    for number in range(3):
        write(tmp_path / "test", number, frame(brightness=1.3 if number == 2 else 1.0))
    status = crackle(["diff", str(reference), str(tmp_path / "test"), "--json", "-o", str(tmp_path / "pictures")])
    report = json.loads(capsys.readouterr().out)
    assert status == 1 and report["failed"] == 1 and report["frames_per_second"] > 0
    assert report["results"][2]["metrics"]["beauty"]["flip"] > report["thresholds"]["beauty_flip"]
    import imageio.v3 as imageio

    side = imageio.imread(tmp_path / "pictures" / "shot.0002.side.png")
    heat = imageio.imread(tmp_path / "pictures" / "shot.0002.error.png")
    assert side.shape == (H, 3 * W, 3) and heat.shape == (H, W, 3) and heat.max() > 0


def test_two_files_and_an_override(tmp_path: Path, reference: Path, capsys: pytest.CaptureFixture) -> None:
    brighter = write(tmp_path, 1, frame(brightness=1.3))
    assert crackle(["diff", str(reference / "shot.0001.exr"), str(brighter)]) == 1
    capsys.readouterr()
    assert (
        crackle(
            [
                "diff",
                str(reference / "shot.0001.exr"),
                str(brighter),
                "--threshold",
                "beauty.flip=0.5",
                "--threshold",
                "beauty.rel_mse=1",
            ]
        )
        == 0
    )
    assert "0 of 1 frame(s) differ" in capsys.readouterr().out


@pytest.mark.parametrize(
    "case,message",
    [
        ("unreadable", "cannot read it as an EXR frame"),
        ("size", "is 16 x 8 pixels but its reference"),
        ("no_depth", "has no depth layer"),
        ("no_crack", "has no crack layer"),
        ("no_beauty", "has no beauty layer"),
        ("file_and_folder", "compare two files or two folders"),
        ("missing", "no such file or folder"),
        ("empty", "neither folder holds an .exr frame"),
        ("threshold_name", "unknown threshold 'beauty.flop'"),
        ("threshold_value", "the value must be a number >= 0"),
        ("threshold_alpha", "and < 1, e.g. noise.alpha=0.0001"),
    ],
)
def test_bad_input_is_a_clear_error_and_exit_2(
    tmp_path: Path, reference: Path, capsys: pytest.CaptureFixture, case: str, message: str
) -> None:
    ref_file = reference / "shot.0000.exr"
    test = tmp_path / "shot.0000.exr"
    extra: list[str] = []
    if case == "unreadable":
        test.write_text("not an exr")
    elif case == "size":
        write(tmp_path, 0, frame(size=(8, 16)))
    elif case == "no_depth":
        write(tmp_path, 0, frame(layers=("albedo", "N", "crack")))
    elif case == "no_crack":
        write(tmp_path, 0, frame(layers=("albedo", "N", "depth")))
    elif case == "no_beauty":
        import OpenEXR

        OpenEXR.File(
            {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"Y": np.zeros((H, W), np.float32)}
        ).write(str(test))
    elif case == "file_and_folder":
        test = tmp_path
    elif case == "missing":
        test = tmp_path / "nothing.exr"
    elif case == "empty":
        (tmp_path / "a").mkdir()
        (tmp_path / "b").mkdir()
        ref_file, test = tmp_path / "a", tmp_path / "b"
    else:
        write(tmp_path, 0, frame())
        extra = [
            "--threshold",
            {"threshold_name": "beauty.flop=1", "threshold_alpha": "noise.alpha=1"}.get(case, "beauty.flip=-1"),
        ]
    status = crackle(["diff", str(ref_file), str(test), "-o", str(tmp_path / "pictures"), *extra])
    error = capsys.readouterr().err
    assert status == 2 and message in error, error
    assert not (tmp_path / "pictures").exists()  # nothing written


def test_frames_are_matched_by_number(tmp_path: Path) -> None:
    for name in ("a.0003.exr", "a.12.exr", "still.exr"):
        write_exr(tmp_path / name, frame(layers=()), {})
    assert set(frame_files(tmp_path)) == {3, 12, "still.exr"}


def test_thresholds_have_a_name_each() -> None:
    assert set(Thresholds.NAMES.values()) == {f.name for f in __import__("dataclasses").fields(Thresholds)}
    with pytest.raises(DiffError):
        Thresholds().with_overrides(["crack.iou=abc"])


def test_the_report_opens_in_a_headless_browser(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """The HTML report in Debian's chromium: it loads from disk, every picture decodes, failing
    frames come first. The screenshot is kept beside the report for a person to look at."""
    import shutil
    import subprocess

    chromium = shutil.which("chromium")
    assert chromium, "chromium is not installed: bash .ci/setup installs Debian's chromium package"
    reference = REPO / "scenes" / "references" / "icefield"
    test = tmp_path / "test"
    test.mkdir()
    shutil.copyfile(reference / "icefield.0011.exr", test / "icefield.0011.exr")
    shutil.copyfile(reference / "icefield.0011.exr", test / "icefield.0012.exr")  # the crack a frame younger
    shutil.copyfile(reference / "icefield.0011.exr", test / "icefield.0013.exr")  # a frame the reference lacks
    report_dir = tmp_path / "report"
    status = crackle(["diff", str(reference), str(test), "--report", str(report_dir)])
    assert status == 1 and f"report: {report_dir / 'index.html'}" in capsys.readouterr().out
    page = (report_dir / "index.html").read_text()
    assert page.index("icefield.0012.exr: DIFFERS") < page.index("icefield.0011.exr: passes")
    assert "missing from" in page and "http" not in page.replace("http-equiv", "")  # nothing from a server
    browser = [chromium, "--headless", "--no-sandbox", "--disable-gpu", f"--user-data-dir={tmp_path / 'profile'}"]
    url = (report_dir / "index.html").as_uri()
    dom = subprocess.run(browser + ["--dump-dom", url], capture_output=True, text=True, timeout=120)
    assert 'data-images-loaded="8/8"' in dom.stdout, dom.stderr[-2000:]
    shot = report_dir / "screenshot.png"
    subprocess.run(browser + [f"--screenshot={shot}", "--window-size=1280,1600", url], capture_output=True, timeout=120)
    import imageio.v3 as imageio

    picture = imageio.imread(shot)
    assert picture.shape[:2] == (1600, 1280) and picture.std() > 10  # drawn, not blank
