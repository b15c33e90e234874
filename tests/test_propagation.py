"""Crack propagation (paper, Section 4): timing, subtree edits, F(t0), mapping once per sequence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO, V_PROFILE, template_of
from helpers.cli import run_crackle
from helpers.meshes import icosphere, solid_of, sphere, torus
from helpers.templates import STRESS_TEMPLATES
from hypothesis import example, given, settings
from hypothesis import strategies as st

from pipeline.crack.atlas import Atlas
from pipeline.crack.pattern import CrackPattern
from pipeline.geometry.mesh_files import load_mesh
from pipeline.geometry.propagation import TimedTemplate, TimingError, instance, instance_skeleton, timed
from pipeline.geometry.skeleton import anchor_at, map_pattern
from pipeline.geometry.surface import signed_volume
from pipeline.geometry.weld import WELD_TOLERANCE
from pipeline.stages.cracking import grow

DATA = REPO / "tests" / "data"


def test_times_follow_speed_and_growth_time(y_pattern: CrackPattern) -> None:
    timing = timed(template_of(y_pattern), speed=2.0, growth_time=0.2)
    np.testing.assert_allclose(timing.start, [0.0, 0.5, 0.75, 0.75])
    np.testing.assert_allclose(timing.duration, 0.2)
    assert timing.end_time == pytest.approx(0.95)
    later = timed(template_of(y_pattern), speed=2.0, growth_time=0.2, start_time=1.0)
    np.testing.assert_allclose(later.start, [1.0, 1.5, 1.75, 1.75])


def test_subtree_edits(y_pattern: CrackPattern) -> None:
    timing = timed(template_of(y_pattern), speed=2.0, growth_time=0.2)
    delayed = timing.delayed(2, 0.3)
    np.testing.assert_allclose(delayed.start, [0.0, 0.5, 1.05, 0.75])
    whole = timing.delayed(1, 0.1)
    np.testing.assert_allclose(whole.start, [0.0, 0.6, 0.85, 0.85])
    slower = timing.growth_scaled(1, 2.0)
    np.testing.assert_allclose(slower.duration, [0.2, 0.4, 0.4, 0.4])
    assert timing.start[2] == 0.75  # edits give new values; the original stays


@pytest.mark.parametrize(
    "make,message",
    [
        (lambda t: t.delayed(2, -0.5), "before its parent"),
        (lambda t: t.growth_scaled(1, 0.0), "growth factor"),
        (lambda t: TimedTemplate(t.template, t.start, np.zeros(4), 2.0), "durations must be > 0"),
        (lambda t: TimedTemplate(t.template, t.start[:2], t.duration, 2.0), "one value per node"),
        (lambda t: TimedTemplate(t.template, t.start * np.nan, t.duration, 2.0), "finite"),
        (lambda t: TimedTemplate(t.template, t.start, t.duration, -1.0), "speed must be"),
        (lambda t: timed(t.template, 0.0, 0.2), "speed must be"),
        (lambda t: timed(t.template, 1.0, -0.2), "growth time"),
    ],
)
def test_bad_timings_are_rejected(y_pattern: CrackPattern, make, message: str) -> None:
    timing = timed(template_of(y_pattern), speed=2.0, growth_time=0.2)
    with pytest.raises(TimingError, match=message):
        make(timing)


def test_instances_by_hand(y_pattern: CrackPattern) -> None:
    timing = timed(template_of(y_pattern), speed=2.0, growth_time=0.2)
    assert instance(timing, -0.01).template is None
    at_start = instance(timing, 0.0).template
    assert at_start.pattern.node_count == 1 and not at_start.pattern.arcs
    # t0 = 0.25: the first arc is half way (δ_ik = 0.25 / 0.5 · 1), the root's section full grown.
    early = instance(timing, 0.25)
    assert early.template.pattern.node_count == 2
    assert early.template.pattern.arcs[0].length == pytest.approx(0.5)
    assert early.template.profiles[0].curves[0] == V_PROFILE
    assert early.template.profiles[1].curves[0].is_point  # the crack tip
    # t0 = 0.6: node 1 reached at 0.5, growing until 0.7 (scale 0.5); both branches cut at 0.4.
    middle = instance(timing, 0.6)
    pattern = middle.template.pattern
    assert pattern.node_count == 4 and list(middle.node_of) == [0, 1, 2, 3]
    assert [a.length for a in pattern.arcs] == pytest.approx([1.0, 0.2, 0.2])
    assert [a.angle for a in pattern.arcs] == pytest.approx([a.angle for a in y_pattern.arcs])
    assert middle.template.profiles[1].curves[0].width == pytest.approx(0.5 * V_PROFILE.width)
    assert list(middle.fraction) == pytest.approx([1.0, 0.4, 0.4])
    assert instance(timing, 0.95).template.pattern == y_pattern


def test_closing_arcs_are_cut_until_they_arrive(square_pattern: CrackPattern) -> None:
    timing = timed(template_of(square_pattern, material="clay"), speed=1.0, growth_time=0.1)
    # Node 3 is reached at t = 3; the closing arc 3 -> 0 leaves it then and arrives at t = 4.
    flying = instance(timing, 3.5)
    assert not any(a.closing for a in flying.template.pattern.arcs)
    assert flying.template.pattern.arcs[-1].length == pytest.approx(0.5)
    closed = instance(timing, 4.2)
    assert closed.template.pattern.has_cycles


KEYS = ["glass/star", "clay/network", "stone/branching", "wood/grain", "ice/impact", "metal/fatigue"]


# The example is the case a random draw found in CI (a closing arc that arrived before its head
# node started was left out, so the crack shrank from t = 4.5 to 4.75 s).
@settings(max_examples=25, deadline=None)
@given(
    key=st.sampled_from(KEYS),
    speed=st.floats(0.2, 5.0),
    tau=st.floats(0.01, 1.0),
    t1=st.floats(-0.5, 8.0),
    dt=st.floats(0.0, 2.0),
)
@example(key="clay/network", speed=0.203125, tau=1.0, t1=4.5, dt=0.25)
def test_growth_is_monotonic_ends_at_f_and_starts_empty(key: str, speed: float, tau: float, t1: float, dt: float) -> None:
    template = Atlas(ATLAS_ROOT).load(key)
    timing = timed(template, speed, tau)
    end = instance(timing, timing.end_time)
    assert end.template.pattern == template.pattern and end.template.profiles == template.profiles
    assert instance(timing, -1e-9).template is None
    first, second = instance(timing, t1), instance(timing, t1 + dt)
    if first.template is None:
        return
    share_later = dict(zip(second.arc_of.tolist(), second.fraction.tolist()))
    for arc, share in zip(first.arc_of.tolist(), first.fraction.tolist()):
        assert arc in share_later and share_later[arc] >= share - 1e-12  # arcs only grow
    assert set(first.node_of.tolist()) <= set(second.node_of.tolist())  # nodes only appear


def test_a_closing_arc_that_arrives_before_its_head_node_ends_at_a_leaf_of_its_own() -> None:
    """clay/network at 0.203125 pattern units a second: closing arc 158 arrives at its head node
    before the tree does. In between it is whole, ending at a new leaf (a tip with a point
    profile), and once the node starts it closes its cycle there."""
    template = Atlas(ATLAS_ROOT).load("clay/network")
    timing = timed(template, 0.203125, 1.0)
    arc = template.pattern.arcs[158]
    arrives, node_starts = timing.arrival(158), float(timing.start[arc.head])
    assert arc.closing and arrives < node_starts
    for t0, closes in ((0.5 * (arrives + node_starts), False), (node_starts + 1e-9, True)):
        frame = instance(timing, t0)
        index = frame.arc_of.tolist().index(158)
        placed = frame.template.pattern.arcs[index]
        assert frame.fraction[index] == 1.0 and placed.length == arc.length
        assert placed.closing == closes
        assert frame.node_of[placed.head] == arc.head
        leaf = frame.template.profiles[placed.head]
        assert (frame.template.pattern.degrees[placed.head] == 1) != closes
        assert all(curve.is_point for curve in leaf.curves) != closes


@settings(max_examples=20, deadline=None)
@given(key=st.sampled_from(KEYS), t=st.floats(0.0, 3.0))
def test_results_are_continuous_in_time(key: str, t: float) -> None:
    template = Atlas(ATLAS_ROOT).load(key)
    timing = timed(template, 1.0, 0.3)

    def total_length(t0: float) -> float:
        frame = instance(timing, t0)
        return sum(a.length for a in frame.template.pattern.arcs) if frame.template else 0.0

    def total_width(t0: float) -> float:
        frame = instance(timing, t0)
        return sum(c.width for p in frame.template.profiles for c in p.curves) if frame.template else 0.0

    eps = 1e-6
    active = template.pattern.arc_count
    assert abs(total_length(t + eps) - total_length(t)) <= 1.0 * eps * active + 1e-12
    # Sections grow linearly; a node that appears starts at MIN_GROWTH of its size (a pinch-free
    # floor), the only jump, and a tiny one.
    full = total_width(timing.end_time)
    assert abs(total_width(t + eps) - total_width(t)) <= 2e-3 * full + eps / 0.3 * full


@pytest.mark.parametrize("key", ["glass/star", "clay/network", "stone/eggshell"])
def test_mapping_once_equals_mapping_each_frame(key: str) -> None:
    template = Atlas(ATLAS_ROOT).load(key)
    timing = timed(template, 1.5, 0.2)
    mesh = sphere(4)
    anchor = anchor_at(mesh, [0.0, 0.0, 1.0], tolerance=0.01)
    full = map_pattern(mesh, template.pattern, anchor, np.array([1.0, 0.0, 0.0]), 0.6)
    for t0 in (0.05, 0.2, 0.45, 0.8, timing.end_time):
        frame = instance(timing, t0)
        cut = instance_skeleton(mesh, full, frame, 0.6)
        fresh = map_pattern(mesh, frame.template.pattern, anchor, np.array([1.0, 0.0, 0.0]), 0.6)
        assert len(cut.arcs) == len(fresh.arcs)
        pattern = template.pattern
        steered_tips: list[int] = []
        for a, b in zip(cut.arcs, fresh.arcs):
            assert a.arc == b.arc
            source = int(frame.arc_of[a.arc])
            if pattern.arcs[source].closing and not frame.template.pattern.arcs[a.arc].closing:
                # A closing arc steers towards its head, so while it grows (and once it has
                # arrived, until the tree reaches its head node) it is the first part of its whole
                # (curved) path ending at a tip, not a fresh straight march of the arc.
                whole = next(w for w in full.arcs if w.arc == source)
                np.testing.assert_allclose(a.points[0], b.points[0], atol=1e-12)
                along = np.linalg.norm(np.diff(a.points, axis=0), axis=1).sum()
                total = np.linalg.norm(np.diff(whole.points, axis=0), axis=1).sum()
                assert along == pytest.approx(frame.fraction[a.arc] * total, rel=1e-6, abs=1e-12)
                np.testing.assert_allclose(a.points[:-1], whole.points[: len(a.points) - 1], atol=1e-12)
                steered_tips.append(frame.template.pattern.arcs[a.arc].head)
                continue
            assert len(a.points) == len(b.points)
            np.testing.assert_allclose(a.points, b.points, atol=1e-12)
            np.testing.assert_allclose(a.normals, b.normals, atol=1e-9)
        same = cut.reached.copy()
        same[steered_tips] = False
        np.testing.assert_array_equal(cut.reached, fresh.reached)
        np.testing.assert_allclose(cut.nodes[same], fresh.nodes[same], atol=1e-12)


def test_the_carved_volume_never_shrinks() -> None:
    mesh = load_mesh(DATA / "eight.off").mesh
    template = Atlas(ATLAS_ROOT).load("stone/branching")
    scale = 0.25 * mesh.scale
    from pipeline.stages.cracking import default_timing

    timing = default_timing(template, scale, None, 0.2)
    anchor = anchor_at(mesh, mesh.vertices[np.argmax(mesh.vertices[:, 2])])
    times = list(np.linspace(-0.1, timing.end_time + 0.1, 9))
    frames = list(grow(mesh, timing, anchor, np.array([1.0, 0.0, 0.0]), scale, times))
    volumes = [f.cracked.volume for f in frames]
    assert volumes[0] == pytest.approx(signed_volume(mesh.vertices, mesh.faces))  # before the crack: unchanged
    assert not frames[0].cracked.crack.any()
    assert all(b <= a + 1e-12 for a, b in zip(volumes, volumes[1:]))
    assert volumes[-1] < volumes[0]
    assert all(f.cracked.is_watertight() for f in frames)


run_cli = run_crackle


TOPS = {
    "cube": "-1,-1,1",
    "eight": "0.037186,-0.014824,0.499314",
    "knot1": "-0.0773191,-0.274627,0.232322",
    "fandisk": "-0.045,-0.1683,0.5",
    "bunny00": "0.0881171,-0.227776,0.386086",
}


@pytest.mark.parametrize("name", sorted(TOPS))
def test_grow_writes_one_mesh_per_frame_on_every_closed_mesh(tmp_path: Path, name: str) -> None:
    result = run_cli(
        "grow",
        str(DATA / f"{name}.off"),
        "--template",
        "stone/branching",
        "--at",
        TOPS[name],
        "--toward",
        "1,0.2,0",
        "--frames",
        "0-3",
        "--fps",
        "3",
        "-o",
        str(tmp_path / "frames"),
    )
    assert result.returncode == 0, result.stderr
    files = sorted((tmp_path / "frames").iterdir())
    assert [f.name for f in files] == [f"{name}.{k:04d}.ply" for k in range(4)]
    assert result.stdout.startswith("wrote 4 frames") and "per frame" in result.stdout
    assert "4/4" in result.stderr


def test_carve_at_a_time(tmp_path: Path) -> None:
    before = run_cli(
        "carve",
        str(DATA / "cube.off"),
        "--template",
        "stone/branching",
        "--at",
        "0,0,1",
        "--toward",
        "1,0,0",
        "--time",
        "-1",
        "-o",
        str(tmp_path / "before.ply"),
    )
    assert before.returncode == 0 and "has not started" in before.stderr
    assert '"triangles_out": 12' in before.stdout
    during = run_cli(
        "carve",
        str(DATA / "cube.off"),
        "--template",
        "stone/branching",
        "--at",
        "0,0,1",
        "--toward",
        "1,0,0",
        "--time",
        "0.3",
        "--speed",
        "0.5",
        "--growth-time",
        "0.1",
        "-o",
        str(tmp_path / "during.ply"),
    )
    assert during.returncode == 0, during.stderr


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--frames", "5-2", "--fps", "24"], "frame range A-B"),
        (["--frames", "x", "--fps", "24"], "frame range A-B"),
        (["--frames", "0-3", "--fps", "0"], "number > 0"),
        (["--frames", "0-3", "--fps", "24", "--speed", "-2"], "number > 0"),
        (["--frames", "0-3", "--fps", "24", "--growth-time", "0"], "number > 0"),
    ],
)
def test_grow_bad_arguments_exit_2(tmp_path: Path, extra: list[str], message: str) -> None:
    result = run_cli(
        "grow",
        str(DATA / "cube.off"),
        "--template",
        "stone/branching",
        "--at",
        "0,0,1",
        "--toward",
        "1,0,0",
        *extra,
        "-o",
        str(tmp_path / "frames"),
    )
    assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "frames").exists()


def test_grow_refuses_a_file_as_output_folder(tmp_path: Path) -> None:
    target = tmp_path / "taken"
    target.write_text("x")
    result = run_cli(
        "grow",
        str(DATA / "cube.off"),
        "--template",
        "stone/branching",
        "--at",
        "0,0,1",
        "--toward",
        "1,0,0",
        "--frames",
        "0-1",
        "--fps",
        "24",
        "-o",
        str(target),
    )
    assert result.returncode == 2 and "is not a folder" in result.stderr


@pytest.mark.parametrize("key", KEYS)
def test_instances_are_valid_templates(key: str) -> None:
    from pipeline.crack.template import CrackTemplate

    template = Atlas(ATLAS_ROOT).load(key)
    timing = timed(template, 1.0, 0.3)
    for t0 in np.linspace(0.0, timing.end_time, 7):
        frame = instance(timing, float(t0)).template
        # Built without re-validation: re-validating must find nothing.
        CrackTemplate(frame.name, frame.material, frame.pattern, frame.profiles, frame.description, frame.synthesis)


# --- a growing crack never un-carves (issue 10, §2) ---------------------------------------------

GROWTH_MESHES = {"sphere": None, "torus": None, "eight": None}


def growth_mesh(name: str):
    if GROWTH_MESHES[name] is None:
        GROWTH_MESHES[name] = {"sphere": icosphere, "torus": torus, "eight": lambda: load_mesh(DATA / "eight.off").mesh}[name]()
    return GROWTH_MESHES[name]


#: Material a frame may put back, as a share of what the earlier frame had carved. Exactly 0 up to
#: rounding for every open-profile template; the glass and ice blades (a thousand times deeper than
#: wide) roll a little between rings, and a strip between two rings grown by different amounts is a
#: point-wise blend of them, so it can lean out of the previous one by a sliver (measured: up to
#: 6e-5 on a sphere with glass/star at 1/8 of the growth per frame, 2.8e-4 on the bunny with
#: ice/impact at 1/6 s per frame). Sweeping F(t) afresh per frame put back 1e-2 to 4e-1.
PUT_BACK_SHARE = 5e-4


def weld_slack(mesh, cracked) -> float:
    """Volume a frame may differ by from the exact Boolean: the output is made weld-safe, which
    moves points of the crack's walls (and its rim) less than the weld distance."""
    corners = cracked.vertices[cracked.faces[cracked.crack]]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1).sum()
    return WELD_TOLERANCE * mesh.scale * float(area) + 1e-12 * mesh.scale**3


def put_back(earlier, later) -> float:
    """Volume present in ``later`` that ``earlier`` had carved away (the Boolean itself)."""
    return max((solid_of(later.vertices, later.faces) - solid_of(earlier.vertices, earlier.faces)).volume(), 0.0)


#: Every mesh with every template but glass/pan.
GROWTH_CASES = sorted((name, key) for name in GROWTH_MESHES for key in Atlas(ATLAS_ROOT).keys() if key not in STRESS_TEMPLATES)


@settings(max_examples=4, deadline=None)
@given(
    case=st.sampled_from(GROWTH_CASES),
    vertex=st.integers(0, 100_000),
    heading=st.floats(0.0, 6.28),
    shares=st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3),
    carrier=st.booleans(),
)
def test_a_growing_crack_never_puts_material_back(
    case: tuple[str, str], vertex: int, heading: float, shares: list[float], carrier: bool
) -> None:
    from pipeline.stages.cracking import default_timing

    name, key = case
    mesh = growth_mesh(name)
    template = Atlas(ATLAS_ROOT).load(key)
    scale = 0.15 * mesh.scale
    timing = default_timing(template, scale, None, None)
    point = mesh.vertices[vertex % len(mesh.vertices)]
    anchor = anchor_at(mesh, point)
    normal = mesh.face_normals[anchor.face]
    helper = np.array([1.0, 0, 0]) if abs(normal[0]) < 0.9 else np.array([0, 1.0, 0])
    first = np.cross(normal, helper)
    first /= np.linalg.norm(first)
    toward = np.cos(heading) * first + np.sin(heading) * np.cross(normal, first)
    times = sorted(timing.start[0] + s * (timing.end_time - timing.start[0]) for s in shares) + [timing.end_time]
    frames = list(grow(mesh, timing, anchor, toward, scale, times, carrier=carrier))
    whole = signed_volume(mesh.vertices, mesh.faces)
    for earlier, later in zip(frames, frames[1:]):
        carved = whole - earlier.cracked.volume
        assert put_back(earlier.cracked, later.cracked) <= PUT_BACK_SHARE * carved + weld_slack(mesh, later.cracked), (
            earlier.time,
            later.time,
        )
    assert all(f.cracked.is_watertight() for f in frames)


@pytest.mark.parametrize("key", ["stone/branching", "stone/eggshell", "ice/impact"])
def test_the_bunny_case_of_the_issue_no_longer_puts_material_back(key: str) -> None:
    """Before: stone/branching on the bunny put back 2.5e-6 of 3.2e-5 carved over 24 frames (in 22
    of them); stone/eggshell (an undercut profile, not star-shaped about its mouth) 4e-7."""
    from pipeline.stages.cracking import default_timing

    mesh = load_mesh(DATA / "bunny00.off").mesh
    template = Atlas(ATLAS_ROOT).load(key)
    scale = 0.25 * mesh.scale
    timing = default_timing(template, scale, None, None)
    anchor = anchor_at(mesh, np.array([float(c) for c in TOPS["bunny00"].split(",")]))
    times = [k / 6 for k in range(1, 7)]
    frames = list(grow(mesh, timing, anchor, np.array([1.0, 0.2, 0.1]), scale, times))
    whole = signed_volume(mesh.vertices, mesh.faces)
    for earlier, later in zip(frames, frames[1:]):
        carved = whole - earlier.cracked.volume
        assert carved > 0
        assert put_back(earlier.cracked, later.cracked) <= PUT_BACK_SHARE * carved, (key, earlier.time)


def test_the_last_frame_is_the_whole_crack() -> None:
    """F(t_end) = F: the grown sweep at the end is exactly the static carve, byte for byte."""
    from pipeline.stages.cracking import crack_mesh, default_timing

    mesh = sphere(3)
    template = Atlas(ATLAS_ROOT).load("clay/network")
    timing = default_timing(template, 0.5, None, None)
    anchor = anchor_at(mesh, [0.0, 0.0, 1.0], tolerance=0.01)
    last = next(grow(mesh, timing, anchor, np.array([1.0, 0.0, 0.0]), 0.5, [timing.end_time + 1.0]))
    static = crack_mesh(mesh, template, anchor, np.array([1.0, 0.0, 0.0]), 0.5)
    np.testing.assert_array_equal(last.volume.vertices, static.volume.vertices)
    np.testing.assert_array_equal(last.volume.faces, static.volume.faces)


def test_grow_says_what_repair_did(tmp_path: Path) -> None:
    vertex = [line for line in (DATA / "elephant-with-holes.off").read_text().splitlines()[2:] if line.strip()][0].split()
    result = run_cli(
        "grow",
        str(DATA / "elephant-with-holes.off"),
        "--repair",
        "--template",
        "stone/branching",
        "--at",
        ",".join(vertex),
        "--toward",
        "1,0,0",
        "--frames",
        "0-1",
        "--fps",
        "2",
        "-o",
        str(tmp_path / "frames"),
    )
    assert result.returncode == 0, result.stderr
    assert "repair capped 171 hole(s) with flat fans, after joining 65 rim point(s)" in result.stderr
