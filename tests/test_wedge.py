"""crackle wedge: a scene once per combination of field values, one cache, a contact sheet (issue 13, part 3)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import ATLAS_ROOT, REPO

from pipeline.cli import main as crackle
from pipeline.scene.wedge import WedgeError, parse_set, with_value

TINY = REPO / "tests" / "data" / "scenes" / "tiny_ice.toml"


@pytest.mark.parametrize(
    "text,path,values",
    [
        ("objects.vase.material.ior=1.4,1.5,1.6", ("objects", "vase", "material", "ior"), (1.4, 1.5, 1.6)),
        ("objects.0.cracks.0.seed=1,2", ("objects", "0", "cracks", "0", "seed"), (1, 2)),
        (
            "objects.ice.cracks.0.template=glass/star,ice/impact",
            ("objects", "ice", "cracks", "0", "template"),
            ("glass/star", "ice/impact"),
        ),
        ("render.denoise=true,false", ("render", "denoise"), (True, False)),
        ("objects.ice.cracks.0.toward=[1, 0, 0],[0, 1, 0]", ("objects", "ice", "cracks", "0", "toward"), ([1, 0, 0], [0, 1, 0])),
    ],
)
def test_fields_and_values_parse(text: str, path: tuple, values: tuple) -> None:
    field = parse_set(text)
    assert field.path == path and field.values == values


@pytest.mark.parametrize(
    "text,message",
    [
        ("ior", "write FIELD=V1,V2"),
        ("a..b=1", "write FIELD=V1,V2"),
        ("seed=", "at least one value"),
        ("seed=1,,2", "an empty value"),
    ],
)
def test_bad_sets_are_clear_errors(text: str, message: str) -> None:
    with pytest.raises(WedgeError, match=message):
        parse_set(text)


def test_paths_resolve_names_indices_and_material_shorthands() -> None:
    document = {"objects": [{"name": "ground", "material": "stone"}, {"name": "ice", "material": "ice", "cracks": [{}]}]}
    edited = with_value(document, parse_set("objects.ice.material.ior=1.2"), 1.2)
    assert edited["objects"][1]["material"] == {"type": "ice", "ior": 1.2} and document["objects"][1]["material"] == "ice"
    assert with_value(document, parse_set("objects.1.cracks.0.seed=3"), 3)["objects"][1]["cracks"][0] == {"seed": 3}
    with pytest.raises(WedgeError, match=r"objects.vase: not in the scene \(objects has indices 0..1 or names ground, ice\)"):
        with_value(document, parse_set("objects.vase.material.ior=1"), 1)
    with pytest.raises(WedgeError, match=r"objects.ice.glow: not in the scene"):
        with_value(document, parse_set("objects.ice.glow.x=1"), 1)


def test_a_wedge_renders_every_combination_through_one_cache(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    import imageio.v3 as imageio

    out = tmp_path / "wedge"
    status = crackle(
        [
            "wedge",
            str(TINY),
            "--set",
            "objects.ice.material.ior=1.2,1.31",
            "--set",
            "objects.ice.cracks.0.seed=1,2",
            "--frames",
            "3-3",
            "--resolution",
            "32x20",
            "--out",
            str(out),
            "--atlas",
            str(ATLAS_ROOT),
            "--cache",
            str(tmp_path / "cache"),
            "--json",
        ]
    )
    summary = json.loads(capsys.readouterr().out)
    assert status == 0 and [v["settings"] for v in summary["variations"]] == [
        {"objects.ice.material.ior": 1.2, "objects.ice.cracks.0.seed": 1},
        {"objects.ice.material.ior": 1.2, "objects.ice.cracks.0.seed": 2},
        {"objects.ice.material.ior": 1.31, "objects.ice.cracks.0.seed": 1},
        {"objects.ice.material.ior": 1.31, "objects.ice.cracks.0.seed": 2},
    ]
    folders = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert folders == ["00_ior=1.2_seed=1", "01_ior=1.2_seed=2", "02_ior=1.31_seed=1", "03_ior=1.31_seed=2"]
    assert all((out / name / "tiny_ice.0003.exr").is_file() for name in folders)
    # The IOR does not touch the geometry: two crack seeds are mapped, each once, for four variations.
    assert summary["cache"]["mapping"]["misses"] == 2 and summary["cache"]["mapping"]["hits"] >= 2
    sheet = imageio.imread(out / "wedge.png")
    assert sheet.shape[1] > 2 * 32 and sheet.shape[0] > 2 * 20  # a 2 x 2 grid with labels


@pytest.mark.parametrize(
    "sets,message",
    [
        (["objects.ice.material.ior=-1,1.3"], "(wedge objects.ice.material.ior=-1)"),
        (["objects.vase.material.ior=1.4"], "objects.vase: not in the scene"),
        (["objects.ice.cracks.0.template=glass/nothing"], "glass/nothing"),
        (["objects.ice.cracks.0.scale=400"], "wedge scale=400"),
    ],
)
def test_invalid_variations_are_reported_before_anything_renders(
    tmp_path: Path, capsys: pytest.CaptureFixture, sets: list[str], message: str
) -> None:
    arguments = ["wedge", str(TINY), "--out", str(tmp_path / "wedge"), "--atlas", str(ATLAS_ROOT), "--no-cache"]
    for text in sets:
        arguments += ["--set", text]
    assert crackle(arguments) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "wedge").exists()
