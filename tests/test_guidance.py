"""Scenes a person can write without guessing (issue 32): hints in world space, timing by duration
and its report, repair in a scene, one validation pass with one wording on every command, exact
sample counts, linked wedges, diffs in words, progress, documented fields, and the rendered mesh
exported."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO
from helpers.frames import frame, write

from pipeline.cli import Progress
from pipeline.cli import main as crackle
from pipeline.crack.atlas import Atlas
from pipeline.geometry.placement import shown, typed_decimals
from pipeline.scene import loader
from pipeline.scene.model import SceneError
from pipeline.stages.cache import StageCache
from pipeline.stages.graph import SceneGraph, checked_scene, schedule_report
from pipeline.stages.request import RenderRequest

DATA = REPO / "tests" / "data"

#: A fatigue crack (49 nodes: quick to map) on a box turned, scaled and moved, so that world space
#: and object space differ in every coordinate.
SCENE = """version = 1
name = "guide"
[render]
resolution = [24, 16]
spp = 2
frames = [0, 11]
fps = 6
[camera]
keys = [{{ time = 0.0, origin = [0.0, -6.0, 3.0], target = [1.0, 0.5, 0.2] }}]
{environment}
[[objects]]
name = "block"
primitive = "box"
size = [1.0, 0.6, 0.4]
translate = [1.0, 0.5, 0.2]
rotate = [0.0, 0.0, 30.0]
scale = 1.5
material = "stone"
{repair}
[[objects.cracks]]
template = "metal/fatigue"
{anchor}
toward = {toward}
{timing}
{extra}"""
#: The top face of the block is at z = 0.2 + 1.5 * 0.2 = 0.5.
TOP = [1.0, 0.5, 0.5]


def scene_file(
    tmp_path: Path,
    name: str = "guide.toml",
    anchor: str = "at = [1.0, 0.5, 0.5]",
    toward: str = "[1.0, 0.0, 0.0]",
    timing: str = "",
    environment: str = "",
    extra: str = "",
    repair: str = "",
) -> Path:
    path = tmp_path / name
    path.write_text(
        SCENE.format(anchor=anchor, toward=toward, timing=timing, environment=environment, extra=extra, repair=repair)
    )
    return path


def problems_of(path: Path) -> list[str]:
    with pytest.raises(SceneError) as caught:
        checked_scene(path, Atlas(ATLAS_ROOT), StageCache(None), geometry=True)
    return list(caught.value.problems)


def hint(text: str, field: str) -> str:
    found = re.search(rf"{field} = (\[[^\]]*\])", text)
    assert found, text
    return found.group(1)


# --- 1. placing a crack ------------------------------------------------------------------------------


@pytest.mark.parametrize("values,decimals", [([0.0, -4.0, 2.5], 1), ([1, 2, 3], 0), ([1e-3], 3), ([0.125, 2.0], 3), ([1 / 3], 6)])
def test_typed_decimals(values: list[float], decimals: int) -> None:
    assert typed_decimals(values) == decimals


def test_shown_writes_toml_floats() -> None:
    assert shown([0.0, -4.0, 2.54321, -0.0001], 2) == "[0.0, -4.0, 2.54, 0.0]"


@pytest.mark.parametrize(
    "ray",
    [
        "[1.0, -6.0, 3.0, 0.0, 1.0, 0.0]",  # passes over the block
        "[1.0, -6.0, 0.5, 0.0, -1.0, 0.0]",  # points away from it
        "[5.0, 5.0, 5.0, 1.0, 0.0, 0.0]",
    ],
)  # far off to the side
def test_a_missed_ray_names_its_line_and_a_ray_that_hits(tmp_path: Path, ray: str) -> None:
    path = scene_file(tmp_path, anchor=f"ray = {ray}")
    [problem] = problems_of(path)
    line = next(k for k, text in enumerate(path.read_text().splitlines(), start=1) if text.startswith("ray ="))
    assert problem.startswith(f"{path}:{line}: objects[0].cracks[0].ray: the ray from ")
    origin = ", ".join(f"{float(v):.1f}" for v in json.loads(ray)[:3])
    assert f"[{origin}]" in problem, problem  # world space, as typed
    assert "nearest point" in problem
    suggested = hint(problem, "ray")
    assert json.loads(suggested)[:3] == json.loads(ray)[:3]  # from the same origin
    fixed = scene_file(tmp_path, "fixed.toml", anchor=f"ray = {suggested}")
    checked_scene(fixed, Atlas(ATLAS_ROOT), StageCache(None), geometry=True)  # the pasted hint works


def test_an_anchor_off_the_surface_gives_the_nearest_surface_point(tmp_path: Path) -> None:
    path = scene_file(tmp_path, anchor="at = [1.0, 0.5, 0.9]")
    [problem] = problems_of(path)
    assert "objects[0].cracks[0].at: anchor [1.0, 0.5, 0.9] is 0.4 from the surface" in problem, problem
    fixed = scene_file(tmp_path, "fixed.toml", anchor=f"at = {hint(problem, 'at')}")
    checked_scene(fixed, Atlas(ATLAS_ROOT), StageCache(None), geometry=True)


def test_toward_along_the_normal_is_told_in_world_space_with_a_direction_that_works(tmp_path: Path) -> None:
    path = scene_file(tmp_path, toward="[0.0, 0.0, 2.0]")
    [problem] = problems_of(path)
    assert "toward [0.0, 0.0, 2.0] is zero or along the surface normal at the anchor ([0.0, 0.0, 1.0], world space)" in problem, (
        problem
    )
    fixed = scene_file(tmp_path, "fixed.toml", toward=hint(problem, "toward"))
    checked_scene(fixed, Atlas(ATLAS_ROOT), StageCache(None), geometry=True)


# --- 1. timing: duration and the report ------------------------------------------------------------------


def windows(path: Path) -> list:
    scene = loader.load_scene(path, Atlas(ATLAS_ROOT))
    return SceneGraph(scene, Atlas(ATLAS_ROOT), StageCache(None)).schedule()


@pytest.mark.parametrize("start,duration", [(0.0, 1.0), (0.5, 1.25), (-0.2, 0.4)])
def test_duration_is_when_the_farthest_node_is_reached(tmp_path: Path, start: float, duration: float) -> None:
    path = scene_file(tmp_path, timing=f"start_time = {start}\nduration = {duration}\ngrowth_time = 0.2")
    scene = loader.load_scene(path, Atlas(ATLAS_ROOT))
    graph = SceneGraph(scene, Atlas(ATLAS_ROOT), StageCache(None))
    timing = graph.mapping(0, 0).timing
    assert float(timing.start.max()) == pytest.approx(start + duration, rel=1e-12)
    [window] = graph.schedule()
    assert (window.start, window.end) == pytest.approx((start, start + duration + 0.2))


def test_default_duration_is_one_second(tmp_path: Path) -> None:
    [window] = windows(scene_file(tmp_path, timing="start_time = 0.5"))
    assert window.end == pytest.approx(0.5 + 1.0 + 0.25)


def test_duration_and_speed_together_are_refused(tmp_path: Path) -> None:
    problems = problems_of(scene_file(tmp_path, timing="speed = 1.0\nduration = 2.0"))
    assert any("objects[0].cracks[0].duration: give speed or duration, not both" in p for p in problems), problems


@pytest.mark.parametrize(
    "timing,said,warned",
    [
        ("", "complete at every frame", None),
        ("start_time = 0.5\nduration = 1.0", "starts at 0.500 s (frame 3), complete at 1.750 s (frame 11)", None),
        ("start_time = 0.5\nduration = 2.0", "complete at 2.750 s (frame 17)", "is not complete by the last frame (11, 1.833 s)"),
        ("start_time = -3.0", "complete at -1.750 s", "before the first frame"),
        ("duration = 0.5", "starts at 0.000 s (frame 0), complete at 0.750 s (frame 5)", None),
    ],
)
def test_validate_reports_each_cracks_timing(
    tmp_path: Path, capsys: pytest.CaptureFixture, timing: str, said: str, warned: str | None
) -> None:
    path = scene_file(tmp_path, timing=timing)
    assert crackle(["validate", str(path), "--no-cache"]) == 0
    out, err = capsys.readouterr()
    assert "objects[0].cracks[0] (block, metal/fatigue): " in out and said in out, out
    assert (warned in err) if warned else ("warning" not in err), err


def test_schedule_report_frames() -> None:
    from pipeline.stages.graph import CrackWindow

    lines, warnings = schedule_report([CrackWindow("objects[0].cracks[0]", "a, b", True, 0.1, 0.9)], (0, 23), 24.0)
    assert lines == ["objects[0].cracks[0] (a, b): starts at 0.100 s (frame 3), complete at 0.900 s (frame 22)"]
    assert warnings == []


# --- 1. repair in a scene ---------------------------------------------------------------------------------

OPEN = """version = 1
[camera]
keys = [{{ time = 0.0, origin = [0.0, -3.0, 2.0], target = [0.0, 0.0, 0.0] }}]
[[objects]]
name = "elephant"
mesh = "{mesh}"
{repair}
"""


def test_an_open_mesh_goes_into_a_scene_with_repair(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    mesh = DATA / "elephant-with-holes.off"
    refused = tmp_path / "open.toml"
    refused.write_text(OPEN.format(mesh=mesh, repair=""))
    [problem] = problems_of(refused)
    assert "objects[0].mesh:" in problem and "set repair = true on the object" in problem and "--repair" not in problem
    repaired = tmp_path / "repaired.toml"
    repaired.write_text(OPEN.format(mesh=mesh, repair="repair = true"))
    scene = checked_scene(repaired, Atlas(ATLAS_ROOT), StageCache(None), geometry=True)
    graph = SceneGraph(scene, Atlas(ATLAS_ROOT), StageCache(None))
    assert graph.mesh(0).boundary_edge_count == 0
    # The repaired mesh is its own cache entry: the flag is in the mesh key.
    plain = SceneGraph(loader.load_scene(refused, Atlas(ATLAS_ROOT)), Atlas(ATLAS_ROOT), StageCache(None))
    assert plain.mesh_key(0) != graph.mesh_key(0)


def test_repair_on_a_primitive_is_refused(tmp_path: Path) -> None:
    problems = problems_of(scene_file(tmp_path, repair="repair = true"))
    assert any("objects[0].repair: only a mesh file can be repaired" in p for p in problems), problems


# --- 2. one validation, every problem, the same words on every command ------------------------------------

MANY = """version = 1
name = "many"
[render]
resolution = [16, 12]
spp = 2
[camera]
keys = [{{ time = 0.0, origin = [0.0, -3.0, 2.0], target = [0.0, 0.0, 0.0] }}]
[environment]
type = "envmap"
file = "missing.exr"
[[objects]]
name = "cube"
mesh = "{cube}"
[[objects.cracks]]
template = "metal/fatigue"
ray = [5.0, 5.0, 5.0, 1.0, 0.0, 0.0]
toward = [1.0, 0.0, 0.0]
[[objects]]
name = "open"
mesh = "{open}"
translate = [2.0, 0.0, 0.0]
"""


def many_problems(tmp_path: Path) -> Path:
    path = tmp_path / "many.toml"
    path.write_text(MANY.format(cube=DATA / "cube.off", open=DATA / "elephant-with-holes.off"))
    return path


def test_validate_reports_file_and_geometry_problems_in_one_pass(tmp_path: Path) -> None:
    path = many_problems(tmp_path)
    problems = problems_of(path)
    fields = [p.split(": ")[1] for p in problems]
    assert fields == ["environment.file", "objects[0].cracks[0].ray", "objects[1].mesh"], problems
    lines = [int(p.split(": ")[0].rsplit(":", 1)[1]) for p in problems]
    assert lines == sorted(lines) == [10, 16, 20]


@pytest.mark.parametrize(
    "command",
    [
        ["validate"],
        ["render", "--out", "{tmp}/out"],
        ["wedge", "--set", "render.spp=1,2", "--out", "{tmp}/wedge"],
        ["reference", "bless", "--reference", "{tmp}/ref"],
        ["reference", "check", "--reference", "{tmp}/ref"],
        ["carve", "--object", "cube", "-o", "{tmp}/cube.ply"],
    ],
)
def test_every_command_reports_the_same_problems_in_the_same_words(
    tmp_path: Path, capsys: pytest.CaptureFixture, command: list[str]
) -> None:
    path = many_problems(tmp_path)
    assert crackle(["validate", str(path), "--no-cache"]) == 2
    expected = capsys.readouterr().err
    arguments = [part.format(tmp=tmp_path) for part in command]
    status = crackle(
        arguments[:2] + [str(path)] + arguments[2:] if command[0] == "reference" else arguments[:1] + [str(path)] + arguments[1:]
    )
    assert status == 2
    assert capsys.readouterr().err == expected
    assert not any((tmp_path / name).exists() for name in ("out", "wedge", "ref", "cube.ply"))


@pytest.mark.parametrize(
    "content,said",
    [
        (b"OFF\n2000000000 1000000000 0\n0 0 0\n", "its header claims 2,000,000,000 vertices"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 3000000000\nproperty float x\nproperty float y\nproperty float z\n"
            b"end_header\n0 0 0\n",
            "its header claims 3,000,000,000 of element 'vertex'",
        ),
        (bytes(range(256)) * 12, "cannot read the mesh as OFF"),  # garbage, not UTF-8
    ],
)
def test_bad_mesh_files_are_clear_errors_on_every_command(
    tmp_path: Path, capsys: pytest.CaptureFixture, content: bytes, said: str
) -> None:
    mesh = tmp_path / ("bad.ply" if content.startswith(b"ply") else "bad.off")
    mesh.write_bytes(content)
    path = tmp_path / "bad.toml"
    path.write_text(OPEN.format(mesh=mesh.name, repair=""))
    for command in (["validate", str(path), "--no-cache"], ["render", str(path), "--out", str(tmp_path / "out")]):
        assert crackle(command) == 2
        err = capsys.readouterr().err
        assert f"{path}:6: objects[0].mesh: {mesh}: {said}" in err, err
        assert "No module named" not in err and "Traceback" not in err


def test_a_mesh_name_longer_than_the_file_system_allows(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "long.toml"
    path.write_text(OPEN.format(mesh="m" * 300 + ".off", repair=""))
    for command in (["validate", str(path), "--no-cache"], ["render", str(path), "--out", str(tmp_path / "out")]):
        assert crackle(command) == 2
        err = capsys.readouterr().err
        assert f"{path}:6: objects[0].mesh:" in err and "too long" in err, err


# --- 3. exact sample counts ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "spp,kind,passes",
    [
        (32, "multijitter", (30, 2)),
        (35, "multijitter", (35,)),
        (71, "multijitter", (64, 6, 1)),
        (17, "stratified", (16, 1)),
        (7, "independent", (7,)),
    ],
)
def test_sample_passes_add_up_to_the_count(spp: int, kind: str, passes: tuple[int, ...]) -> None:
    from pipeline.render.mitsuba_backend import mi, sample_passes

    mi.set_variant("scalar_rgb")
    level = mi.log_level()
    mi.set_log_level(mi.LogLevel.Error)
    try:
        found = sample_passes(spp, lambda n: int(mi.load_dict({"type": kind, "sample_count": n}).sample_count()))
    finally:
        mi.set_log_level(level)
    assert found == passes and sum(found) == spp


def test_the_spp_given_is_the_spp_used(tmp_path: Path) -> None:
    from pipeline.render.exr import read_exr
    from pipeline.stages.sequence import render_sequence

    scene = loader.load_scene(DATA / "scenes" / "tiny_ice.toml", Atlas(ATLAS_ROOT))
    means = {}
    for spp in (32, 36):
        summary = render_sequence(
            scene, RenderRequest((0, 0), tmp_path / str(spp), "scalar_rgb", (24, 16), spp), Atlas(ATLAS_ROOT)
        )
        channels, header = read_exr(summary.paths[0])
        assert int(header["spp"]) == spp
        means[spp] = float(np.mean([channels[c].mean() for c in "RGB"]))
        assert header["sampling"] == ("multijitter 30 + 2 (32 spp)" if spp == 32 else "multijitter 36")
    # Two passes mixed by their counts are one unbiased render: the means agree within the noise.
    assert means[32] == pytest.approx(means[36], rel=0.03)


# --- 3. wedges: linked fields, TOML labels, a rerun that skipped -----------------------------------------------


def test_linked_fields_take_each_value_together() -> None:
    from pipeline.scene.wedge import parse_set, with_value

    linked = parse_set("objects.bear.material.ior,objects.bear.crack_material.ior=1.33,1.5", "--link")
    assert linked.paths == (("objects", "bear", "material", "ior"), ("objects", "bear", "crack_material", "ior"))
    document = {"objects": [{"name": "bear", "material": "glass", "crack_material": {"type": "glass"}}]}
    edited = with_value(document, linked, 1.33)["objects"][0]
    assert edited["material"] == {"type": "glass", "ior": 1.33} and edited["crack_material"]["ior"] == 1.33


def test_labels_print_toml_and_fit_a_contact_sheet() -> None:
    from pipeline.scene.wedge import Variation

    variation = Variation(
        0,
        (
            (("objects.bear.material.ior", "objects.bear.crack_material.ior"), 1.5),
            (("render.denoise",), True),
            (("objects.bear.cracks.0.template",), "glass/star"),
        ),
        None,
    )
    assert variation.label == 'material.ior+crack_material.ior=1.5 denoise=true template="glass/star"'
    assert variation.short_label == 'ior=1.5 denoise=true template="glass/star"'
    assert variation.folder_name == "00_material.ior+crack_material.ior=1.5_denoise=true_template=_glass_star_"


@pytest.mark.parametrize(
    "text,message",
    [
        ("objects.a.material.ior=1.3", "link two or more fields"),
        ("objects.a.material.ior,objects.a.material.ior=1.3", "a field is named twice"),
        ("objects.a.material.ior,=1.3", "write FIELD,FIELD=V1,V2"),
    ],
)
def test_bad_links_are_clear_errors(text: str, message: str) -> None:
    from pipeline.scene.wedge import WedgeError, parse_set

    with pytest.raises(WedgeError, match=message):
        parse_set(text, "--link")


def test_a_linked_wedge_labels_in_toml_and_says_when_it_skipped_everything(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    scene = DATA / "scenes" / "tiny_ice.toml"
    arguments = [
        "wedge",
        str(scene),
        "--link",
        "objects.ice.material.ior,objects.ice.crack_material.ior=1.2,1.31",
        "--set",
        "render.denoise=false",
        "--frames",
        "3-3",
        "--resolution",
        "16x12",
        "--spp",
        "1",
        "--out",
        str(tmp_path / "wedge"),
        "--atlas",
        str(ATLAS_ROOT),
        "--cache",
        str(tmp_path / "cache"),
        "-q",
    ]
    assert crackle(arguments) == 0
    first = capsys.readouterr().out
    folders = sorted(p.name for p in (tmp_path / "wedge").iterdir() if p.is_dir())
    assert folders == [
        "00_denoise=false_material.ior+crack_material.ior=1.2",
        "01_denoise=false_material.ior+crack_material.ior=1.31",
    ]
    assert "2 frame(s) rendered, 0 up to date" in first
    assert crackle(arguments) == 0
    assert "every one of the 2 frame(s) was up to date and skipped" in capsys.readouterr().out


# --- 3. diff in words --------------------------------------------------------------------------------------------


def test_diff_says_what_changed_in_words_crack_first(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:

    write(tmp_path / "ref", 0, frame())
    write(tmp_path / "bright", 0, frame(brightness=1.01))
    write(tmp_path / "moved", 0, {**frame(crack_shift=6, depth_scale=1.05)})
    assert crackle(["diff", str(tmp_path / "ref"), str(tmp_path / "bright"), "--json"]) in (0, 1)
    [result] = json.loads(capsys.readouterr().out)["results"]
    assert result["summary"][0] == "about 1.0 % brighter over the whole frame"
    assert crackle(["diff", str(tmp_path / "ref"), str(tmp_path / "moved")]) == 1
    table = capsys.readouterr().out
    assert "the crack mask moved: IoU 0.64, its centre by 5.0 pixels" in table, table
    assert (
        table.index("the crack mask moved")
        < table.index("depth differs")
        < table.index("crack.iou")
        < table.index("depth.share_off")
    )


# --- 3. progress, output paths, documented fields -------------------------------------------------------------------


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_is_a_bar_on_a_terminal_a_line_per_step_in_a_log_and_nothing_when_quiet() -> None:
    log, terminal, silent = io.StringIO(), Terminal(), io.StringIO()
    for stream, quiet in ((log, False), (terminal, False), (silent, True)):
        progress = Progress(quiet, stream)
        for done in range(1, 21):
            progress(done, 20, f"frame {done}")
    assert log.getvalue().splitlines() == [f"{k}/20 frame {k}" for k in range(1, 21)]
    assert silent.getvalue() == ""
    drawn = terminal.getvalue()
    assert "\r" in drawn and drawn.count("\n") <= 1 and "20/20" in drawn  # redrawn in place (tqdm), one line in all


def test_render_summary_gives_the_absolute_folder_and_says_when_nothing_was_rendered(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    arguments = [
        "render",
        str(DATA / "scenes" / "tiny_ice.toml"),
        "--frames",
        "0-0",
        "--resolution",
        "8x6",
        "--spp",
        "1",
        "--atlas",
        str(ATLAS_ROOT),
        "-q",
    ]
    assert crackle(arguments) == 0
    assert f"to {tmp_path / 'renders' / 'tiny_ice'}/" in capsys.readouterr().out
    assert crackle(arguments) == 0
    assert "nothing to render: all 1 frame(s) in" in capsys.readouterr().out


def documented_fields() -> dict[str, set[str]]:
    """Per section of scenes/README.md (by its heading), every word inside backticks."""
    text = (REPO / "scenes" / "README.md").read_text()
    sections: dict[str, set[str]] = {}
    for block in re.split(r"^### ", text, flags=re.M)[1:]:
        heading, _, body = block.partition("\n")
        sections[heading.strip()] = {word for span in re.findall(r"`([^`]*)`", body) for word in re.findall(r"\w+", span)}
    return sections


FIELD_SECTIONS = [
    ("Top level", loader.TOP_KEYS),
    ("`[render]`", loader.RENDER_KEYS),
    ("`[camera]`", loader.CAMERA_KEYS),
    ("`[camera]`", loader.CAMERA_KEY_KEYS),
    ("`[environment]`", tuple(k for keys in loader.ENVIRONMENT_KEYS.values() for k in keys)),
    ("`[[lights]]`", tuple(k for keys in loader.LIGHT_KEYS.values() for k in keys)),
    ("`[[objects]]`", loader.OBJECT_KEYS),
    ("`[[objects]]`", loader.PIECES_KEYS),
    ("`[[objects]]`", loader.BREAK_KEYS),
    ("`[[objects]]`", loader.SELECTOR_KEYS),
    ("`[[objects]]`", loader.IMPULSE_KEYS),
    ("`[[objects]]`", loader.WITHIN_KEYS),
    ("Materials", loader.MATERIAL_KEYS),
    ("Materials", loader.TEXTURE_KEYS),
    ("`[[objects.cracks]]`", loader.CRACK_KEYS),
    ("`[[objects.cracks]]`", loader.EDIT_KEYS),
]


@pytest.mark.parametrize("section,keys", FIELD_SECTIONS, ids=[f"{s}-{k[0]}" for s, k in FIELD_SECTIONS])
def test_every_field_the_loader_accepts_is_documented(section: str, keys: tuple[str, ...]) -> None:
    documented = documented_fields()[section]
    assert [key for key in keys if key not in documented] == []


def test_every_field_a_shipped_scene_uses_is_one_the_loader_accepts() -> None:
    import tomllib

    accepted = {k for _, keys in FIELD_SECTIONS for k in keys} | {"type", "radiance"}
    for path in (REPO / "scenes").glob("*.toml"):

        def keys_of(value) -> set[str]:
            if isinstance(value, dict):
                return set(value) | {k for item in value.values() for k in keys_of(item)}
            if isinstance(value, list):
                return {k for item in value for k in keys_of(item)}
            return set()

        assert keys_of(tomllib.loads(path.read_text())) - accepted == set(), path


# --- 4. the rendered mesh, exported ----------------------------------------------------------------------------------


def test_carve_scene_frame_writes_the_mesh_the_renderer_received(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import trimesh

    from pipeline.stages.sequence import render_sequence

    monkeypatch.setenv("CRACKLE_TEST_RECORD", str(tmp_path / "record"))
    path = scene_file(tmp_path, timing="start_time = 0.2\nduration = 1.0")
    scene = loader.load_scene(path, Atlas(ATLAS_ROOT))
    cache = StageCache(tmp_path / "cache")
    render_sequence(
        scene, RenderRequest((4, 4), tmp_path / "out", "none", backend="fake_backend:RecordingRenderer"), Atlas(ATLAS_ROOT), cache
    )
    received = np.load(tmp_path / "record" / "4.npz")
    surface_v, crack_v = received["block.surface.vertices"], received["block.crack.vertices"]
    assert len(received["block.crack.faces"])  # the crack has started
    for space in ("world", "object"):
        out = tmp_path / f"{space}.ply"
        assert (
            crackle(
                ["carve", str(path), "--object", "block", "--frame", "4", "-o", str(out), "--cache", str(tmp_path / "cache")]
                + (["--object-space"] if space == "object" else [])
            )
            == 0
        )
        summary = json.loads(capsys.readouterr().out)
        assert summary["from_cache"] and summary["space"] == space
        written = trimesh.load(out, process=False)
        expected = np.concatenate([surface_v, crack_v])
        if space == "object":
            to_object = np.linalg.inv(scene.objects[0].to_world())
            expected = expected @ to_object[:3, :3].T + to_object[:3, 3]
            assert np.allclose(written.vertices, expected, atol=1e-12)
        else:
            assert np.array_equal(written.vertices, expected)  # vertex for vertex, bit for bit
        faces = np.concatenate([received["block.surface.faces"], received["block.crack.faces"] + len(surface_v)])
        assert np.array_equal(written.faces, faces)


def test_carve_takes_the_scenes_crack_fields(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """A carve from the command line with the scene's fields is the scene's crack (on an object
    placed at the origin, unscaled: then world and object space are one)."""
    import trimesh

    mesh = DATA / "cube.off"
    scene = tmp_path / "cube.toml"
    scene.write_text(
        OPEN.replace('name = "elephant"', 'name = "cube"').format(mesh=mesh, repair="")
        + '[[objects.cracks]]\ntemplate = "metal/fatigue"\nat = [0.0, 0.0, 1.0]\ntoward = [1.0, 0.0, 0.0]\n'
        "depth = 0.05\nwidth = 0.02\nstart_time = 0.2\nduration = 0.5\n"
    )
    # The same crack on the command line: the scene's fields as options.
    carve_mesh = ["carve", str(mesh), "--template", "metal/fatigue", "--at", "0,0,1", "--toward", "1,0,0"]
    carve_mesh += ["--depth", "0.05", "--width", "0.02", "--start-time", "0.2", "--duration", "0.5"]
    assert crackle(["carve", str(scene), "--object", "cube", "--frame", "0", "-o", str(tmp_path / "a.ply"), "--no-cache"]) == 0
    assert crackle([*carve_mesh, "--time", "0.0", "-o", str(tmp_path / "b.ply")]) == 0
    capsys.readouterr()
    a, b = (trimesh.load(tmp_path / name, process=False) for name in ("a.ply", "b.ply"))
    # Frame 0 (t = 0) is before the crack starts: both are the cube as it was.
    assert len(a.faces) == len(b.faces) == 12
    # Frame 24 (t = 1 s): complete (0.2 s + 0.5 s, and 0.25 s for the sections to open).
    assert crackle(["carve", str(scene), "--object", "cube", "--frame", "24", "-o", str(tmp_path / "c.ply"), "--no-cache"]) == 0
    assert crackle([*carve_mesh, "-o", str(tmp_path / "d.ply")]) == 0
    capsys.readouterr()
    c, d = (trimesh.load(tmp_path / name, process=False) for name in ("c.ply", "d.ply"))
    assert len(c.faces) == len(d.faces) > 12 and c.volume == pytest.approx(d.volume, rel=1e-12)


@pytest.mark.parametrize(
    "arguments,message",
    [
        (["--object", "cube", "--template", "glass/star"], "--template: a scene's carve takes its cracks from the scene"),
        (["--object", "cub"], "--object 'cub': no such object (did you mean 'cube'?)"),
        ([], "give --object NAME, one of cube"),
    ],
)
def test_carve_scene_errors(tmp_path: Path, capsys: pytest.CaptureFixture, arguments: list[str], message: str) -> None:
    scene = tmp_path / "cube.toml"
    scene.write_text(OPEN.replace('name = "elephant"', 'name = "cube"').format(mesh=DATA / "cube.off", repair=""))
    assert crackle(["carve", str(scene), "-o", str(tmp_path / "x.ply"), "--no-cache"] + arguments) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "arguments,message",
    [
        (
            ["--template", "metal/fatigue", "--ray=0,0,3,0,0,0", "--toward", "1,0,0"],
            "--ray: the ray's direction [0.0, 0.0, 0.0] is zero",
        ),
        (["--template", "metal/fatigue", "--ray=0,0,3,0,0,1", "--toward", "1,0,0"], "this ray hits it: --ray=0.0,0.0,3.0,"),
        (["--object", "a", "--template", "x/y"], "--object and --frame take a scene file"),
        (["--object-space"], "--object-space takes a scene file"),
        (["--template", "metal/fatigue"], "carving a mesh needs --toward, --at or --ray"),
    ],
)
def test_carve_mesh_errors(tmp_path: Path, capsys: pytest.CaptureFixture, arguments: list[str], message: str) -> None:
    assert crackle(["carve", str(DATA / "cube.off"), "-o", str(tmp_path / "x.ply")] + arguments) == 2
    assert message in capsys.readouterr().err


def test_the_schema_tables_in_scenes_readme_are_generated_from_the_schema() -> None:
    from pipeline.scene.schema import with_tables

    text = (REPO / "scenes" / "README.md").read_text()
    assert text.count("<!-- schema: ") == 8
    assert with_tables(text) == text, "regenerate them: .venv/bin/python -m pipeline.scene.schema"


def test_every_schema_row_names_each_key_it_accepts() -> None:
    """The loader takes its keys from the schema; each must be printed in its row, in backticks."""
    from pipeline.scene.schema import SECTIONS

    unnamed = []
    for name, section in SECTIONS.items():
        for row in section.rows:
            printed = {word for span in re.findall(r"`([^`]*)`", " ".join((row.title, row.kind, row.meaning)))
                       for word in re.findall(r"\w+", span)}  # fmt: skip
            unnamed += [f"{name}: {key}" for key in row.keys + row.inner if key not in printed and key != "type"]
    assert unnamed == []
