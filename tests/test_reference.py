"""Reference sets: bless, check, provenance, and the shipped scenes' own sets (issue 12, part 2)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import ATLAS_ROOT, REPO

from pipeline.cli import main as crackle
from pipeline.crack.atlas import Atlas

pytestmark = pytest.mark.render

TINY = REPO / "tests" / "data" / "scenes" / "tiny_ice.toml"


SETS = sorted(path.parent.name for path in (REPO / "scenes" / "references").glob("*/provenance.json"))
#: The pan glass's 6,670-node star takes ~30 s to map and carve: its picture is checked by eye in the
#: gallery, not by a reference set in every CI run.
WITHOUT_A_SET = {"panglass"}


def test_every_shipped_scene_has_a_reference_set() -> None:
    scenes = {path.stem for path in (REPO / "scenes").glob("*.toml")}
    assert set(SETS) == scenes - WITHOUT_A_SET


@pytest.mark.parametrize("scene", SETS)
def test_the_shipped_scenes_match_their_references(scene: str, capsys: pytest.CaptureFixture) -> None:
    # Through the session's stage cache: the geometry test of test_scene.py has made it already.
    status = crackle(["reference", "check", str(REPO / "scenes" / f"{scene}.toml"), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert status == 0, report
    assert report["frames"] >= 1 and report["failed"] == 0


def test_the_pytest_helper_passes_a_match_and_explains_a_difference(tmp_path: Path) -> None:
    from pipeline.check.reference import ReferenceSetError, assert_matches_reference

    atlas = Atlas(ATLAS_ROOT)
    tiny_set = REPO / "tests" / "data" / "references" / "tiny_ice"
    report = assert_matches_reference(TINY, tiny_set, report_to=tmp_path / "ok", atlas=atlas)
    assert report.passed
    brighter = tmp_path / "brighter"  # the tiny ice field with its light 10 % brighter, against its set
    brighter.mkdir()
    (brighter / "tiny_ice.toml").write_text(TINY.read_text().replace("irradiance = 2.5", "irradiance = 2.75"))
    with pytest.raises(
        AssertionError,
        match=r"(?s)tiny_ice differs from its reference.*beyond noise.*report: .*index.html"
        r".*crackle reference bless",
    ):
        assert_matches_reference(brighter / "tiny_ice.toml", tiny_set, tmp_path / "why", atlas=atlas)
    assert (tmp_path / "why" / "tiny_ice.0003.side.png").exists() and (tmp_path / "why" / "index.html").exists()
    with pytest.raises(ReferenceSetError, match="make one with: crackle reference bless"):
        assert_matches_reference(TINY, tmp_path / "none", atlas=atlas)


def tiny_copy(folder: Path, crack_seed: int | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "tiny_ice.toml"
    text = TINY.read_text()
    if crack_seed is not None:
        text = text.replace("start_time = 0.1", f"start_time = 0.1\nseed = {crack_seed}")
    path.write_text(text)
    return path


def test_bless_then_check_and_another_crack_fails(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    scene = tiny_copy(tmp_path / "scene")
    atlas = ["--atlas", str(ATLAS_ROOT)]
    assert crackle(["reference", "bless", str(scene), "--frames", "2-3", "--resolution", "40x24", "--spp", "16", *atlas]) == 0
    folder = tmp_path / "scene" / "references" / "tiny_ice"
    provenance = json.loads((folder / "provenance.json").read_text())
    assert provenance["settings"] == {
        "frames": [2, 3],
        "resolution": [40, 24],
        "spp": 16,
        "denoise": False,
        "variant": provenance["recorded"]["variant"],
        "seed": 5,
    }
    assert provenance["recorded"]["spp"] == 16 and provenance["software"]["mitsuba"] == "3.9.1"
    assert sorted(p.name for p in folder.glob("*.exr")) == ["tiny_ice.0002.exr", "tiny_ice.0003.exr"]
    from pipeline.render.exr import read_exr

    assert read_exr(folder / "tiny_ice.0003.exr")[1]["renderKey"] == provenance["render_keys"]["3"]
    capsys.readouterr()
    assert crackle(["reference", "check", str(scene), *atlas]) == 0
    assert "0 of 2 frame(s) differ" in capsys.readouterr().out
    # The same file with another crack (re-synthesized with a seed); the subtle changes, and
    # other seeds, are in test_noise.py.
    changed = tiny_copy(tmp_path / "scene", crack_seed=3)
    status = crackle(["reference", "check", str(changed), *atlas, "-o", str(tmp_path / "pictures")])
    captured = capsys.readouterr()
    # Frame 2's crack has only begun (a few of the 40 x 24 pixels, IoU 0.67 with the old one): within noise there.
    assert status == 1 and "tiny_ice.0003.exr  DIFFERS" in captured.out and "beyond noise" in captured.out
    assert f"bless it again: crackle reference bless {changed}" in captured.err
    assert (tmp_path / "pictures" / "tiny_ice.0003.side.png").exists()


@pytest.mark.parametrize(
    "case,message",
    [
        ("missing", "no reference set for tiny_ice (no provenance.json); make one with: crackle reference bless"),
        ("unreadable", "unreadable reference provenance"),
        ("file", "exists and is not a folder"),
        ("frames", "--frames 2-3: the set in"),
    ],
)
def test_reference_problems_are_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture, case: str, message: str) -> None:
    scene = tiny_copy(tmp_path / "scene")
    folder = tmp_path / "set"
    command = "check"
    if case == "unreadable":
        folder.mkdir()
        (folder / "provenance.json").write_text("{ not json")
    elif case == "file":
        folder.write_text("a file")
        command = "bless"
    extra = []
    if case == "frames":  # the tiny set holds frame 3 only
        folder, extra = REPO / "tests" / "data" / "references" / "tiny_ice", ["--frames", "2-3"]
    status = crackle(["reference", command, str(scene), "--reference", str(folder), "--atlas", str(ATLAS_ROOT), *extra])
    assert status == 2 and message in capsys.readouterr().err
