"""The atlas: file format, validation, round trips, names, the shipped templates."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import ATLAS_ROOT, template_of

from pipeline.atomic import write_atomically
from pipeline.crack.atlas import Atlas, build_atlas, read_recipes, read_template, template_from_document, template_to_toml
from pipeline.crack.pattern import CrackPattern
from pipeline.crack.profile import polygon_is_simple
from pipeline.crack.synthesis import synthesize
from pipeline.crack.template import MATERIALS, CrackTemplate
from pipeline.errors import AtlasError
from pipeline.geometry.sweep.sections import axis_leans


def test_the_atlas_ships_at_least_twelve_templates_over_six_materials(shipped_templates: dict[str, CrackTemplate]) -> None:
    assert len(shipped_templates) >= 12
    assert {t.material for t in shipped_templates.values()} == set(MATERIALS)


def test_glass_cracks_are_thinner_than_1e_4_of_the_pattern(shipped_templates: dict[str, CrackTemplate]) -> None:
    for template in (t for t in shipped_templates.values() if t.material == "glass"):
        size = float(np.ptp(template.pattern.positions, axis=0).max())
        # The gap across: a leaned blade is a parallelogram, as wide at every depth as its area
        # over its height (its u extent also counts the lean).
        widest = max(abs(c.signed_area()) / np.ptp(c.points[:, 1]) for p in template.profiles for c in p.curves)
        assert widest < 1e-4 * size, template.key
        assert all(c.closed and len(c.corners) == 4 for p in template.profiles for c in p.curves)


def test_ice_cracks_are_wider_and_deeper_than_glass(shipped_templates: dict[str, CrackTemplate]) -> None:
    glass, ice = shipped_templates["glass/star"], shipped_templates["ice/impact"]
    assert ice.profiles[0].curves[0].width > 10 * glass.profiles[0].curves[0].width
    assert ice.profiles[0].curves[0].depth > glass.profiles[0].curves[0].depth


def test_cycles_are_in_the_atlas(shipped_templates: dict[str, CrackTemplate]) -> None:
    assert shipped_templates["clay/network"].pattern.has_cycles
    assert shipped_templates["glass/star"].pattern.has_cycles


def same_document(committed: Any, built: Any, where: str = "") -> str | None:
    """Where two parsed templates differ beyond floating-point noise, or None."""
    if isinstance(committed, dict) and isinstance(built, dict):
        if committed.keys() != built.keys():
            return f"{where}: fields {sorted(committed)} != {sorted(built)}"
        return next((d for k in committed if (d := same_document(committed[k], built[k], f"{where}.{k}"))), None)
    if isinstance(committed, list) and isinstance(built, list):
        if len(committed) != len(built):
            return f"{where}: {len(committed)} items != {len(built)}"
        return next((d for k, (a, b) in enumerate(zip(committed, built)) if (d := same_document(a, b, f"{where}[{k}]"))), None)
    if isinstance(committed, float) and isinstance(built, float):
        return (
            None
            if abs(committed - built) <= 1e-9 * max(abs(committed), abs(built)) + 1e-15
            else f"{where}: {committed} != {built}"
        )
    return None if type(committed) is type(built) and committed == built else f"{where}: {committed!r} != {built!r}"


def test_committed_templates_match_their_recipes(tmp_path: Path) -> None:
    """Built again from the recipes, every committed template is the same, to floating-point
    noise: numpy's transcendental functions differ in the last bit between CPUs (SIMD code paths:
    this machine's AVX2 gives about 1 in 3 floats of the atlas built on the last one one unit off
    in the 16th digit), so bytes match only on the machine that built the atlas."""
    recipes = read_recipes(ATLAS_ROOT / "recipes.toml")
    paths = build_atlas(recipes, Atlas(tmp_path))
    assert len(paths) == len(recipes)
    for path in paths:
        committed = ATLAS_ROOT / path.relative_to(tmp_path)
        difference = same_document(tomllib.loads(committed.read_text()), tomllib.loads(path.read_text()))
        assert difference is None, f"{committed} is stale ({difference}): run `crackle atlas build`"


def test_building_the_atlas_twice_gives_the_same_bytes(tmp_path: Path) -> None:
    recipes = [r for r in read_recipes(ATLAS_ROOT / "recipes.toml") if r["name"] in ("star", "branching", "grain")]
    first = build_atlas(recipes, Atlas(tmp_path / "first"))
    second = build_atlas(recipes, Atlas(tmp_path / "second"))
    assert [a.read_bytes() for a in first] == [b.read_bytes() for b in second]


def test_a_stale_template_is_told_apart_from_noise() -> None:
    built = {"nodes": [{"points": [[1.0, 2.0]]}], "name": "star"}
    assert same_document(built, {"nodes": [{"points": [[1.0 + 2e-16, 2.0]]}], "name": "star"}) is None
    assert (
        same_document(built, {"nodes": [{"points": [[1.0 + 1e-6, 2.0]]}], "name": "star"})
        == ".nodes[0].points[0][0]: 1.0 != 1.000001"
    )
    assert same_document(built, {"nodes": [], "name": "star"}) == ".nodes: 1 items != 0"
    assert same_document(built, {"nodes": built["nodes"], "name": "wine"}) == ".name: 'star' != 'wine'"


@pytest.mark.parametrize("key", sorted(p.parent.name + "/" + p.stem for p in ATLAS_ROOT.glob("*/*.toml")))
def test_round_trip_save_then_load_is_equal(key: str, tmp_path: Path, shipped_templates: dict[str, CrackTemplate]) -> None:
    template = shipped_templates[key]
    path = Atlas(tmp_path).save(template)
    again = Atlas(tmp_path).load(key)
    assert again == template
    assert path.read_text() == template_to_toml(template)


def test_round_trip_of_a_synthesized_template(tmp_path: Path) -> None:
    template = synthesize(
        {
            "name": "fresh",
            "material": "ice",
            "seed": 9,
            "generator": "radial_star",
            "parameters": {"radial_count": 5, "ring_count": 2},
            "steps": [{"op": "smooth"}],
        }
    )
    atlas = Atlas(tmp_path)
    atlas.save(template)
    assert atlas.load("ice/fresh") == template
    assert [e.key for e in atlas.entries()] == ["ice/fresh"]


def test_every_shipped_profile_is_simple(shipped_templates: dict[str, CrackTemplate]) -> None:
    for template in shipped_templates.values():
        for curve in {c for p in template.profiles for c in p.curves}:
            # A curve whose every point is a corner (a glass or ice blade) is its control polygon;
            # densely sampled, a leaned blade's straight edges are runs of collinear samples.
            polygon = curve.points if len(curve.corners) == len(curve.points) else curve.polyline()
            assert polygon_is_simple(polygon, curve.closed)


@pytest.mark.parametrize("key", ["glass/star", "glass/wine", "glass/pan", "ice/impact", "ice/shatter", "stone/branching"])
def test_the_shipped_glass_and_ice_sections_lean_and_twist(shipped_templates: dict[str, CrackTemplate], key: str) -> None:
    """Issue 36: glass and ice cracks' planes lean from the surface normal and twist along the
    crack (twist hackle), upright at the impact and at junctions; other materials stay upright."""
    template = shipped_templates[key]
    leans = np.degrees(
        np.arctan([axis_leans(curve.resample(16)[None])[0] for profile in template.profiles for curve in profile.curves[:1]])
    )
    if template.material not in ("glass", "ice"):
        assert not leans.any()
        return
    assert leans[0] == 0.0  # the root
    assert np.abs(leans).max() > 8.0 and np.std(leans) > 2.0
    assert (leans > 1.0).any() and (leans < -1.0).any()


# --- validation -------------------------------------------------------------------------------


@pytest.fixture
def document(square_pattern: CrackPattern) -> dict[str, Any]:
    """A valid document of a square with a closing arc, as parsed from TOML."""
    return tomllib.loads(template_to_toml(template_of(square_pattern, name="square", material="clay")))


def _set(document: dict[str, Any], path: tuple, value: Any) -> dict[str, Any]:
    changed = copy.deepcopy(document)
    target = changed
    for key in path[:-1]:
        target = target[key]
    if value is DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return changed


DELETE = object()

VALIDATION_CASES = [
    (("format",), "crackle.pattern", "format: must be 'crackle.template'"),
    (("version",), 2, "version: version 2 is not supported"),
    (("version",), "one", "version: must be a whole number"),
    (("name",), "Big Star", "name: must be lower-case"),
    (("material",), "glas", r"material: unknown material 'glas' \(did you mean 'glass'\?\)"),
    (("description",), 5, "description: must be a string"),
    (("synthesis",), 3, "synthesis: must be a table"),
    (("colour",), "red", "colour: unknown field"),
    (("nodes",), [], "nodes: needs a list with at least one node"),
    (("nodes", 0), 7, r"nodes\[0\]: must be a table"),
    (("nodes", 0, "profile"), [], r"nodes\[0\].profile: unknown field \(did you mean 'profiles'\?\)"),
    (("nodes", 0, "profiles"), [], r"nodes\[0\].profiles: needs a list"),
    (("nodes", 3, "profiles", 0), "v", r"nodes\[3\].profiles\[0\]: must be a table"),
    (("nodes", 3, "profiles", 0, "points"), [], r"nodes\[3\].profiles\[0\].points: needs at least 2 points"),
    (("nodes", 3, "profiles", 0, "points"), [[0, 0], [1, "x"]], r"nodes\[3\].profiles\[0\].points: must be a list of \[u, v\]"),
    (
        ("nodes", 3, "profiles", 0, "points"),
        [[0, 0], [0, 0], [1, 1]],
        r"nodes\[3\].profiles\[0\].points: points\[0\] and the point after it are equal",
    ),
    (("nodes", 3, "profiles", 0, "way"), [1], r"nodes\[3\].profiles\[0\].way: must be two node indices"),
    (("nodes", 3, "profiles", 0, "closed"), "yes", r"nodes\[3\].profiles\[0\].closed: must be true or false"),
    (("nodes", 3, "profiles", 0, "corners"), "all", r"nodes\[3\].profiles\[0\].corners: must be a list"),
    (("nodes", 3, "profiles", 0, "way"), [0, 0], r"nodes\[3\].profiles: ways must pair"),
    (("arcs",), "none", "arcs: needs a list of arcs"),
    (("arcs", 0), 1, r"arcs\[0\]: must be a table"),
    (("arcs", 0, "lenght"), 1.0, r"arcs\[0\].lenght: unknown field \(did you mean 'length'\?\)"),
    (("arcs", 0, "tail"), "a", r"arcs\[0\].tail: must be a node index"),
    (("arcs", 0, "length"), -1.0, r"arcs\[0\].length: must be a number > 0"),
    (("arcs", 0, "angle"), True, r"arcs\[0\].angle: must be a finite number of radians"),
    (("arcs", 0, "closes"), "no", r"arcs\[0\].closes: must be true or false"),
    (("arcs", 3, "angle"), 0.5, r"arcs\[3\].angle: a closing arc's length and angle are measured"),
    (("arcs", 1, "head"), 9, r"arcs\[1\].head: node 9 does not exist"),
    (("arcs", 2, "closes"), True, r"arcs\[2\].length: a closing arc's length"),
]


@pytest.mark.parametrize("path,value,message", VALIDATION_CASES, ids=[m.split(":")[0] for _, _, m in VALIDATION_CASES])
def test_every_validation_problem_names_file_and_field(document: dict[str, Any], path: tuple, value: Any, message: str) -> None:
    with pytest.raises(AtlasError, match=rf"^atlas/clay/square.toml: {message}"):
        template_from_document(_set(document, path, value), "atlas/clay/square.toml")


def test_missing_head_reports_the_unreached_node(document: dict[str, Any]) -> None:
    broken = _set(document, ("arcs",), document["arcs"][:2])
    with pytest.raises(AtlasError, match=r"square.toml: nodes: 1 node\(s\) are not reached"):
        template_from_document(broken, "square.toml")


def test_all_problems_are_reported_at_once(document: dict[str, Any]) -> None:
    broken = _set(_set(document, ("version",), 3), ("material",), "wod")
    with pytest.raises(AtlasError) as caught:
        template_from_document(broken, "x.toml")
    assert len(caught.value.problems) == 2
    assert "did you mean 'wood'" in str(caught.value)


def test_the_file_must_agree_with_its_place(document: dict[str, Any]) -> None:
    with pytest.raises(AtlasError, match="the file says clay/square but its place in the atlas says clay/other"):
        template_from_document(document, "atlas/clay/other.toml", expected_key="clay/other")


def test_files_that_are_not_toml_or_unreadable(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("nodes = [ {")
    with pytest.raises(AtlasError, match=r"bad.toml: not valid TOML"):
        read_template(bad)
    with pytest.raises(AtlasError, match="missing.toml: cannot read the template: No such file or directory"):
        read_template(tmp_path / "missing.toml")
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'format = "crackle-template-1"\nname = "caf\xe9"\n')
    with pytest.raises(AtlasError, match=r"latin.toml:2: the template is not UTF-8 text"):
        read_template(latin)
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    with pytest.raises(AtlasError, match="empty.toml: format: must be"):
        read_template(empty)


@pytest.mark.parametrize(
    "key,message",
    [
        ("star", "template names look like MATERIAL/NAME"),
        ("glas/star", "unknown material 'glas' \\(did you mean 'glass'\\?\\)"),
        ("glass/stra", "not in the atlas \\(did you mean 'star'\\?\\)"),
        ("stone/starr", "not in the atlas"),
    ],
)
def test_unknown_names_get_hints(atlas: Atlas, key: str, message: str) -> None:
    with pytest.raises(AtlasError, match=message):
        atlas.load(key)


def test_an_empty_atlas_says_so(tmp_path: Path) -> None:
    with pytest.raises(AtlasError, match="is empty"):
        Atlas(tmp_path).load("glass/star")


def test_bad_names_are_not_saved(square_pattern: CrackPattern, tmp_path: Path) -> None:
    template = template_of(square_pattern, name="Bad Name")
    with pytest.raises(AtlasError, match="use lower-case letters"):
        Atlas(tmp_path).save(template)
    assert not any(tmp_path.rglob("*"))


def test_recipe_file_errors(tmp_path: Path) -> None:
    with pytest.raises(AtlasError, match="cannot read"):
        read_recipes(tmp_path / "none.toml")
    broken = tmp_path / "recipes.toml"
    broken.write_text("[[template]\n")
    with pytest.raises(AtlasError, match="not valid TOML"):
        read_recipes(broken)
    broken.write_text("x = 1\n")
    with pytest.raises(AtlasError, match="needs a list of"):
        read_recipes(broken)


def test_write_atomically_leaves_nothing_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    with pytest.raises(TypeError):
        write_atomically(target, 12345)  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []
    write_atomically(target, "ok")
    assert target.read_text() == "ok"


def test_a_template_is_parsed_once_per_content_in_a_process(tmp_path: Path) -> None:
    """Issue 34, part 2: validation, the cache key and preparation each ask for the template; the
    file is parsed once (same content, same object), and again when its bytes change."""
    import shutil

    from pipeline.crack.atlas import read_template

    path = tmp_path / "star.toml"
    shutil.copy(ATLAS_ROOT / "glass" / "star.toml", path)
    first = read_template(path)
    assert read_template(path) is first
    path.write_text(path.read_text() + "\n# touched\n")
    again = read_template(path)
    assert again is not first and again.pattern.node_count == first.pattern.node_count
